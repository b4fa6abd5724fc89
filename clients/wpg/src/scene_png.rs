//! A picture of the 3D scene (`scene.png` of `wpg sim --mcap`): the robot's visual geometry
//! on its link frames, the footprints, the support polygon and the CoM path, drawn as a
//! wireframe from the same Foxglove messages the recording and the live view carry.

use std::path::Path;

use anyhow::{Result, anyhow};
use foxglove::messages::{FrameTransforms, LinePrimitive, SceneUpdate, line_primitive};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use plotters::prelude::*;
use wpg_common::msgs::{CartesianRef, JointState};
use wpg_viz::{Body, GaitScene, log_time_ns};

/// Segments of a circle drawn for cylinders and spheres.
const CIRCLE: usize = 24;

/// A polyline in world coordinates \[m\] and its colour.
type Polyline = (Vec<Point3<f64>>, RGBColor);

/// Draw `body` at `joints`, the gait scene of `references` (the footprints left up to the last
/// one, its support polygon) and the CoM path of all of them into the PNG `path`.
pub fn write(
    path: &Path,
    title: &str,
    body: &mut Body,
    references: &[CartesianRef],
    joints: &JointState,
) -> Result<()> {
    let g = body.model().gait_geometry();
    let mut gait = GaitScene::new(g.sole_length, g.sole_width);
    let ns = log_time_ns(joints.header.t);
    let mut ground = None;
    for r in references {
        ground = Some(gait.reference(r, ns));
    }
    let transforms = body.link_transforms("joints", joints, ns)?;
    let mut lines = robot_lines(&transforms, &body.entities(ns));
    for e in ground.iter().flat_map(|u| &u.entities) {
        let color = if e.id == "support_polygon" { RGBColor(30, 160, 50) } else { BLUE };
        lines.extend(e.lines.iter().flat_map(polylines).map(|p| (p, color)));
    }
    let com: Vec<Point3<f64>> = references.iter().map(|r| Point3::from(r.com)).collect();
    lines.push((com, RED));
    draw(path, title, &lines)
}

/// The pose of a primitive (the identity if absent).
fn isometry(p: &Option<foxglove::messages::Pose>) -> Isometry3<f64> {
    let p = (*p).unwrap_or_default();
    rigid(p.position, p.orientation)
}

/// A translation and rotation of a Foxglove message (zero, the identity if absent).
fn rigid(
    t: Option<foxglove::messages::Vector3>,
    q: Option<foxglove::messages::Quaternion>,
) -> Isometry3<f64> {
    let t = t.unwrap_or_default();
    let q = q.unwrap_or(foxglove::messages::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 });
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

/// The wireframes of the robot's primitives, placed by the world → link transforms.
fn robot_lines(transforms: &FrameTransforms, robot: &SceneUpdate) -> Vec<Polyline> {
    let grey = RGBColor(90, 90, 100);
    let mut out = Vec::new();
    for e in &robot.entities {
        let Some(tf) = transforms.transforms.iter().find(|t| t.child_frame_id == e.frame_id) else {
            continue;
        };
        let link = rigid(tf.translation, tf.rotation);
        for c in &e.cubes {
            let s = c.size.unwrap_or_default();
            let at = link * isometry(&c.pose);
            let corner = |i: usize| {
                let sign = |b: usize| if i & b == 0 { -0.5 } else { 0.5 };
                at * Point3::new(sign(1) * s.x, sign(2) * s.y, sign(4) * s.z)
            };
            for (a, b) in [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7)]
                .into_iter()
                .chain([(0, 4), (1, 5), (2, 6), (3, 7)])
            {
                out.push((vec![corner(a), corner(b)], grey));
            }
        }
        for c in &e.cylinders {
            let s = c.size.unwrap_or_default();
            let at = link * isometry(&c.pose);
            for z in [-0.5 * s.z, 0.5 * s.z] {
                out.push((circle(&at, 0.5 * s.x, z, Vector3::z_axis()), grey));
            }
            for k in 0..4 {
                let a = std::f64::consts::FRAC_PI_2 * k as f64;
                let (x, y) = (0.5 * s.x * a.cos(), 0.5 * s.y * a.sin());
                let p = |z: f64| at * Point3::new(x, y, z);
                out.push((vec![p(-0.5 * s.z), p(0.5 * s.z)], grey));
            }
        }
        for s in &e.spheres {
            let at = link * isometry(&s.pose);
            let r = 0.5 * s.size.unwrap_or_default().x;
            for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
                out.push((circle(&at, r, 0.0, axis), grey));
            }
        }
    }
    out
}

/// A circle of radius `r` about `axis` of `at`, offset `z` along it.
fn circle(
    at: &Isometry3<f64>,
    r: f64,
    z: f64,
    axis: nalgebra::Unit<Vector3<f64>>,
) -> Vec<Point3<f64>> {
    let to_axis = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    (0..=CIRCLE)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / CIRCLE as f64;
            at * (to_axis * Point3::new(r * a.cos(), r * a.sin(), z))
        })
        .collect()
}

/// The polylines of a line primitive (world frame, identity pose).
fn polylines(l: &LinePrimitive) -> Vec<Vec<Point3<f64>>> {
    let pts: Vec<Point3<f64>> = l.points.iter().map(|p| Point3::new(p.x, p.y, p.z)).collect();
    match line_primitive::Type::try_from(l.r#type) {
        Ok(line_primitive::Type::LineList) => pts.chunks(2).map(<[_]>::to_vec).collect(),
        Ok(line_primitive::Type::LineLoop) => {
            let mut closed = pts.clone();
            closed.extend(pts.first().copied());
            vec![closed]
        }
        _ => vec![pts],
    }
}

fn draw(path: &Path, title: &str, lines: &[Polyline]) -> Result<()> {
    crate::plots::register_fonts();
    let err = |e: &dyn std::fmt::Display| anyhow!("{}: {e}", path.display());
    let all = lines.iter().flat_map(|(p, _)| p);
    let (mut lo, mut hi) =
        (Point3::new(f64::MAX, f64::MAX, 0.0), Point3::new(f64::MIN, f64::MIN, 0.0));
    for p in all {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    // Equal scales on the three axes: a cube around everything drawn.
    let side = (hi - lo).max() * 1.05;
    let c = nalgebra::center(&lo, &hi);
    let range = |m: f64| (m - 0.5 * side)..(m + 0.5 * side);
    let root = BitMapBackend::new(path, (1400, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(10)
        .build_cartesian_3d(range(c.x), range(c.z).start.max(-0.05)..range(c.z).end, range(c.y))
        .map_err(|e| err(&e))?;
    chart.with_projection(|mut p| {
        p.pitch = 0.35;
        p.yaw = 0.9;
        p.scale = 1.0;
        p.into_matrix()
    });
    // World (x, y, z up) → the chart's (x, vertical, depth).
    for (pts, color) in lines {
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (p.x, p.z, p.y)), color))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
