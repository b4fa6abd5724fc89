//! The robot's links as frames and its URDF visual geometry as scene entities.

use std::path::Path;

use foxglove::messages::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, ModelPrimitive, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Vector3,
};
use nalgebra::{Isometry3, Translation3};
use wpg_common::config::{RobotConfig, RobotFrames};
use wpg_common::msgs::{self, JointState};
use wpg_model::resources::{self, SearchPath};
use wpg_model::{FrameId, KinematicsData, RobotModel, quat_from_xyzw, urdf_pose};

use crate::{VizError, timestamp};

/// Name of the world frame, the parent of every frame of the scene.
pub const WORLD_FRAME: &str = "world";

/// The name of a robot config frame at an offset from a link is this and its key
/// (`frames/left_sole`): a frame of the scene of its own, there being no link for it.
pub const TASK_FRAME_PREFIX: &str = "frames/";

/// The colour of a visual without a material colour (RGBA, 0-1).
const DEFAULT_COLOR: [f64; 4] = [0.6, 0.6, 0.65, 1.0];

/// The robot: its model (forward kinematics) and its links' visual geometry.
pub struct Body {
    model: RobotModel,
    kinematics: KinematicsData,
    /// Every URDF link with its frame, then the robot config's frames at an offset from a link
    /// (`frames/left_sole`, …).
    links: Vec<(String, FrameId)>,
    /// One entity per link with visual geometry, attached to the link's frame.
    entities: Vec<SceneEntity>,
    skipped: Vec<String>,
}

impl Body {
    /// The robot of `config` (read from `config_path`): its model and its URDF's visuals, the
    /// meshes resolved through the robot's search path ([`SearchPath::for_robot`]).
    pub fn load(config: &RobotConfig, config_path: &Path) -> Result<Body, VizError> {
        let model = RobotModel::load(config, config_path)?;
        let path =
            resources::urdf_file(config, config_path).map_err(|e| VizError::Model(e.into()))?;
        let urdf = urdf_rs::read_file(&path)
            .map_err(|e| VizError::Urdf { path: path.clone(), message: e.to_string() })?;
        Ok(Body::new(model, &urdf, &path, &SearchPath::for_robot(config, config_path)))
    }

    /// The robot `model` built from `urdf`, read from `urdf_path`; mesh URIs are resolved
    /// relative to its folder and through `search` ([`resources::resolve`]).
    pub fn new(
        model: RobotModel,
        urdf: &urdf_rs::Robot,
        urdf_path: &Path,
        search: &SearchPath,
    ) -> Body {
        let dir = urdf_path.parent().unwrap_or(Path::new("."));
        let mut links: Vec<(String, FrameId)> = urdf
            .links
            .iter()
            .filter_map(|l| model.frame_id(&l.name).map(|f| (l.name.clone(), f)))
            .collect();
        // The robot config's frames at an offset from a link (no link to show them).
        for (role, f) in RobotFrames::ROLES.iter().zip(model.task_frames().all()) {
            if !model.is_link_frame(f) {
                links.push((format!("{TASK_FRAME_PREFIX}{role}"), f));
            }
        }
        let mut skipped = Vec::new();
        let entities = urdf
            .links
            .iter()
            .filter_map(|link| link_entity(urdf, link, dir, search, &mut skipped))
            .collect();
        Body { kinematics: KinematicsData::new(&model), model, links, entities, skipped }
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Names of the frames [`Body::link_transforms`] gives: the links, URDF order, then the
    /// robot config's frames at an offset from a link ([`TASK_FRAME_PREFIX`]`left_sole`, …).
    pub fn link_names(&self) -> impl Iterator<Item = &str> {
        self.links.iter().map(|(n, _)| n.as_str())
    }

    /// The visuals that are not shown, each with the link and why (e.g. a mesh file that
    /// does not resolve).
    pub fn skipped(&self) -> &[String] {
        &self.skipped
    }

    /// The world → link transform of every link at the configuration of `joints` (its
    /// floating base and joint positions, through the model's forward kinematics), stamped
    /// `ns`. `key` names the message in an error.
    pub fn link_transforms(
        &mut self,
        key: &str,
        joints: &JointState,
        ns: u64,
    ) -> Result<FrameTransforms, VizError> {
        if joints.q.len() != self.model.nq() {
            return Err(VizError::JointCount {
                key: key.to_owned(),
                tick: joints.header.tick,
                got: joints.q.len(),
                expected: self.model.nq(),
                robot: self.model.name().to_owned(),
            });
        }
        let base = isometry(&joints.base).ok_or_else(|| VizError::BadQuaternion {
            key: key.to_owned(),
            tick: joints.header.tick,
            field: "base",
        })?;
        self.kinematics.update(&self.model, &base, &joints.q);
        let transforms = self
            .links
            .iter()
            .map(|(name, frame)| {
                let t = self.kinematics.t_world_frame(&self.model, *frame);
                frame_transform(WORLD_FRAME, name, &t, ns)
            })
            .collect();
        Ok(FrameTransforms { transforms })
    }

    /// The visual geometry of every link, stamped `ns`, each entity locked to its link's frame.
    pub fn entities(&self, ns: u64) -> SceneUpdate {
        let entities = self
            .entities
            .iter()
            .map(|e| SceneEntity { timestamp: Some(timestamp(ns)), ..e.clone() })
            .collect();
        SceneUpdate { deletions: Vec::new(), entities }
    }
}

/// A message pose as an isometry; `None` if its quaternion is not of unit norm.
pub(crate) fn isometry(p: &msgs::Pose) -> Option<Isometry3<f64>> {
    let [x, y, z] = p.position;
    Some(Isometry3::from_parts(Translation3::new(x, y, z), quat_from_xyzw(&p.orientation)?))
}

/// The transform `parent` → `child` of `t` (the child's pose in the parent), stamped `ns`.
pub(crate) fn frame_transform(
    parent: &str,
    child: &str,
    t: &Isometry3<f64>,
    ns: u64,
) -> FrameTransform {
    let p = t.translation.vector;
    let q = t.rotation;
    FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: parent.to_owned(),
        child_frame_id: child.to_owned(),
        translation: Some(Vector3 { x: p.x, y: p.y, z: p.z }),
        rotation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
    }
}

/// A Foxglove pose of `t`.
pub(crate) fn pose(t: &Isometry3<f64>) -> Pose {
    let p = t.translation.vector;
    let q = t.rotation;
    Pose {
        position: Some(Vector3 { x: p.x, y: p.y, z: p.z }),
        orientation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }),
    }
}

pub(crate) fn color([r, g, b, a]: [f64; 4]) -> Color {
    Color { r, g, b, a }
}

/// The colour of a visual: its material's, else the robot-level material of that name.
fn visual_color(urdf: &urdf_rs::Robot, v: &urdf_rs::Visual) -> [f64; 4] {
    let Some(m) = &v.material else { return DEFAULT_COLOR };
    m.color
        .as_ref()
        .or_else(|| urdf.materials.iter().find(|g| g.name == m.name).and_then(|g| g.color.as_ref()))
        .map_or(DEFAULT_COLOR, |c| c.rgba.0)
}

/// The entity of `link`'s visuals, `None` when it has none that can be shown.
fn link_entity(
    urdf: &urdf_rs::Robot,
    link: &urdf_rs::Link,
    dir: &Path,
    search: &SearchPath,
    skipped: &mut Vec<String>,
) -> Option<SceneEntity> {
    let mut e = SceneEntity {
        frame_id: link.name.clone(),
        id: format!("link/{}", link.name),
        frame_locked: true,
        ..Default::default()
    };
    for v in &link.visual {
        let origin = urdf_pose(&v.origin);
        let c = Some(color(visual_color(urdf, v)));
        match &v.geometry {
            urdf_rs::Geometry::Box { size } => {
                let [x, y, z] = size.0;
                e.cubes.push(CubePrimitive {
                    pose: Some(pose(&origin)),
                    size: Some(Vector3 { x, y, z }),
                    color: c,
                });
            }
            // Foxglove's cylinder has its axis along z, as the URDF's.
            urdf_rs::Geometry::Cylinder { radius, length } => {
                e.cylinders.push(CylinderPrimitive {
                    pose: Some(pose(&origin)),
                    size: Some(Vector3 { x: 2.0 * radius, y: 2.0 * radius, z: *length }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: c,
                });
            }
            // A capsule as its cylinder and two end spheres.
            urdf_rs::Geometry::Capsule { radius, length } => {
                let d = 2.0 * radius;
                e.cylinders.push(CylinderPrimitive {
                    pose: Some(pose(&origin)),
                    size: Some(Vector3 { x: d, y: d, z: *length }),
                    bottom_scale: 1.0,
                    top_scale: 1.0,
                    color: c,
                });
                for s in [-0.5, 0.5] {
                    let end = origin * Translation3::new(0.0, 0.0, s * length);
                    e.spheres.push(SpherePrimitive {
                        pose: Some(pose(&end)),
                        size: Some(Vector3 { x: d, y: d, z: d }),
                        color: c,
                    });
                }
            }
            urdf_rs::Geometry::Sphere { radius } => {
                let d = 2.0 * radius;
                e.spheres.push(SpherePrimitive {
                    pose: Some(pose(&origin)),
                    size: Some(Vector3 { x: d, y: d, z: d }),
                    color: c,
                });
            }
            urdf_rs::Geometry::Mesh { filename, scale } => match mesh(filename, dir, search) {
                Ok((media_type, data)) => {
                    let [x, y, z] = scale.as_ref().map_or([1.0; 3], |s| s.0);
                    e.models.push(ModelPrimitive {
                        pose: Some(pose(&origin)),
                        scale: Some(Vector3 { x, y, z }),
                        color: c,
                        override_color: v.material.is_some(),
                        url: String::new(),
                        media_type: media_type.to_owned(),
                        data: data.into(),
                    });
                }
                Err(why) => skipped.push(format!("link `{}`: mesh `{filename}`: {why}", link.name)),
            },
        }
    }
    let empty =
        e.cubes.is_empty() && e.cylinders.is_empty() && e.spheres.is_empty() && e.models.is_empty();
    (!empty).then_some(e)
}

/// The media type and bytes of mesh `filename` (a URI resolved from the URDF's folder `dir`
/// and through `search`), or why it cannot be shown.
fn mesh(
    filename: &str,
    dir: &Path,
    search: &SearchPath,
) -> Result<(&'static str, Vec<u8>), String> {
    let path = resources::resolve(filename, dir, search).map_err(|e| e.to_string())?;
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let media_type = match ext.as_deref() {
        Some("stl") => "model/stl",
        Some("glb") => "model/gltf-binary",
        Some("dae") => "model/vnd.collada+xml",
        _ => return Err("Foxglove shows STL, GLB and COLLADA (.dae) meshes".into()),
    };
    let data = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((media_type, data))
}
