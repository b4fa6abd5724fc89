//! `wpg robot init URDF`: propose a robot config for a new URDF.
//!
//! - Frames: the sole links are the links whose name contains `sole`, the lowest one on
//!   each side of the base (left: +y at the zero posture); the ankle is the link that starts
//!   the sole's rigid body (the child of the last movable joint above the sole, whose origin
//!   is on the ankle axes); the waist is the floating base; the torso is the first body above
//!   the waist from which several limbs branch (arms, head), or the waist itself.
//! - Sole frames where the URDF has no sole link on both sides (each leg ends at an ankle
//!   link whose collision geometry is the foot): the ankle is the body of the lowest link on
//!   each side; on that body's collision geometry below the ankle, the points within
//!   [`CONTACT_BAND`] of the lowest one touch a flat floor, and the sole frame is the centre
//!   of the largest rectangle inside them (along the floating base's x and y at the zero
//!   posture), on the lowest point's height, with the base's axes (x forward, z up): a
//!   `{ link, xyz, rpy }` offset from the ankle link.
//! - Sole: the collision geometry of the foot's rigid body in the sole frame, below the
//!   ankle: boxes, spheres, cylinders, capsules and STL meshes (binary or ASCII); other
//!   meshes are refused. With a sole link, the rectangle is the largest one centred on it
//!   inside the geometry's bounding box; with a proposed sole frame, the one it is centred on.
//! - Home: a bent-knee posture solved by the whole-body IK ([`WholeBodyIk`]) from a seed that
//!   bends each leg's hip, knee and ankle pitch joints (-θ, 2θ, -θ about the lateral axis),
//!   the soles held flat and level where they are, the CoM brought over the ankles' midpoint
//!   at the chosen height above the soles (default: the straight-legged CoM height lowered by
//!   [`DEFAULT_COM_DROP`] of the leg length).
//! - IK: the settings of [`ik_defaults`].
//!
//! The proposal is printed as a commented TOML ([`Proposal::to_toml`]) that loads as it is.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use wpg_common::config::{Frame, IkConfig, IkSolver, RobotConfig, RobotFrames, SoleConfig};
use wpg_common::geometry::Polygon;
use wpg_common::msgs::{CartesianRef, Header, Pose, SagittalState};
use wpg_common::robot::GaitGeometry;
use wpg_model::resources::{self, SearchPath};
use wpg_model::{KinematicsData, RobotModel, quat_to_xyzw, urdf_pose};
use wpg_wbik::WholeBodyIk;

/// Default CoM lowering from the straight-legged posture, as a fraction of the leg length
/// (hip pitch axis above the sole): 0.06 bends humanoid28's knees by about 0.7 rad.
pub const DEFAULT_COM_DROP: f64 = 0.06;

/// Seed bend θ of the hip / knee / ankle pitch joints before the IK lowers the CoM \[rad\]:
/// enough to leave the straight leg's singularity.
const SEED_BEND: f64 = 0.2;

/// Joints outside the legs start this far inside a limit that excludes 0 or is closer to it
/// \[rad or m\].
const SEED_LIMIT_MARGIN: f64 = 0.1;

/// A joint axis counts as a pitch axis when its direction is within this of ±y (cosine).
const PITCH_AXIS_COS: f64 = 0.99;

/// The collision geometry of a foot within this height of its lowest point touches a flat
/// floor: its contact points \[m\]. Round shapes touch at their exact lowest points; a mesh's
/// flat bottom is flat only to a few mm (Talos' foot mesh: its vertices within 1 mm of the
/// lowest one are a patch off to one side, within 3-5 mm the same whole sole).
pub const CONTACT_BAND: f64 = 3e-3;

/// Grid step of the contact rectangle's search across the foot \[m\]
/// (`Polygon::largest_axis_aligned_rectangle`): the rectangle is at most this short of the
/// best one in width.
const RECTANGLE_STEP: f64 = 1e-4;

/// Points on each rim of a cylinder's collision shape \[count\].
const RIM_SAMPLES: usize = 32;

/// Tick period of the IK's home solve \[s\].
const SOLVE_DT: f64 = 0.01;

/// Ticks over which the CoM target moves from the seed to the chosen point.
const SOLVE_RAMP_TICKS: usize = 200;

/// Largest number of ticks of the home solve.
const SOLVE_MAX_TICKS: usize = 3000;

/// The home solve has converged when the CoM is this close to its target \[m\] and the feet
/// to theirs \[m, rad\].
const SOLVE_TOLERANCE: f64 = 1e-10;

/// The IK settings `init` proposes: those of the shipped robots (config/robots/*.toml).
pub fn ik_defaults() -> IkConfig {
    IkConfig {
        gain_feet: 1.0,
        gain_com: 1.0,
        gain_waist: 0.1,
        gain_torso: 0.1,
        gain_posture: 0.01,
        yaw_momentum: true,
        damping: 1e-8,
        iterations: 2,
        solver: IkSolver::Nullspace,
    }
}

/// What `init` is asked for.
#[derive(Clone, Debug, Default)]
pub struct InitOptions {
    /// Robot name (default: the URDF's, with characters other than letters, digits, `_`
    /// and `-` replaced by `_`).
    pub name: Option<String>,
    /// CoM height above the soles at home \[m\] (default: see [`DEFAULT_COM_DROP`]).
    pub com_height: Option<f64>,
}

/// The foot's collision geometry below the ankle, in the sole frame \[m\].
#[derive(Clone, Debug, PartialEq)]
pub struct Footprint {
    /// Bounding box along the sole's x (heel → toe) and y (right → left) \[m\].
    pub x: [f64; 2],
    pub y: [f64; 2],
    /// Lowest point, above the sole frame (≤ 0 when the sole frame is on the bottom) \[m\].
    pub z_min: f64,
    /// The points within [`CONTACT_BAND`] of the lowest one, which touch a flat floor: x, y
    /// in the sole frame \[m\].
    pub contacts: Vec<Vector2<f64>>,
    /// What was measured: `link: box` / `link: mesh file`.
    pub sources: Vec<String>,
}

/// One leg's hip, knee and ankle pitch joints.
#[derive(Clone, Debug, PartialEq)]
pub struct Leg {
    pub pitch: [String; 3],
}

/// A proposed robot config and what it was measured from.
#[derive(Clone, Debug)]
pub struct Proposal {
    pub config: RobotConfig,
    /// The left foot's footprint (the right one is checked to be its mirror image).
    pub footprint: Footprint,
    /// Whether init proposed the sole frames (the URDF has no sole links): offsets from the
    /// ankle links.
    pub soles_proposed: bool,
    pub legs: [Leg; 2],
    /// Hip pitch axis above the sole at the zero posture, mean of both legs \[m\].
    pub leg_length: f64,
    /// CoM above the soles with straight legs \[m\].
    pub straight_com_height: f64,
    /// The chosen CoM height above the soles \[m\].
    pub com_height: f64,
    /// The model at the proposed home.
    pub geometry: GaitGeometry,
    pub mass: f64,
    pub joint_count: usize,
    /// IK ticks the home solve took.
    pub solve_ticks: usize,
    /// Per joint: what it is and its unit, e.g. `left knee [rad]` (the `[home]` comments).
    pub home_roles: BTreeMap<String, String>,
}

/// The URDF's tree at the zero posture.
struct Tree<'a> {
    urdf: &'a urdf_rs::Robot,
    /// The floating base: the root link, or the child of a root `floating` joint.
    base: usize,
    link_index: BTreeMap<&'a str, usize>,
    child_joints: Vec<Vec<usize>>,
    parent_joint: Vec<Option<usize>>,
    /// Link frames in the base frame at the zero posture.
    t_base_link: Vec<Isometry3<f64>>,
}

/// A joint that is a degree of freedom of the model (mimic joints follow another).
fn is_dof(j: &urdf_rs::Joint) -> bool {
    matches!(
        j.joint_type,
        urdf_rs::JointType::Revolute
            | urdf_rs::JointType::Continuous
            | urdf_rs::JointType::Prismatic
    ) && j.mimic.is_none()
}

fn is_movable(j: &urdf_rs::Joint) -> bool {
    !matches!(j.joint_type, urdf_rs::JointType::Fixed)
}

impl<'a> Tree<'a> {
    fn new(urdf: &'a urdf_rs::Robot) -> Result<Self> {
        let link_index: BTreeMap<&str, usize> =
            urdf.links.iter().enumerate().map(|(i, l)| (l.name.as_str(), i)).collect();
        let n = urdf.links.len();
        let mut child_joints = vec![Vec::new(); n];
        let mut parent_joint = vec![None; n];
        for (j, joint) in urdf.joints.iter().enumerate() {
            let find = |name: &str| {
                link_index.get(name).copied().with_context(|| {
                    format!("joint `{}` names link `{name}`, which is not defined", joint.name)
                })
            };
            child_joints[find(&joint.parent.link)?].push(j);
            parent_joint[find(&joint.child.link)?] = Some(j);
        }
        let roots: Vec<usize> = (0..n).filter(|&l| parent_joint[l].is_none()).collect();
        let [root] = roots[..] else {
            bail!(
                "the URDF's tree needs exactly one root link, it has {:?}",
                roots.iter().map(|&l| &urdf.links[l].name).collect::<Vec<_>>()
            );
        };
        let base = match child_joints[root][..] {
            [j] if urdf.joints[j].joint_type == urdf_rs::JointType::Floating => {
                link_index[urdf.joints[j].child.link.as_str()]
            }
            _ => root,
        };
        let mut tree = Tree {
            urdf,
            base,
            link_index,
            child_joints,
            parent_joint,
            t_base_link: vec![Isometry3::identity(); n],
        };
        let mut stack = vec![base];
        while let Some(l) = stack.pop() {
            for &j in &tree.child_joints[l] {
                let c = tree.child_of(j);
                tree.t_base_link[c] = tree.t_base_link[l] * urdf_pose(&urdf.joints[j].origin);
                stack.push(c);
            }
        }
        Ok(tree)
    }

    fn child_of(&self, joint: usize) -> usize {
        self.link_index[self.urdf.joints[joint].child.link.as_str()]
    }

    fn name(&self, link: usize) -> &'a str {
        &self.urdf.links[link].name
    }

    /// Movable joints from the base down to `link`, base first.
    fn chain(&self, link: usize) -> Vec<usize> {
        let mut joints = Vec::new();
        let mut l = link;
        while l != self.base {
            let Some(j) = self.parent_joint[l] else { break };
            if is_movable(&self.urdf.joints[j]) {
                joints.push(j);
            }
            l = self.link_index[self.urdf.joints[j].parent.link.as_str()];
        }
        joints.reverse();
        joints
    }

    /// The link that starts `link`'s rigid body (the child of its nearest movable joint
    /// above, or the base).
    fn body_link(&self, link: usize) -> usize {
        let mut l = link;
        while let Some(j) = self.parent_joint[l] {
            if l == self.base || is_movable(&self.urdf.joints[j]) {
                break;
            }
            l = self.link_index[self.urdf.joints[j].parent.link.as_str()];
        }
        l
    }

    /// The links welded to the body started by `link`.
    fn body_links(&self, link: usize) -> Vec<usize> {
        let mut out = vec![link];
        let mut k = 0;
        while k < out.len() {
            for &j in &self.child_joints[out[k]] {
                if !is_movable(&self.urdf.joints[j]) {
                    out.push(self.child_of(j));
                }
            }
            k += 1;
        }
        out
    }

    /// Movable joints leaving the body started by `link`.
    fn body_children(&self, link: usize) -> Vec<usize> {
        self.body_links(link)
            .into_iter()
            .flat_map(|l| self.child_joints[l].iter().copied())
            .filter(|&j| is_movable(&self.urdf.joints[j]))
            .collect()
    }

    /// Whether the subtree of joint `j` contains link `target`.
    fn subtree_contains(&self, j: usize, target: usize) -> bool {
        let mut stack = vec![self.child_of(j)];
        while let Some(l) = stack.pop() {
            if l == target {
                return true;
            }
            stack.extend(self.child_joints[l].iter().map(|&c| self.child_of(c)));
        }
        false
    }

    /// Axis of joint `j` in the base frame at the zero posture.
    fn axis_in_base(&self, j: usize) -> Vector3<f64> {
        let joint = &self.urdf.joints[j];
        let parent = self.link_index[joint.parent.link.as_str()];
        let t = self.t_base_link[parent] * urdf_pose(&joint.origin);
        (t.rotation * Vector3::from(joint.axis.xyz.0)).normalize()
    }
}

/// The link of each side of the base (left: +y at the zero posture) that `key` picks among
/// `links`, the smallest: \[left, right\], `None` where a side has none.
fn per_side(tree: &Tree, links: &[usize], key: impl Fn(usize) -> (f64, i64)) -> [Option<usize>; 2] {
    [true, false].map(|left| {
        links
            .iter()
            .copied()
            .filter(|&l| {
                let y = tree.t_base_link[l].translation.y;
                if left { y > 1e-3 } else { y < -1e-3 }
            })
            .min_by(|&a, &b| {
                let (ka, kb) = (key(a), key(b));
                ka.0.total_cmp(&kb.0).then(ka.1.cmp(&kb.1))
            })
    })
}

/// The lowest link named `*sole*` on each side of the base, if both sides have one.
fn find_sole_links(tree: &Tree) -> Option<[usize; 2]> {
    let candidates: Vec<usize> = (0..tree.urdf.links.len())
        .filter(|&l| tree.name(l).to_lowercase().contains("sole"))
        .collect();
    match per_side(tree, &candidates, |l| (tree.t_base_link[l].translation.z, 0)) {
        [Some(l), Some(r)] => Some([l, r]),
        _ => None,
    }
}

/// The ankle of each leg of a URDF without sole links: the body of the lowest link origin on
/// each side of the base (of ones as low to 1 nm, the farthest down the tree: the ankle roll
/// link rather than the ankle pitch link on the same axes), the link that starts that body.
fn find_ankles(tree: &Tree) -> Result<[usize; 2]> {
    let links: Vec<usize> = (0..tree.urdf.links.len()).filter(|&l| l != tree.base).collect();
    let key = |l: usize| {
        let z_nm = (tree.t_base_link[l].translation.z * 1e9).round();
        (z_nm, -(tree.chain(l).len() as i64))
    };
    match per_side(tree, &links, key) {
        [Some(l), Some(r)] => Ok([l, r].map(|f| tree.body_link(f))),
        _ => bail!(
            "no link on both sides of the base `{}` (left +y, right -y at the zero posture): \
             init finds a foot at the bottom of each leg",
            tree.name(tree.base)
        ),
    }
}

/// The first body above the waist from which several limbs branch (the legs end at `ankles`).
fn find_torso(tree: &Tree, ankles: [usize; 2]) -> usize {
    let mut body = tree.base;
    loop {
        let up: Vec<usize> = tree
            .body_children(body)
            .into_iter()
            .filter(|&j| ankles.iter().all(|&a| !tree.subtree_contains(j, a)))
            .collect();
        match up[..] {
            [j] => body = tree.child_of(j),
            _ => return body,
        }
    }
}

/// The hip, knee and ankle pitch joints of the leg down to `ankle`.
fn find_leg(tree: &Tree, ankle: usize) -> Result<(Leg, [usize; 3])> {
    let pitch: Vec<usize> = tree
        .chain(ankle)
        .into_iter()
        .filter(|&j| {
            let joint = &tree.urdf.joints[j];
            joint.joint_type == urdf_rs::JointType::Revolute
                && tree.axis_in_base(j).y.abs() > PITCH_AXIS_COS
        })
        .collect();
    let [hip, knee, ankle] = pitch[..] else {
        bail!(
            "the leg of `{}` has {} revolute joints about the lateral axis ({:?}); init needs \
             exactly three (hip, knee, ankle pitch) to bend the knee",
            tree.name(ankle),
            pitch.len(),
            pitch.iter().map(|&j| &tree.urdf.joints[j].name).collect::<Vec<_>>()
        );
    };
    let names = [hip, knee, ankle].map(|j| tree.urdf.joints[j].name.clone());
    Ok((Leg { pitch: names }, [hip, knee, ankle]))
}

/// The directory of a file, for its relative paths.
fn dir_of(path: &Path) -> &Path {
    path.parent().unwrap_or(Path::new("."))
}

/// The URDF to read for `init`'s argument `urdf` and the config's `urdf` key: a URI
/// (`package://`, `file://`) is resolved through the environment's package search path and
/// kept as it is; a plain path becomes relative to the directory of `out` (absolute without).
pub fn urdf_and_key(urdf: &str, out: Option<&Path>) -> Result<(PathBuf, PathBuf)> {
    let search = SearchPath::from_env(Vec::new());
    if urdf.contains("://") {
        return Ok((resources::resolve(urdf, Path::new("."), &search)?, PathBuf::from(urdf)));
    }
    let path = std::fs::canonicalize(urdf).with_context(|| format!("URDF {urdf}"))?;
    let key = match out {
        None => path.clone(),
        Some(out) => {
            let dir = std::path::absolute(dir_of(out))?;
            let dir = std::fs::canonicalize(&dir)
                .with_context(|| format!("the directory of {}", out.display()))?;
            relative_path(&path, &dir)
        }
    };
    Ok((path, key))
}

/// `target` relative to the directory `base` (both absolute and canonical).
fn relative_path(target: &Path, base: &Path) -> PathBuf {
    let (t, b): (Vec<_>, Vec<_>) = (target.components().collect(), base.components().collect());
    let common = t.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut rel: PathBuf = b[common..].iter().map(|_| "..").collect();
    rel.extend(&t[common..]);
    rel
}

/// The vertices of an STL mesh \[m, mesh frame\].
fn stl_vertices(path: &Path) -> Result<Vec<Point3<f64>>> {
    let mut file = std::io::BufReader::new(
        std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?,
    );
    let mesh = stl_io::read_stl(&mut file)
        .with_context(|| format!("{}: not a readable STL mesh", path.display()))?;
    Ok(mesh.vertices.iter().map(|v| Point3::new(v[0].into(), v[1].into(), v[2].into())).collect())
}

/// Points of a collision shape in its own frame \[m\], `down` the floor's downward normal in
/// that frame: `bounds`, which bound it below and sideways, and `support`, where it can touch a
/// flat floor. A box's corners and a mesh's vertices are both; a sphere is bounded by its
/// lowest point and four on its horizontal great circle and supported by its lowest point; a
/// cylinder (axis z) is bounded by its two rims, [`RIM_SAMPLES`] points each with each rim's
/// lowest point, and supported by those lowest points (a line), or by its rims' samples when
/// it stands upright (a disc); a capsule is its two end spheres. The sides of round shapes are
/// within 1 - cos(π / RIM_SAMPLES) of their radius.
struct ShapePoints {
    bounds: Vec<Point3<f64>>,
    support: Vec<Point3<f64>>,
}

fn shape_points(
    geometry: &urdf_rs::Geometry,
    down: &Vector3<f64>,
    mesh: impl FnOnce(&str) -> Result<Vec<Point3<f64>>>,
) -> Result<ShapePoints> {
    // Two horizontal directions (perpendicular to `down`).
    let side =
        down.cross(&if down.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }).normalize();
    let across = down.cross(&side);
    let sphere = |c: Point3<f64>, r: f64| {
        [c + r * down, c + r * side, c - r * side, c + r * across, c - r * across]
    };
    let both = |points: Vec<Point3<f64>>| ShapePoints { support: points.clone(), bounds: points };
    Ok(match geometry {
        urdf_rs::Geometry::Box { size } => {
            let h = Vector3::from(size.0) / 2.0;
            both(
                (0..8)
                    .map(|k| {
                        let s = |b: usize| if k >> b & 1 == 1 { 1.0 } else { -1.0 };
                        Point3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z)
                    })
                    .collect(),
            )
        }
        urdf_rs::Geometry::Sphere { radius } => {
            let bounds = sphere(Point3::origin(), *radius).to_vec();
            ShapePoints { support: vec![bounds[0]], bounds }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            let bounds: Vec<Point3<f64>> = [1.0, -1.0]
                .into_iter()
                .flat_map(|s| sphere(Point3::new(0.0, 0.0, s * length / 2.0), *radius))
                .collect();
            ShapePoints { support: vec![bounds[0], bounds[5]], bounds }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            let r = *radius;
            // The rim point farthest along `down`: its direction in the rim's plane.
            let low = Vector3::new(down.x, down.y, 0.0);
            let upright = low.norm() <= 1e-9;
            let (mut bounds, mut support) = (Vec::new(), Vec::new());
            for s in [1.0, -1.0] {
                let c = Point3::new(0.0, 0.0, s * length / 2.0);
                let rim = (0..RIM_SAMPLES).map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / RIM_SAMPLES as f64;
                    c + r * Vector3::new(a.cos(), a.sin(), 0.0)
                });
                bounds.extend(rim);
                if upright {
                    support.extend_from_slice(&bounds[bounds.len() - RIM_SAMPLES..]);
                } else {
                    let lowest = c + r * low.normalize();
                    bounds.push(lowest);
                    support.push(lowest);
                }
            }
            ShapePoints { bounds, support }
        }
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let s = scale.as_ref().map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0));
            both(
                mesh(filename)?
                    .into_iter()
                    .map(|v| Point3::from(v.coords.component_mul(&s)))
                    .collect(),
            )
        }
    })
}

/// The collision geometry of the rigid body started by `ankle`, as the points of
/// [`shape_points`] in the base frame at the zero posture, and what it was measured from
/// (`link box`, `link mesh file`, …).
fn foot_points(
    tree: &Tree,
    urdf_path: &Path,
    search: &SearchPath,
    ankle: usize,
) -> Result<(ShapePoints, Vec<String>)> {
    let mut points = ShapePoints { bounds: Vec::new(), support: Vec::new() };
    let mut sources = Vec::new();
    for l in tree.body_links(ankle) {
        let link = &tree.urdf.links[l];
        for c in &link.collision {
            let t = tree.t_base_link[l] * urdf_pose(&c.origin);
            let down = t.rotation.inverse() * -Vector3::z();
            let mesh = |filename: &str| {
                if !filename.to_lowercase().ends_with(".stl") {
                    bail!(
                        "link `{}`: collision mesh `{filename}` is not an STL file (boxes, \
                         spheres, cylinders, capsules and STL meshes are measured): set [sole] \
                         by hand",
                        link.name
                    );
                }
                let path = resources::resolve(filename, dir_of(urdf_path), search)
                    .with_context(|| format!("link `{}`: collision mesh", link.name))?;
                stl_vertices(&path)
            };
            let shape = shape_points(&c.geometry, &down, mesh)?;
            points.bounds.extend(shape.bounds.iter().map(|p| t * p));
            points.support.extend(shape.support.iter().map(|p| t * p));
            sources.push(match &c.geometry {
                urdf_rs::Geometry::Mesh { filename, .. } => {
                    format!("{} mesh {filename}", link.name)
                }
                urdf_rs::Geometry::Box { .. } => format!("{} box", link.name),
                urdf_rs::Geometry::Sphere { .. } => format!("{} sphere", link.name),
                urdf_rs::Geometry::Cylinder { .. } => format!("{} cylinder", link.name),
                urdf_rs::Geometry::Capsule { .. } => format!("{} capsule", link.name),
            });
        }
    }
    sources.dedup();
    Ok((points, sources))
}

/// The points of `points` (base frame) below the ankle `ankle`, in the sole frame
/// `t_base_sole`, as a [`Footprint`] with its contact points.
fn footprint(
    tree: &Tree,
    ankle: usize,
    (points, sources): (&ShapePoints, Vec<String>),
    t_base_sole: &Isometry3<f64>,
) -> Result<Footprint> {
    let t_sole_base = t_base_sole.inverse();
    let ankle_z = (t_sole_base * tree.t_base_link[ankle]).translation.z;
    let below = |points: &[Point3<f64>]| -> Vec<Point3<f64>> {
        points.iter().map(|p| t_sole_base * p).filter(|p| p.z < ankle_z).collect()
    };
    let (bounds, support) = (below(&points.bounds), below(&points.support));
    if support.is_empty() {
        bail!(
            "the foot of `{}` ({:?}) has no collision geometry below the ankle: init measures \
             the sole on it (set [sole] and the sole frames by hand)",
            tree.name(ankle),
            tree.body_links(ankle).iter().map(|&l| tree.name(l)).collect::<Vec<_>>(),
        );
    }
    let range = |f: fn(&Point3<f64>) -> f64| {
        bounds
            .iter()
            .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], p| [lo.min(f(p)), hi.max(f(p))])
    };
    let z_min = range(|p| p.z)[0];
    let contacts =
        support.iter().filter(|p| p.z <= z_min + CONTACT_BAND).map(|p| p.xy().coords).collect();
    Ok(Footprint { x: range(|p| p.x), y: range(|p| p.y), z_min, contacts, sources })
}

impl Footprint {
    /// The largest rectangle centred on the sole frame inside the footprint: \[length, width\].
    fn centred_rectangle(&self) -> [f64; 2] {
        [2.0 * (-self.x[0]).min(self.x[1]), 2.0 * (-self.y[0]).min(self.y[1])]
    }

    /// The largest rectangle along the frame's axes inside the contact points' convex hull, as
    /// its lower and upper corners \[m\].
    fn contact_rectangle(&self) -> Option<(Vector2<f64>, Vector2<f64>)> {
        Polygon::hull(&self.contacts).largest_axis_aligned_rectangle(RECTANGLE_STEP)
    }
}

/// One foot at the zero posture: its ankle and its sole frame.
struct Foot {
    /// The link that starts the foot's rigid body: the ankle frame (module doc).
    ankle: usize,
    /// The URDF's sole link, or `None` where init proposes the sole frame.
    sole_link: Option<usize>,
    /// The sole frame in the base frame.
    t_base_sole: Isometry3<f64>,
    /// The foot's collision geometry below the ankle, in the sole frame.
    footprint: Footprint,
    /// The contact rectangle centred on the sole frame: \[length, width\] \[m\].
    rectangle: [f64; 2],
}

impl Foot {
    /// The foot of the sole link `sole`: the rectangle the largest one centred on it inside
    /// the footprint's bounding box.
    fn at_sole_link(
        tree: &Tree,
        urdf_path: &Path,
        search: &SearchPath,
        sole: usize,
    ) -> Result<Foot> {
        let ankle = tree.body_link(sole);
        if ankle == tree.base {
            bail!("sole `{}` is welded to the floating base: it is not on a leg", tree.name(sole));
        }
        let (points, sources) = foot_points(tree, urdf_path, search, ankle)?;
        let t_base_sole = tree.t_base_link[sole];
        let footprint = footprint(tree, ankle, (&points, sources), &t_base_sole)?;
        let rectangle = footprint.centred_rectangle();
        if rectangle.iter().any(|&v| v <= 0.0) {
            bail!(
                "sole `{}` is not inside its foot's footprint (x {:?}, y {:?} m in the sole frame)",
                tree.name(sole),
                footprint.x,
                footprint.y
            );
        }
        Ok(Foot { ankle, sole_link: Some(sole), t_base_sole, footprint, rectangle })
    }

    /// The foot of the body started by `ankle`, its sole frame proposed (module doc): at the
    /// bottom of the collision geometry below the ankle, in the middle of the largest
    /// rectangle inside its contact points, the base's axes.
    fn proposed(tree: &Tree, urdf_path: &Path, search: &SearchPath, ankle: usize) -> Result<Foot> {
        if ankle == tree.base {
            bail!("the lowest link on a side, `{}`, is the floating base's", tree.name(ankle));
        }
        let (points, sources) = foot_points(tree, urdf_path, search, ankle)?;
        let at_base = Isometry3::identity();
        let measured = footprint(tree, ankle, (&points, sources.clone()), &at_base)?;
        let Some((lo, hi)) = measured.contact_rectangle() else {
            bail!(
                "the foot of `{}` ({}) touches the floor in {} point(s) within {} m of its lowest \
                 one, which span no area: set the sole frames and [sole] by hand",
                tree.name(ankle),
                sources.join(", "),
                measured.contacts.len(),
                CONTACT_BAND
            );
        };
        let centre = 0.5 * (lo + hi);
        let t_base_sole = Isometry3::translation(centre.x, centre.y, measured.z_min);
        let footprint = footprint(tree, ankle, (&points, sources), &t_base_sole)?;
        let rectangle = [hi.x - lo.x, hi.y - lo.y];
        Ok(Foot { ankle, sole_link: None, t_base_sole, footprint, rectangle })
    }

    /// The robot config's frame of the sole: its link, or the proposed frame as an offset
    /// from the ankle link (to 1 µm and 1 nrad: the printed value is the config's).
    fn sole_frame(&self, tree: &Tree) -> Frame {
        if let Some(sole) = self.sole_link {
            return Frame::link(tree.name(sole));
        }
        let t = tree.t_base_link[self.ankle].inverse() * self.t_base_sole;
        let (roll, pitch, yaw) = t.rotation.euler_angles();
        // Divided by the power of ten: the nearest double to the decimal, which prints short.
        let round = |v: f64, per_unit: f64| (v * per_unit).round() / per_unit + 0.0;
        Frame {
            link: tree.name(self.ankle).into(),
            xyz: t.translation.vector.into_owned().map(|v| round(v, 1e6)).into(),
            rpy: [roll, pitch, yaw].map(|v| round(v, 1e9)),
        }
    }
}

/// The feet: at the sole links where the URDF has them on both sides, else proposed at the
/// ankles ([`find_ankles`]).
fn find_feet(tree: &Tree, urdf_path: &Path) -> Result<[Foot; 2]> {
    let search = SearchPath::from_env(Vec::new());
    let [left, right] = match find_sole_links(tree) {
        Some(soles) => soles.map(|s| Foot::at_sole_link(tree, urdf_path, &search, s)),
        None => find_ankles(tree)?.map(|a| Foot::proposed(tree, urdf_path, &search, a)),
    };
    Ok([left?, right?])
}

/// The point of \[lower, upper\] closest to 0 that is `SEED_LIMIT_MARGIN` inside (the middle
/// of a narrower range).
fn seed_inside(lower: f64, upper: f64) -> f64 {
    if upper - lower <= 2.0 * SEED_LIMIT_MARGIN {
        0.5 * (lower + upper)
    } else {
        0.0f64.clamp(lower + SEED_LIMIT_MARGIN, upper - SEED_LIMIT_MARGIN)
    }
}

/// A robot name from the URDF's.
fn robot_name(urdf_name: &str) -> String {
    let s: String = urdf_name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' })
        .take(64)
        .collect();
    if s.is_empty() { "robot".into() } else { s }
}

/// Propose a robot config for the URDF at `urdf_path`, whose `urdf` key is `urdf_key`.
pub fn propose(urdf_path: &Path, urdf_key: &Path, options: &InitOptions) -> Result<Proposal> {
    let urdf = urdf_rs::read_file(urdf_path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the URDF: {e}", urdf_path.display()))?;
    let tree = Tree::new(&urdf)?;
    let feet = find_feet(&tree, urdf_path)?;
    let ankles = feet.each_ref().map(|f| f.ankle);
    let torso = find_torso(&tree, ankles);
    let (left, left_joints) = find_leg(&tree, ankles[0])?;
    let (right, right_joints) = find_leg(&tree, ankles[1])?;
    let [length, width] = feet[0].rectangle;
    let [r_length, r_width] = feet[1].rectangle;
    // To 0.1 mm, so that the printed value is the config's.
    let mm10 = |v: f64| (v * 1e4).round() / 1e4;
    let (length, width) = (mm10(length.min(r_length)), mm10(width.min(r_width)));

    // The seed: legs bent a little, everything else at 0 or just inside its limits.
    let leg_joints: Vec<usize> =
        tree.chain(ankles[0]).into_iter().chain(tree.chain(ankles[1])).collect();
    let mut straight = BTreeMap::new();
    for (j, joint) in urdf.joints.iter().enumerate() {
        if !is_dof(joint) {
            continue;
        }
        let (lo, hi) = match joint.joint_type {
            urdf_rs::JointType::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            _ => (joint.limit.lower, joint.limit.upper),
        };
        let v = if leg_joints.contains(&j) {
            if !(lo <= 0.0 && 0.0 <= hi) {
                bail!(
                    "leg joint `{}` has limits [{lo}, {hi}] that exclude the zero posture, in \
                     which init expects the soles flat and level",
                    joint.name
                );
            }
            0.0
        } else {
            seed_inside(lo, hi)
        };
        if v != 0.0 {
            straight.insert(joint.name.clone(), v);
        }
    }
    let mut seed = straight.clone();
    for joints in [left_joints, right_joints] {
        for (j, bend) in joints.iter().zip([-SEED_BEND, 2.0 * SEED_BEND, -SEED_BEND]) {
            seed.insert(urdf.joints[*j].name.clone(), bend / tree.axis_in_base(*j).y.signum());
        }
    }
    let frames = RobotFrames {
        left_sole: feet[0].sole_frame(&tree),
        right_sole: feet[1].sole_frame(&tree),
        left_ankle: Frame::link(tree.name(ankles[0])),
        right_ankle: Frame::link(tree.name(ankles[1])),
        waist: Frame::link(tree.name(tree.base)),
        torso: Frame::link(tree.name(torso)),
    };
    let name = options.name.clone().unwrap_or_else(|| robot_name(&urdf.name));
    let mut config = RobotConfig {
        name,
        urdf: urdf_key.to_owned(),
        package_path: Vec::new(),
        frames,
        sole: SoleConfig { length_m: length, width_m: width },
        home: straight,
        ik: ik_defaults(),
        joints: BTreeMap::new(),
        servo: None,
        multibody: None,
    };
    let model_at = |config: &RobotConfig| {
        RobotModel::from_urdf(&urdf, config).with_context(|| {
            format!("{}: building the model of the proposed config", urdf_path.display())
        })
    };
    let straight_model = model_at(&config)?;
    let straight_com_height = straight_model.gait_geometry().h_com();
    let leg_length = [left_joints[0], right_joints[0]]
        .iter()
        .zip(&feet)
        .map(|(&hip, foot)| {
            let joint = &urdf.joints[hip];
            let parent = tree.link_index[joint.parent.link.as_str()];
            let p_hip = tree.t_base_link[parent] * urdf_pose(&joint.origin);
            (foot.t_base_sole.inverse() * p_hip).translation.z
        })
        .sum::<f64>()
        / 2.0;
    let com_height =
        options.com_height.unwrap_or(straight_com_height - DEFAULT_COM_DROP * leg_length);
    if !(com_height.is_finite() && com_height > 0.0 && com_height < straight_com_height) {
        bail!(
            "CoM height {com_height} m: it must be positive and below the straight-legged CoM \
             height {straight_com_height:.4} m"
        );
    }

    config.home = seed;
    let model = model_at(&config)?;
    let (home, solve_ticks) = solve_home(&model, &config.ik, com_height)?;
    // 1e-10 rad keeps the soles level far within the model's 1e-6 check.
    // Mimic joints are left out: the model derives them from their masters.
    config.home = model
        .joint_names()
        .iter()
        .zip(&home)
        .enumerate()
        .filter(|(j, _)| model.mimic_of(*j).is_none())
        .map(|(_, (n, v))| (n.clone(), (v * 1e10).round() / 1e10 + 0.0))
        .filter(|(_, v)| *v != 0.0)
        .collect();
    let mut home_roles = BTreeMap::new();
    for (side, leg, joints) in [
        ("Left", &left_joints, tree.chain(ankles[0])),
        ("Right", &right_joints, tree.chain(ankles[1])),
    ] {
        for j in joints {
            let role = match leg.iter().position(|&p| p == j) {
                Some(0) => "hip pitch",
                Some(1) => "knee",
                Some(2) => "ankle pitch",
                _ => "leg",
            };
            home_roles.insert(urdf.joints[j].name.clone(), format!("{side} {role}"));
        }
    }
    for joint in &urdf.joints {
        let unit = if joint.joint_type == urdf_rs::JointType::Prismatic { "m" } else { "rad" };
        let role = home_roles.remove(&joint.name).unwrap_or_else(|| "Upper body".into());
        home_roles.insert(joint.name.clone(), format!("{role} [{unit}]"));
    }
    let model = model_at(&config)?;
    let [left_foot, _] = feet;
    Ok(Proposal {
        geometry: model.gait_geometry(),
        mass: model.mass(),
        joint_count: model.nq(),
        config,
        soles_proposed: left_foot.sole_link.is_none(),
        footprint: left_foot.footprint,
        legs: [left, right],
        leg_length,
        straight_com_height,
        com_height,
        solve_ticks,
        home_roles,
    })
}

/// `v` with `places` decimals; a value that rounds to zero prints as zero (`0.0000`), never
/// as `-0.0000`.
pub fn fixed(v: f64, places: usize) -> String {
    let s = format!("{v:.places$}");
    if s.bytes().all(|b| matches!(b, b'-' | b'0' | b'.')) { format!("{:.places$}", 0.0) } else { s }
}

/// `v` with `places` decimals and its sign (`+0.0057`, `-0.1052`); a value that rounds to
/// zero prints as `0.0000`, without a sign.
pub fn signed(v: f64, places: usize) -> String {
    let s = fixed(v, places);
    if v > 0.0 && s.bytes().any(|b| matches!(b, b'1'..=b'9')) { format!("+{s}") } else { s }
}

/// The CoM and feet at home as `wpg robot init` and `check` print them: the CoM's height
/// above the soles and above the ankles, its offset from the ankles' midpoint, the feet
/// distance.
pub fn home_geometry(g: &GaitGeometry) -> String {
    let mid = ankles_midpoint(g);
    format!(
        "CoM {:.4} m above the soles, {:.4} m above the ankles, {} / {} m from the ankles' \
         midpoint (x / y); feet {:.4} m apart",
        g.h_com(),
        g.h_sag(),
        signed(g.home_com[0] - mid[0], 4),
        signed(g.home_com[1] - mid[1], 4),
        g.home_feet_distance()
    )
}

/// The ankles' midpoint at home, gait world frame (the soles are level at home, so an ankle's
/// offset in its sole frame is one in world, turned by the sole's yaw) \[m\].
pub fn ankles_midpoint(g: &GaitGeometry) -> [f64; 2] {
    let ankle = |sole: &wpg_common::msgs::FootPose, a: &[f64; 3]| {
        let (s, c) = sole.yaw.sin_cos();
        [sole.x + c * a[0] - s * a[1], sole.y + s * a[0] + c * a[1]]
    };
    let (l, r) =
        (ankle(&g.home_lsole, &g.l_ankle_in_sole), ankle(&g.home_rsole, &g.r_ankle_in_sole));
    [0.5 * (l[0] + r[0]), 0.5 * (l[1] + r[1])]
}

fn pose_of(t: &Isometry3<f64>) -> Pose {
    Pose { position: t.translation.vector.into(), orientation: quat_to_xyzw(&t.rotation) }
}

/// The joint positions that hold the soles of `model` where they are at its home, the waist
/// as it is, and put the CoM over the ankles' midpoint `com_height` above the soles; the
/// number of IK ticks it took.
fn solve_home(model: &RobotModel, ik: &IkConfig, com_height: f64) -> Result<(Vec<f64>, usize)> {
    let mut solver = WholeBodyIk::new(model, ik)?;
    let mut data = KinematicsData::new(model);
    data.update(model, &model.t_world_base_home(), model.home());
    let f = model.task_frames();
    let t_lsole = data.t_world_frame(model, f.left_sole);
    let t_rsole = data.t_world_frame(model, f.right_sole);
    let ankles = 0.5
        * (data.t_world_frame(model, f.left_ankle).translation.vector
            + data.t_world_frame(model, f.right_ankle).translation.vector);
    let soles_z = 0.5 * (t_lsole.translation.z + t_rsole.translation.z);
    let start = data.com();
    let goal = Vector3::new(ankles.x, ankles.y, soles_z + com_height);
    let mut reference =
        CartesianRef::empty(Header::new(model.name(), 0, SOLVE_DT, 0), SagittalState::default());
    reference.t_world_lsole = pose_of(&t_lsole);
    reference.t_world_rsole = pose_of(&t_rsole);
    reference.waist_orientation = quat_to_xyzw(&data.t_world_frame(model, f.waist).rotation);
    let mut last = None;
    for tick in 0..SOLVE_MAX_TICKS {
        let s = ((tick + 1) as f64 / SOLVE_RAMP_TICKS as f64).min(1.0);
        reference.com = (start + s * (goal - start)).into();
        reference.header.tick = tick as u64;
        let r = solver.solve(model, &reference, SOLVE_DT);
        let e = &r.errors;
        if s >= 1.0
            && e.com < SOLVE_TOLERANCE
            && e.feet_position.max(e.feet_orientation) < SOLVE_TOLERANCE
        {
            return Ok((r.q.clone(), tick + 1));
        }
        last = Some((e.com, e.feet_position, r.status.clone(), r.at_position_limit.clone()));
    }
    let (com, feet, status, at_limit) = last.expect("SOLVE_MAX_TICKS > 0");
    let at_limit: Vec<&str> =
        at_limit.iter().map(|&j| model.joint_names()[usize::from(j)].as_str()).collect();
    bail!(
        "the IK could not bring the CoM {com_height} m above the soles over the ankles in \
         {SOLVE_MAX_TICKS} ticks: CoM {com:.2e} m and feet {feet:.2e} m from their targets, \
         status {status:?}, joints at a limit {at_limit:?} (try another --com-height)"
    )
}

/// Width of the comment lines of [`Proposal::to_toml`] \[characters\].
const COMMENT_WIDTH: usize = 92;

/// `text` as `#` comment lines of at most [`COMMENT_WIDTH`] characters (longer words alone).
fn comment(w: &mut String, text: &str) {
    let mut line = String::from("#");
    for word in text.split_whitespace() {
        if line.len() > 1 && line.len() + 1 + word.len() > COMMENT_WIDTH {
            w.push_str(&line);
            w.push('\n');
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(word);
    }
    w.push_str(&line);
    w.push('\n');
}

impl Proposal {
    /// The proposal as a commented robot config.
    pub fn to_toml(&self) -> String {
        let c = &self.config;
        let g = &self.geometry;
        let f = &self.footprint;
        let q = |s: &str| toml::Value::String(s.to_owned()).to_string();
        let key = |s: &str| {
            let bare = s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
            if bare { s.to_owned() } else { q(s) }
        };
        let mut s = String::new();
        let w = &mut s;
        let _ = writeln!(
            w,
            "# Robot config proposed by `wpg robot init` ({} joints, {:.2} kg). Deserialises into\n\
             # wpg_common::config::RobotConfig. Lengths in m, angles in rad. Check it with\n\
             # `wpg robot check`.\n",
            self.joint_count, self.mass
        );
        let _ = writeln!(
            w,
            "# Robot name: the `{{robot}}` segment of every key expression (letters, digits, '_', '-').\n\
             name = {}\n\
             # URDF of the robot: a path relative to this file, or package://PKG/path.\n\
             urdf = {}\n",
            q(&c.name),
            q(&c.urdf.to_string_lossy())
        );
        let fr = &c.frames;
        let _ = writeln!(w, "[frames]");
        if !self.soles_proposed {
            let _ = writeln!(
                w,
                "# Left / right sole frame (URDF link): centre of the sole's contact rectangle, z \
                 up, x\n# forward (the lowest link named `*sole*` on each side).\n\
                 left_sole = {}\n\
                 right_sole = {}",
                q(&fr.left_sole.link),
                q(&fr.right_sole.link)
            );
        }
        let _ = writeln!(
            w,
            "# Left / right ankle frame (URDF link): the foot's rigid body, its origin on the ankle\n\
             # axes, {:.4} m above the sole and {} m ahead of its centre; the stance point of\n\
             # the virtual leg (eq. 15).\n\
             left_ankle = {}\n\
             right_ankle = {}\n\
             # Waist frame (URDF link) whose orientation the IK holds (level 2): the floating base.\n\
             waist = {}\n\
             # Torso frame (URDF link) whose roll the IK holds (level 3): the first body above the\n\
             # waist from which the upper limbs branch.\n\
             torso = {}\n",
            g.l_ankle_in_sole[2],
            signed(g.l_ankle_in_sole[0], 4),
            q(&fr.left_ankle.link),
            q(&fr.right_ankle.link),
            q(&fr.waist.link),
            q(&fr.torso.link)
        );
        if self.soles_proposed {
            comment(
                w,
                &format!(
                    "Left / right sole frame: centre of the sole's contact rectangle, z up, x \
                     forward. The URDF has no sole link, so init proposes them on the bottom \
                     face of the foot's collision geometry under the ankle ({}): the {} points \
                     within {} mm of its lowest point touch the floor, and the frame is the \
                     centre of the largest rectangle inside them along the floating base's axes \
                     at the zero posture (x forward, z up), fixed to the ankle link.",
                    f.sources.join(", "),
                    f.contacts.len(),
                    CONTACT_BAND * 1e3
                ),
            );
            for (key, frame) in [("left_sole", &fr.left_sole), ("right_sole", &fr.right_sole)] {
                let v = |x: &[f64; 3]| x.map(|c| toml::Value::Float(c).to_string()).join(", ");
                let _ = writeln!(
                    w,
                    "[frames.{key}]\n\
                     # URDF link the frame is fixed to: the ankle.\n\
                     link = {}\n\
                     # Origin of the frame in the link frame [m].\n\
                     xyz = [{}]\n\
                     # Orientation in the link frame: roll, pitch, yaw about its x, y, z axes [rad].\n\
                     rpy = [{}]\n",
                    q(&frame.link),
                    v(&frame.xyz),
                    v(&frame.rpy)
                );
            }
        }
        let rectangle = if self.soles_proposed {
            "the rectangle is the largest one inside the contact points, centred on the sole \
             frame (both feet)"
        } else {
            "the rectangle is the largest one centred on the sole frame inside that box (both \
             feet)"
        };
        comment(
            w,
            &format!(
                "Measured on the foot's collision geometry below the ankle ({}): x {} .. {} m, \
                 y {} .. {} m in the sole frame, lowest point {} m; {rectangle}.",
                f.sources.join(", "),
                signed(f.x[0], 4),
                signed(f.x[1], 4),
                signed(f.y[0], 4),
                signed(f.y[1], 4),
                signed(f.z_min, 4),
            ),
        );
        let _ = writeln!(
            w,
            "[sole]\n\
             # Heel-to-toe length l of the sole's contact rectangle (eq. 19) [m].\n\
             length_m = {}\n\
             # Width of the sole's contact rectangle [m].\n\
             width_m = {}\n",
            c.sole.length_m, c.sole.width_m
        );
        comment(
            w,
            &format!(
                "Walking home posture [rad or m]; joints not listed are at 0. Solved by the \
                 whole-body IK ({} ticks) from the legs' hip, knee and ankle pitch joints bent by \
                 -{SEED_BEND}, {}, -{SEED_BEND} rad about the lateral axis (left {}, right {}), \
                 the soles held flat and level, the CoM brought over the ankles {:.4} m above the \
                 soles (straight legs: {:.4} m; leg length {:.4} m); joints outside the legs at 0 \
                 or {SEED_LIMIT_MARGIN} inside a limit. Measured: {}.",
                self.solve_ticks,
                2.0 * SEED_BEND,
                self.legs[0].pitch.join(", "),
                self.legs[1].pitch.join(", "),
                self.com_height,
                self.straight_com_height,
                self.leg_length,
                home_geometry(g)
            ),
        );
        let _ = writeln!(w, "[home]");
        for (joint, v) in &c.home {
            let _ = writeln!(w, "# {}.\n{} = {v}", self.home_roles[joint], key(joint));
        }
        let ik = &c.ik;
        let solver = match ik.solver {
            IkSolver::Nullspace => "nullspace",
            IkSolver::Clarabel => "clarabel",
            IkSolver::Osqp => "osqp",
        };
        let _ = writeln!(
            w,
            "\n[ik]\n\
             # Task gains lambda per tick of the strict-priority stack, 0..1 (1 corrects the whole error\n\
             # in one tick): level 1 feet contacts (6-D each) [-].\n\
             gain_feet = {:?}\n\
             # Level 2: whole-body CoM position [-].\n\
             gain_com = {:?}\n\
             # Level 2: waist orientation [-].\n\
             gain_waist = {:?}\n\
             # Level 3: torso roll [-].\n\
             gain_torso = {:?}\n\
             # Level 4: whole posture towards [home] [-].\n\
             gain_posture = {:?}\n\
             # Level 3 also holds the centroidal yaw momentum at that of the robot turning rigidly with\n\
             # the waist reference [true/false].\n\
             yaw_momentum = {}\n\
             # Damping of the least-squares solves (singularity robustness) [-].\n\
             damping = {:e}\n\
             # Re-linearised solver passes per tick [count].\n\
             iterations = {}\n\
             # Solver of the constrained levels: \"nullspace\", \"clarabel\" or \"osqp\".\n\
             solver = \"{solver}\"\n\n\
             # No [joints] overrides: the URDF's position and velocity limits apply as they are.\n\
             # No [multibody] section: `wpg robot calibrate` identifies it on this config.\n",
            ik.gain_feet,
            ik.gain_com,
            ik.gain_waist,
            ik.gain_torso,
            ik.gain_posture,
            ik.yaw_momentum,
            ik.damping,
            ik.iterations
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 6-joint-per-leg biped whose left and right feet carry `foot` (URDF collision
    /// geometry, the foot frame at the ankle, the sole 0.05 m below it), soles named `sole`.
    fn biped(foot: &str, sole: &str) -> String {
        let inertial = |m: f64| {
            format!(
                "<inertial><mass value=\"{m}\"/><inertia ixx=\"0.01\" ixy=\"0\" ixz=\"0\" \
                 iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"/></inertial>"
            )
        };
        let mut s = format!(
            "<robot name=\"test biped\"><link name=\"pelvis\">{}</link>",
            inertial(20.0).replace("<mass", "<origin xyz=\"0 0 0.1\"/><mass")
        );
        for (side, y) in [("l", 0.1), ("r", -0.1)] {
            let joints = [
                ("hip_yaw", "0 0 1", format!("0 {y} -0.05")),
                ("hip_roll", "1 0 0", "0 0 0".into()),
                ("hip_pitch", "0 1 0", "0 0 0".into()),
                ("knee", "0 1 0", "0 0 -0.4".into()),
                ("ankle_pitch", "0 1 0", "0 0 -0.4".into()),
                ("ankle_roll", "1 0 0", "0 0 0".into()),
            ];
            let mut parent = "pelvis".to_owned();
            for (name, axis, xyz) in joints {
                let child = format!("{side}_{name}_link");
                let (lo, hi) = if name == "knee" { (0.0, 2.5) } else { (-1.5, 1.5) };
                let geometry = if name == "ankle_roll" { foot } else { "" };
                s += &format!(
                    "<link name=\"{child}\">{}{geometry}</link><joint name=\"{side}_{name}\" \
                     type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{child}\"/>\
                     <origin xyz=\"{xyz}\"/><axis xyz=\"{axis}\"/><limit lower=\"{lo}\" \
                     upper=\"{hi}\" velocity=\"10\" effort=\"100\"/></joint>",
                    inertial(1.0)
                );
                parent = child;
            }
            s += &format!(
                "<link name=\"{side}_{sole}\"/><joint name=\"{side}_sole_joint\" type=\"fixed\">\
                 <parent link=\"{parent}\"/><child link=\"{side}_{sole}\"/>\
                 <origin xyz=\"0 0 -0.05\"/></joint>"
            );
        }
        s + "</robot>"
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn scratch(test: &str) -> PathBuf {
        std::env::temp_dir().join(format!("wpg-robot-init-{}-{test}", std::process::id()))
    }

    /// An ASCII STL mesh, relative to the URDF: a 0.2 x 0.1 m sole face below the ankle and a
    /// wider face above it, which the sole ignores.
    #[test]
    fn sole_from_an_ascii_stl_below_the_ankle() {
        let dir = scratch("ascii");
        let facet = |v: [[f64; 3]; 3]| {
            let mut f = String::from("facet normal 0 0 1\nouter loop\n");
            for p in v {
                f += &format!("vertex {} {} {}\n", p[0], p[1], p[2]);
            }
            f + "endloop\nendfacet\n"
        };
        let (x0, x1, y, z) = (-0.08, 0.12, 0.05, -0.05);
        let stl = format!(
            "solid foot\n{}{}{}endsolid foot\n",
            facet([[x0, -y, z], [x1, -y, z], [x1, y, z]]),
            facet([[x0, -y, z], [x1, y, z], [x0, y, z]]),
            facet([[-0.3, -0.2, 0.02], [0.3, -0.2, 0.02], [0.3, 0.2, 0.02]]),
        );
        write(&dir, "foot.stl", &stl);
        let foot = "<collision><geometry><mesh filename=\"foot.stl\"/></geometry></collision>";
        let urdf = write(&dir, "biped.urdf", &biped(foot, "sole"));
        let p = propose(&urdf, Path::new("biped.urdf"), &InitOptions::default()).unwrap();
        let f = &p.config.frames;
        assert_eq!([&f.left_sole, &f.right_sole], [&Frame::link("l_sole"), &Frame::link("r_sole")]);
        let links = [&f.left_ankle, &f.waist, &f.torso].map(|f| f.link.as_str());
        assert_eq!(links, ["l_ankle_roll_link", "pelvis", "pelvis"]);
        assert_eq!(p.footprint.x, [x0, x1].map(|v| v as f32 as f64));
        // Centred on the sole frame: cut at the heel, 0.08 m behind it.
        assert_eq!((p.config.sole.length_m, p.config.sole.width_m), (0.16, 0.1));
        assert_eq!(p.config.name, "test_biped");
        assert!(p.config.home["l_knee"] > 0.3, "{:?}", p.config.home);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn numbers_that_round_to_zero_print_as_zero_without_a_sign() {
        assert_eq!([fixed(-1e-12, 4), fixed(-0.0, 4), fixed(0.0, 2)], ["0.0000", "0.0000", "0.00"]);
        assert_eq!([fixed(-0.34337, 4), fixed(0.00005, 4)], ["-0.3434", "0.0001"]);
        assert_eq!([signed(-4e-5, 4), signed(4e-5, 4), signed(0.0, 4)], ["0.0000"; 3]);
        assert_eq!([signed(0.0178, 4), signed(-0.1052, 4)], ["+0.0178", "-0.1052"]);
    }

    /// `init` on the test biped with `foot` and no sole link, written to `dir/name`: the
    /// proposal, after checking that its TOML loads as the proposal.
    fn propose_soleless(dir: &Path, name: &str, foot: &str) -> Proposal {
        let urdf = write(dir, name, &biped(foot, "contact"));
        let p = propose(&urdf, &urdf, &InitOptions::default()).unwrap_or_else(|e| panic!("{e:#}"));
        let text = p.to_toml();
        let config: RobotConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(config, p.config, "{text}");
        let comments = text.replace("\n# ", " ");
        assert!(p.soles_proposed && comments.contains("The URDF has no sole link"), "{text}");
        p
    }

    /// The proposed left sole frame (an offset from the ankle roll link, no rotation) and the
    /// sole: xyz \[m\], \[length, width\] \[m\].
    fn proposed_sole(p: &Proposal) -> ([f64; 3], [f64; 2]) {
        let f = &p.config.frames.left_sole;
        assert_eq!((f.link.as_str(), f.rpy), ("l_ankle_roll_link", [0.0; 3]));
        assert_eq!(p.config.frames.left_ankle, Frame::link("l_ankle_roll_link"));
        (f.xyz, [p.config.sole.length_m, p.config.sole.width_m])
    }

    fn near(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    /// Without sole links, the sole frames are proposed on the bottom of the foot's collision
    /// shapes (the ankle 0.8 m below the hips), centred on the largest rectangle inside their
    /// contact points.
    #[test]
    fn sole_frames_proposed_on_boxes_spheres_cylinders_and_capsules() {
        let dir = scratch("proposed");
        let shape = |xyz: &str, rpy: &str, geometry: &str| {
            format!(
                "<collision><origin xyz=\"{xyz}\" rpy=\"{rpy}\"/><geometry>{geometry}</geometry>\
                 </collision>"
            )
        };
        // A box 3 cm ahead of the ankle, its bottom 5 cm below it.
        let bx = shape("0.03 0 -0.04", "0 0 0", "<box size=\"0.2 0.1 0.02\"/>");
        let (xyz, sole) = proposed_sole(&propose_soleless(&dir, "box.urdf", &bx));
        assert!(near(&xyz, &[0.03, 0.0, -0.05], 1e-9) && near(&sole, &[0.2, 0.1], 1e-9));
        // Four contact spheres, the heel's 5 cm apart and the toe's 6 cm (a Unitree G1 foot):
        // the rectangle takes the heel's width.
        let spheres: String =
            [("-0.05", "0.025"), ("-0.05", "-0.025"), ("0.12", "0.03"), ("0.12", "-0.03")]
                .iter()
                .map(|(x, y)| {
                    shape(&format!("{x} {y} -0.03"), "0 0 0", "<sphere radius=\"0.005\"/>")
                })
                .collect();
        let p = propose_soleless(&dir, "spheres.urdf", &spheres);
        assert_eq!(p.footprint.contacts.len(), 4);
        let (xyz, sole) = proposed_sole(&p);
        assert!(near(&xyz, &[0.035, 0.0, -0.035], 1e-6), "{xyz:?}");
        assert!(near(&sole, &[0.17, 0.05], 1e-4), "{sole:?}");
        // Two cylinders lying across the foot at the heel and the toe: lines of contact; two
        // capsules along it, 8 cm apart, their spheres' centres 0.2 m apart.
        let pair = |origins: [&str; 2], rpy: &str, geometry: &str| -> String {
            origins.iter().map(|xyz| shape(xyz, rpy, geometry)).collect()
        };
        let quarter = std::f64::consts::FRAC_PI_2;
        let cases = [
            (
                "cylinders",
                pair(
                    ["-0.06 0 -0.04", "0.1 0 -0.04"],
                    &format!("{quarter} 0 0"),
                    "<cylinder radius=\"0.01\" length=\"0.1\"/>",
                ),
                [0.02, 0.0, -0.05],
                [0.16, 0.1],
            ),
            (
                "capsules",
                pair(
                    ["0.01 0.04 -0.03", "0.01 -0.04 -0.03"],
                    &format!("0 {quarter} 0"),
                    "<capsule radius=\"0.02\" length=\"0.2\"/>",
                ),
                [0.01, 0.0, -0.05],
                [0.2, 0.08],
            ),
        ];
        for (name, foot, at, size) in cases {
            let (xyz, sole) =
                proposed_sole(&propose_soleless(&dir, &format!("{name}.urdf"), &foot));
            assert!(near(&xyz, &at, 1e-6) && near(&sole, &size, 1e-4), "{name}: {xyz:?} {sole:?}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn unmeasurable_feet_are_refused_by_name() {
        let dir = scratch("refused");
        let refused = |name: &str, foot: &str, sole: &str| {
            let urdf = write(&dir, name, &biped(foot, sole));
            propose(&urdf, &urdf, &InitOptions::default()).unwrap_err().to_string()
        };
        let dae = "<collision><geometry><mesh filename=\"foot.dae\"/></geometry></collision>";
        for sole in ["sole", "contact"] {
            let e = refused("dae.urdf", dae, sole);
            assert!(
                e.contains("link `l_ankle_roll_link`: collision mesh `foot.dae` is not an STL"),
                "{e}"
            );
        }
        // A foot without collision geometry: no sole to find.
        let e = refused("bare.urdf", "", "contact");
        assert!(
            e.contains("the foot of `l_ankle_roll_link`") && e.contains("no collision geometry"),
            "{e}"
        );
        // A single lying cylinder touches the floor along a line.
        let roll = "<collision><origin rpy=\"1.5707963267948966 0 0\"/><geometry><cylinder \
                    radius=\"0.05\" length=\"0.1\"/></geometry></collision>";
        let e = refused("roll.urdf", roll, "contact");
        assert!(e.contains("span no area") && e.contains("l_ankle_roll_link cylinder"), "{e}");
        let bx = "<collision><geometry><box size=\"0.2 0.1 0.02\"/></geometry></collision>";
        let options = InitOptions { com_height: Some(2.0), ..InitOptions::default() };
        let urdf = write(&dir, "box.urdf", &biped(bx, "sole"));
        let e = propose(&urdf, &urdf, &options).unwrap_err().to_string();
        assert!(e.contains("CoM height 2 m"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
