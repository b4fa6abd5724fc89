//! The gait on the ground: footprints, the support polygon, the CoM and the ZMPs, and the
//! reference frames of the CoM and the soles, all in the world frame.

use std::collections::VecDeque;

use foxglove::messages::{
    FrameTransforms, LinePrimitive, Point3, SceneEntity, SceneEntityDeletion, SceneUpdate,
    SpherePrimitive, Vector3, line_primitive, scene_entity_deletion,
};
use nalgebra::{Isometry3, Translation3, Vector2};
use wpg_common::geometry::{sole_corners, support_polygon};
use wpg_common::msgs::{CartesianRef, FootPose, GaitState, Side, SimState, Support};
use wpg_model::quat_from_xyzw;

use crate::body::{WORLD_FRAME, color, frame_transform, isometry, pose};
use crate::timestamp;

/// The reference CoM's frame: at the `CartesianRef`'s CoM, oriented as its waist.
pub const REF_COM_FRAME: &str = "reference/com";
/// The reference left sole's frame (`CartesianRef::t_world_lsole`).
pub const REF_LSOLE_FRAME: &str = "reference/l_sole";
/// The reference right sole's frame (`CartesianRef::t_world_rsole`).
pub const REF_RSOLE_FRAME: &str = "reference/r_sole";

/// How many landed footprints the scene keeps, the latest.
const MAX_FOOTPRINTS: usize = 256;
/// A grounded foot this close to that foot's last footprint is still on it \[m, rad\].
const SAME_FOOTPRINT: f64 = 1e-4;
/// Diameter of the spheres marking points (CoM, ZMPs, CoP) \[m\].
const MARKER: f64 = 0.03;
/// Width of the drawn lines \[m\].
const LINE: f64 = 0.005;

const LANDED: [f64; 4] = [0.1, 0.4, 0.9, 1.0];
const SUPPORT: [f64; 4] = [0.1, 0.7, 0.2, 1.0];
const PLAN: [f64; 4] = [0.9, 0.6, 0.1, 1.0];
const PLANNED: [f64; 4] = [0.9, 0.6, 0.1, 0.6];
const COM: [f64; 4] = [0.1, 0.2, 0.9, 1.0];
const ZMP_REF: [f64; 4] = [0.1, 0.7, 0.2, 1.0];
const ZMP: [f64; 4] = [0.9, 0.1, 0.1, 1.0];
const COP: [f64; 4] = [0.9, 0.1, 0.9, 1.0];
const COM_MEASURED: [f64; 4] = [0.5, 0.2, 0.9, 1.0];

/// The gait's scene, with the footprints the walk has left so far.
pub struct GaitScene {
    /// Sole length and width \[m\].
    sole_length: f64,
    sole_width: f64,
    landed: VecDeque<(Side, FootPose)>,
}

impl GaitScene {
    /// The scene of a robot whose soles are `sole_length` × `sole_width` \[m\].
    pub fn new(sole_length: f64, sole_width: f64) -> Self {
        GaitScene { sole_length, sole_width, landed: VecDeque::new() }
    }

    /// The footprints left so far, oldest first (at most the latest 256).
    pub fn landed(&self) -> impl Iterator<Item = &(Side, FootPose)> {
        self.landed.iter()
    }

    /// The reference frames of tick `r` (CoM, left and right sole), stamped `ns`; `None` if a
    /// quaternion of the reference is not of unit norm.
    pub fn reference_frames(r: &CartesianRef, ns: u64) -> Option<FrameTransforms> {
        let [x, y, z] = r.com;
        let com = Isometry3::from_parts(
            Translation3::new(x, y, z),
            quat_from_xyzw(&r.waist_orientation)?,
        );
        Some(FrameTransforms {
            transforms: vec![
                frame_transform(WORLD_FRAME, REF_COM_FRAME, &com, ns),
                frame_transform(WORLD_FRAME, REF_LSOLE_FRAME, &isometry(&r.t_world_lsole)?, ns),
                frame_transform(WORLD_FRAME, REF_RSOLE_FRAME, &isometry(&r.t_world_rsole)?, ns),
            ],
        })
    }

    /// Tick `r` on the ground, stamped `ns`: the footprints (a foot on the ground leaves one
    /// where it stands), the support polygon, the reference CoM, the ZMP reference and the
    /// cart-table ZMP that tracks it (eq. 10).
    pub fn reference(&mut self, r: &CartesianRef, ns: u64) -> SceneUpdate {
        let s = &r.sagittal;
        let grounded: &[Side] = match s.support {
            Support::Double => &[Side::Left, Side::Right],
            Support::Single(Side::Left) => &[Side::Left],
            Support::Single(Side::Right) => &[Side::Right],
        };
        for &side in grounded {
            let pose = if side == Side::Left { s.lfoot } else { s.rfoot };
            let last = self.landed.iter().rev().find(|(sd, _)| *sd == side).map(|(_, p)| p);
            let moved = last.is_none_or(|p| {
                (p.x - pose.x).abs().max((p.y - pose.y).abs()).max((p.yaw - pose.yaw).abs())
                    > SAME_FOOTPRINT
            });
            if moved {
                if self.landed.len() == MAX_FOOTPRINTS {
                    self.landed.pop_front();
                }
                self.landed.push_back((side, pose));
            }
        }
        let ground = s.lfoot.z.min(s.rfoot.z);
        let footprints = self.outlines(self.landed.iter().map(|(_, p)| p));
        let polygon = support_polygon(s, self.sole_length, self.sole_width);
        let polygon = polygon.vertices.iter().map(|v| point(*v, ground)).collect();
        let c = &r.cart_table;
        let entities = vec![
            world_entity("footprints/landed", ns, |e| {
                e.lines.push(line(line_primitive::Type::LineList, footprints, LANDED))
            }),
            world_entity("support_polygon", ns, |e| {
                e.lines.push(line(line_primitive::Type::LineLoop, polygon, SUPPORT))
            }),
            world_entity("com", ns, |e| e.spheres.push(sphere(r.com, COM))),
            world_entity("zmp_ref", ns, |e| {
                e.spheres.push(sphere([c.zmp_ref[0], c.zmp_ref[1], ground], ZMP_REF))
            }),
            world_entity("zmp", ns, |e| e.spheres.push(sphere([c.zmp[0], c.zmp[1], ground], ZMP))),
        ];
        SceneUpdate { deletions: Vec::new(), entities }
    }

    /// The sole rectangles at `poses`, as the segment pairs of a line list, world frame \[m\].
    fn outlines<'a>(&self, poses: impl Iterator<Item = &'a FootPose>) -> Vec<Point3> {
        let mut points = Vec::new();
        for p in poses {
            let c = sole_corners(p, self.sole_length, self.sole_width);
            for i in 0..4 {
                points.push(point(c[i], p.z));
                points.push(point(c[(i + 1) % 4], p.z));
            }
        }
        points
    }

    /// The footstep plan of `g`, stamped `ns`: the planned footprints (the soles where the
    /// current and the predicted steps land, `ZmpPlan::footholds`) and the ZMP reference
    /// ahead, a path over them (the pieces' ends, marked), from the first tick of the current
    /// phase.
    pub fn plan(&self, g: &GaitState, ns: u64) -> SceneUpdate {
        let s = &g.sagittal;
        let ground = s.lfoot.z.min(s.rfoot.z);
        let segments = &g.zmp_plan.segments;
        let path: Vec<Point3> = segments
            .first()
            .map(|f| f.start)
            .into_iter()
            .chain(segments.iter().map(|p| p.end))
            .map(|p| point(Vector2::new(p[0], p[1]), ground))
            .collect();
        let ends = segments
            .iter()
            .map(|p| SpherePrimitive {
                size: Some(Vector3 { x: 0.5 * MARKER, y: 0.5 * MARKER, z: 0.5 * MARKER }),
                ..sphere([p.end[0], p.end[1], ground], PLAN)
            })
            .collect();
        let planned = self.outlines(g.zmp_plan.footholds.iter().map(|f| &f.pose));
        let entities = vec![
            world_entity("zmp_plan", ns, |e| {
                e.lines.push(line(line_primitive::Type::LineStrip, path, PLAN));
                e.spheres = ends;
            }),
            world_entity("footprints/planned", ns, |e| {
                e.lines.push(line(line_primitive::Type::LineList, planned, PLANNED))
            }),
        ];
        SceneUpdate { deletions: Vec::new(), entities }
    }

    /// The measured state `m` (the simulated robot's), stamped `ns`: its CoM and centre of
    /// pressure (removed while the robot is unloaded).
    pub fn measured(&self, m: &SimState, ns: u64) -> SceneUpdate {
        let mut update = SceneUpdate {
            deletions: Vec::new(),
            entities: vec![world_entity("com_measured", ns, |e| {
                e.spheres.push(sphere(m.com, COM_MEASURED))
            })],
        };
        let ground = m.feet[0].sole.position[2].min(m.feet[1].sole.position[2]);
        match m.cop {
            Some([x, y]) => update
                .entities
                .push(world_entity("cop", ns, |e| e.spheres.push(sphere([x, y, ground], COP)))),
            None => update.deletions.push(SceneEntityDeletion {
                timestamp: Some(timestamp(ns)),
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id: "cop".into(),
            }),
        }
        update
    }
}

fn point(v: Vector2<f64>, z: f64) -> Point3 {
    Point3 { x: v.x, y: v.y, z }
}

/// An entity `id` in the world frame, stamped `ns`, filled by `fill`.
fn world_entity(id: &str, ns: u64, fill: impl FnOnce(&mut SceneEntity)) -> SceneEntity {
    let mut e = SceneEntity {
        timestamp: Some(timestamp(ns)),
        frame_id: WORLD_FRAME.into(),
        id: id.into(),
        ..Default::default()
    };
    fill(&mut e);
    e
}

fn line(kind: line_primitive::Type, points: Vec<Point3>, rgba: [f64; 4]) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(&Isometry3::identity())),
        thickness: LINE,
        scale_invariant: false,
        points,
        color: Some(color(rgba)),
        ..Default::default()
    }
}

fn sphere([x, y, z]: [f64; 3], rgba: [f64; 4]) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(pose(&Isometry3::translation(x, y, z))),
        size: Some(Vector3 { x: MARKER, y: MARKER, z: MARKER }),
        color: Some(color(rgba)),
    }
}
