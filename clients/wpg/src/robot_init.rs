//! `wpg robot init URDF`: propose a robot config for a new URDF.
//!
//! - Frames: the sole links are the links whose name contains `sole`, the lowest one on
//!   each side of the base (left: +y at the zero posture); the ankle is the link that starts
//!   the sole's rigid body (the child of the last movable joint above the sole, whose origin
//!   is on the ankle axes); the waist is the floating base; the torso is the first body above
//!   the waist from which several limbs branch (arms, head), or the waist itself.
//! - Sole: the collision geometry of the foot's rigid body in the sole frame, below the
//!   ankle: box corners and STL mesh vertices (binary or ASCII); other shapes are refused.
//!   The rectangle is the largest one centred on the sole frame inside their bounding box.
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
use nalgebra::{Isometry3, Point3, Vector3};
use wpg_common::config::{Frame, IkConfig, IkSolver, RobotConfig, RobotFrames, SoleConfig};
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

/// The lowest link named `*sole*` on each side of the base: \[left, right\].
fn find_soles(tree: &Tree) -> Result<[usize; 2]> {
    let candidates: Vec<usize> = (0..tree.urdf.links.len())
        .filter(|&l| tree.name(l).to_lowercase().contains("sole"))
        .collect();
    let lowest = |left: bool| {
        candidates
            .iter()
            .copied()
            .filter(|&l| {
                let y = tree.t_base_link[l].translation.y;
                if left { y > 1e-3 } else { y < -1e-3 }
            })
            .min_by(|&a, &b| {
                tree.t_base_link[a].translation.z.total_cmp(&tree.t_base_link[b].translation.z)
            })
    };
    match (lowest(true), lowest(false)) {
        (Some(l), Some(r)) => Ok([l, r]),
        _ => {
            let feet: Vec<&str> = (0..tree.urdf.links.len())
                .map(|l| tree.name(l))
                .filter(|n| {
                    let n = n.to_lowercase();
                    n.contains("foot") || n.contains("ankle") || n.contains("sole")
                })
                .collect();
            bail!(
                "no sole link on both sides: a sole frame is a link whose name contains `sole` \
                 (centre of the sole's contact rectangle, z up, x forward), one left (+y) and one \
                 right of the base `{}`; links that look like feet: {feet:?}",
                tree.name(tree.base)
            )
        }
    }
}

/// The first body above the waist from which several limbs branch.
fn find_torso(tree: &Tree, soles: [usize; 2]) -> usize {
    let mut body = tree.base;
    loop {
        let up: Vec<usize> = tree
            .body_children(body)
            .into_iter()
            .filter(|&j| soles.iter().all(|&s| !tree.subtree_contains(j, s)))
            .collect();
        match up[..] {
            [j] => body = tree.child_of(j),
            _ => return body,
        }
    }
}

/// The hip, knee and ankle pitch joints of the leg down to `sole`.
fn find_leg(tree: &Tree, sole: usize) -> Result<(Leg, [usize; 3])> {
    let pitch: Vec<usize> = tree
        .chain(sole)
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
            tree.name(sole),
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

/// The collision geometry of the body of `ankle` below the ankle, in the frame of `sole`.
fn footprint(
    tree: &Tree,
    urdf_path: &Path,
    search: &SearchPath,
    sole: usize,
    ankle: usize,
) -> Result<Footprint> {
    let t_sole_base = tree.t_base_link[sole].inverse();
    let ankle_z = (t_sole_base * tree.t_base_link[ankle]).translation.z;
    let mut points = Vec::new();
    let mut sources = Vec::new();
    for l in tree.body_links(ankle) {
        let link = &tree.urdf.links[l];
        for c in &link.collision {
            let t = t_sole_base * tree.t_base_link[l] * urdf_pose(&c.origin);
            match &c.geometry {
                urdf_rs::Geometry::Box { size } => {
                    let h = Vector3::from(size.0) / 2.0;
                    for k in 0..8 {
                        let s = |b: usize| if k >> b & 1 == 1 { 1.0 } else { -1.0 };
                        points.push(t * Point3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z));
                    }
                    sources.push(format!("{} box", link.name));
                }
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let lower = filename.to_lowercase();
                    if !lower.ends_with(".stl") {
                        bail!(
                            "link `{}`: collision mesh `{filename}` is not an STL file (only \
                             boxes and STL meshes are measured): set [sole] by hand",
                            link.name
                        );
                    }
                    let path = resources::resolve(filename, dir_of(urdf_path), search)
                        .with_context(|| format!("link `{}`: collision mesh", link.name))?;
                    let s = scale.as_ref().map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0));
                    for v in stl_vertices(&path)? {
                        points.push(t * Point3::from(v.coords.component_mul(&s)));
                    }
                    sources.push(format!("{} mesh {filename}", link.name));
                }
                other => bail!(
                    "link `{}`: collision geometry {other:?} is not measured (only boxes and STL \
                     meshes are): set [sole] by hand",
                    link.name
                ),
            }
        }
    }
    sources.dedup();
    let below: Vec<&Point3<f64>> = points.iter().filter(|p| p.z < ankle_z).collect();
    if below.is_empty() {
        bail!(
            "the foot of `{}` ({:?}) has no collision geometry below the ankle `{}`: set [sole] \
             by hand",
            tree.name(sole),
            tree.body_links(ankle).iter().map(|&l| tree.name(l)).collect::<Vec<_>>(),
            tree.name(ankle)
        );
    }
    let range = |f: fn(&Point3<f64>) -> f64| {
        below
            .iter()
            .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], p| [lo.min(f(p)), hi.max(f(p))])
    };
    Ok(Footprint { x: range(|p| p.x), y: range(|p| p.y), z_min: range(|p| p.z)[0], sources })
}

impl Footprint {
    /// The largest rectangle centred on the sole frame inside the footprint: \[length, width\].
    fn centred_rectangle(&self) -> [f64; 2] {
        [2.0 * (-self.x[0]).min(self.x[1]), 2.0 * (-self.y[0]).min(self.y[1])]
    }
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
    let soles = find_soles(&tree)?;
    let ankles = soles.map(|s| tree.body_link(s));
    for (s, a) in soles.iter().zip(&ankles) {
        if *a == tree.base {
            bail!("sole `{}` is welded to the floating base: it is not on a leg", tree.name(*s));
        }
    }
    let torso = find_torso(&tree, soles);
    let (left, left_joints) = find_leg(&tree, soles[0])?;
    let (right, right_joints) = find_leg(&tree, soles[1])?;
    let search = SearchPath::from_env(Vec::new());
    let foot = footprint(&tree, urdf_path, &search, soles[0], ankles[0])?;
    let right_foot = footprint(&tree, urdf_path, &search, soles[1], ankles[1])?;
    let [length, width] = foot.centred_rectangle();
    let [r_length, r_width] = right_foot.centred_rectangle();
    if length <= 0.0 || width <= 0.0 {
        bail!(
            "sole `{}` is not inside its foot's footprint (x {:?}, y {:?} m in the sole frame)",
            tree.name(soles[0]),
            foot.x,
            foot.y
        );
    }
    // To 0.1 mm, so that the printed value is the config's.
    let mm10 = |v: f64| (v * 1e4).round() / 1e4;
    let (length, width) = (mm10(length.min(r_length)), mm10(width.min(r_width)));

    // The seed: legs bent a little, everything else at 0 or just inside its limits.
    let leg_joints: Vec<usize> =
        tree.chain(soles[0]).into_iter().chain(tree.chain(soles[1])).collect();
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
        left_sole: Frame::link(tree.name(soles[0])),
        right_sole: Frame::link(tree.name(soles[1])),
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
        .zip(&soles)
        .map(|(&hip, &sole)| {
            let joint = &urdf.joints[hip];
            let parent = tree.link_index[joint.parent.link.as_str()];
            let p_hip = tree.t_base_link[parent] * urdf_pose(&joint.origin);
            (tree.t_base_link[sole].inverse() * p_hip).translation.z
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
        ("Left", &left_joints, tree.chain(soles[0])),
        ("Right", &right_joints, tree.chain(soles[1])),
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
    Ok(Proposal {
        geometry: model.gait_geometry(),
        mass: model.mass(),
        joint_count: model.nq(),
        config,
        footprint: foot,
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
        let _ = writeln!(
            w,
            "[frames]\n\
             # Left / right sole frame (URDF link): centre of the sole's contact rectangle, z up, x\n\
             # forward (the lowest link named `*sole*` on each side).\n\
             left_sole = {}\n\
             right_sole = {}\n\
             # Left / right ankle frame (URDF link): the foot's rigid body, its origin on the ankle\n\
             # axes, {:.4} m above the sole and {} m ahead of its centre; the stance point of\n\
             # the virtual leg (eq. 15).\n\
             left_ankle = {}\n\
             right_ankle = {}\n\
             # Waist frame (URDF link) whose orientation the IK holds (level 2): the floating base.\n\
             waist = {}\n\
             # Torso frame (URDF link) whose roll the IK holds (level 3): the first body above the\n\
             # waist from which the upper limbs branch.\n\
             torso = {}\n",
            q(&fr.left_sole.link),
            q(&fr.right_sole.link),
            g.l_ankle_in_sole[2],
            signed(g.l_ankle_in_sole[0], 4),
            q(&fr.left_ankle.link),
            q(&fr.right_ankle.link),
            q(&fr.waist.link),
            q(&fr.torso.link)
        );
        comment(
            w,
            &format!(
                "Measured on the foot's collision geometry below the ankle ({}): x {} .. {} m, \
                 y {} .. {} m in the sole frame, lowest point {} m; the \
                 rectangle is the largest one centred on the sole frame inside that box (both \
                 feet).",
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

    #[test]
    fn unmeasurable_feet_and_missing_soles_are_refused_by_name() {
        let dir = scratch("refused");
        let cylinder = "<collision><geometry><cylinder radius=\"0.05\" length=\"0.1\"/>\
                        </geometry></collision>";
        let urdf = write(&dir, "cylinder.urdf", &biped(cylinder, "sole"));
        let e = propose(&urdf, &urdf, &InitOptions::default()).unwrap_err().to_string();
        assert!(e.contains("link `l_ankle_roll_link`") && e.contains("Cylinder"), "{e}");
        let dae = "<collision><geometry><mesh filename=\"foot.dae\"/></geometry></collision>";
        let urdf = write(&dir, "dae.urdf", &biped(dae, "sole"));
        let e = propose(&urdf, &urdf, &InitOptions::default()).unwrap_err().to_string();
        assert!(e.contains("`foot.dae` is not an STL file"), "{e}");
        let bx = "<collision><geometry><box size=\"0.2 0.1 0.02\"/></geometry></collision>";
        let urdf = write(&dir, "nosole.urdf", &biped(bx, "contact"));
        let e = propose(&urdf, &urdf, &InitOptions::default()).unwrap_err().to_string();
        assert!(e.contains("no sole link") && e.contains("l_ankle_roll_link"), "{e}");
        let options = InitOptions { com_height: Some(2.0), ..InitOptions::default() };
        let urdf = write(&dir, "box.urdf", &biped(bx, "sole"));
        let e = propose(&urdf, &urdf, &options).unwrap_err().to_string();
        assert!(e.contains("CoM height 2 m"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
