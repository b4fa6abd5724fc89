//! The robot model: a kinematic tree read from a URDF, with a 6-DoF floating base at the root
//! link. Read-only after [`RobotModel::load`]; the mutable per-tick state lives in
//! [`crate::KinematicsData`] and the IK's `wpg_wbik::WholeBodyIk` (Pinocchio's model / data
//! split).
//!
//! - Bodies: the root link is body 0 (the floating base); every revolute, continuous or
//!   prismatic joint starts a new body. A root link without mass or geometry joined to the
//!   rest by a `floating` joint (the `world` link of robot description packages) is dropped:
//!   the floating base is that joint's child (a [`Notice`] says so). A root link named `world`
//!   joined by any other joint (a fixed-base robot), a `floating` joint anywhere else, and
//!   `planar` and `spherical` joints are refused: the walking robot needs a free 6-D base and
//!   1-DoF joints. Fixed joints are merged into their parent body: their
//!   links stay queryable as frames ([`RobotModel::frame_id`]) and their masses are added to the
//!   body they are welded to.
//! - Joint order (the index of `q`): depth-first over the tree from the root, children in
//!   the order of the URDF's `<joint>` elements. [`RobotModel::joint_names`] lists it.
//! - Limits: position and velocity limits from the URDF `<limit>`, replaced key by key by
//!   `RobotConfig::joints`; every movable joint needs a velocity limit, and every revolute or
//!   prismatic one a position range (continuous joints have none).
//! - Mimic joints (`<mimic joint=… multiplier=… offset=…>`): q_mimic = multiplier·q_master +
//!   offset, chains resolved to their first non-mimic master ([`Mimic`]). The mimic joint
//!   stays in `q` (every URDF joint is published and servoed) but is no DoF: the Jacobians
//!   fold its column into the master's, [`RobotModel::apply_mimic`] sets it from the master,
//!   the master's position range and velocity limit are narrowed to what the mimic's limits
//!   allow through the relation, and the home posture of a mimic joint is its mimic value.
//!   The tag of a fixed joint is ignored (with a [`Notice`]): a fixed joint does not move.
//! - Task frames (`RobotConfig::frames`, [`TaskFrames`]): a link's frame, or a frame fixed
//!   to a link at an offset (`{ link, xyz, rpy }`, a URDF `<origin>` in the link frame), which
//!   becomes a frame of the link's body after the links' frames (no name to look up).
//! - Geometry (`<visual>`, `<collision>`) is not read: the model is kinematics and inertias
//!   only; meshes left out are counted in a [`Notice`].
//!
//! This module reads the URDF's tree and the config and needs no kinematics. The methods
//! that do are defined after the modules they need: the base placement at home and
//! [`RobotModel::gait_geometry`] in `geometry` (forward kinematics), [`CentroidalModel::new`]
//! in `centroidal`, and [`RobotModel::load`] / [`RobotModel::from_urdf`] in `loader`, which
//! run this module's part and then the other two.

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use wpg_common::config::{ConfigError, RobotConfig};

use crate::spatial::urdf_pose;

/// A problem with the URDF or the robot config, naming the element concerned.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{}: cannot read the URDF: {message}", path.display())]
    Urdf { path: PathBuf, message: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("robot config `urdf`: {0}")]
    Resource(#[from] crate::resources::ResourceError),
    #[error("the URDF has no link")]
    NoLink,
    #[error("link `{name}` is defined twice")]
    DuplicateLink { name: String },
    #[error("joint `{name}` is defined twice")]
    DuplicateJoint { name: String },
    #[error("joint `{joint}` names link `{link}`, which is not defined")]
    UnknownLink { joint: String, link: String },
    #[error("link `{link}` is the child of several joints: {joints:?}")]
    SeveralParents { link: String, joints: Vec<String> },
    #[error("the kinematic tree is disconnected: it has several roots {roots:?}")]
    SeveralRoots { roots: Vec<String> },
    #[error("link `{link}` is not connected to the root link (a kinematic loop)")]
    Disconnected { link: String },
    #[error("joint `{joint}` has unsupported type `{kind}`: {reason}")]
    UnsupportedJoint { joint: String, kind: String, reason: String },
    #[error(
        "joint `{joint}` ({kind}) attaches the robot to the root link `{link}`, a fixed base: \
         the walking robot needs a free base (make the joint `floating`, or remove `{link}` \
         and the joint)"
    )]
    FixedBase { joint: String, kind: String, link: String },
    #[error("joint `{joint}` mimics `{master}`: {reason}")]
    BadMimic { joint: String, master: String, reason: String },
    #[error("joint `{joint}` has a zero or non-finite axis")]
    BadAxis { joint: String },
    #[error(
        "joint `{joint}` has no position limits: [{lower}, {upper}] (is <limit> missing? \
         set them in the robot config `joints.{joint}`)"
    )]
    NoPositionLimits { joint: String, lower: f64, upper: f64 },
    #[error(
        "joint `{joint}` has no velocity limit: {velocity} rad/s (set `velocity` in its \
         <limit> or in the robot config `joints.{joint}`)"
    )]
    NoVelocityLimit { joint: String, velocity: f64 },
    #[error("`{section}.{joint}` in the robot config names no movable joint of the URDF")]
    UnknownJoint { section: &'static str, joint: String },
    #[error("home posture puts `{joint}` at {value} outside its limits [{lower}, {upper}]")]
    HomeOutsideLimits { joint: String, value: f64, lower: f64, upper: f64 },
    #[error("frame `frames.{role}` = `{name}` is not a link of the URDF")]
    MissingFrame { role: &'static str, name: String },
    #[error("link `{link}` has an invalid inertial: {reason}")]
    BadInertial { link: String, reason: String },
    #[error("rotational inertias: {0}")]
    Inertias(String),
    #[error("the robot has no mass: no link has a positive <inertial> mass")]
    NoMass,
    #[error("soles not flat and level at home: {detail}")]
    SolesNotLevel { detail: String },
}

/// Something the loader did that the user should know, which is not an error (binaries print
/// [`RobotModel::notices`]; the library does not).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Notice {
    /// Mesh geometry of `<visual>` and `<collision>` elements was not loaded.
    MeshesNotLoaded { count: usize },
    /// The root link `link`, without mass or geometry, was dropped with its `floating` joint
    /// `joint`: the floating base is `base`.
    WorldLinkDropped { link: String, joint: String, base: String },
    /// `<mimic>` tags of fixed joints were ignored: a fixed joint does not move (reduced models
    /// weld a gripper's fingers and keep their tags).
    FixedMimicsIgnored { joints: Vec<String> },
    /// The inertias of `links` break the triangle inequality slightly (module `centroidal`):
    /// kept as given for the centroidal model; a physics engine may refuse them.
    NonPhysicalInertias { links: Vec<String> },
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Notice::MeshesNotLoaded { count } => {
                write!(f, "{count} visual/collision meshes not loaded (kinematics only)")
            }
            Notice::WorldLinkDropped { link, joint, base } => write!(
                f,
                "root link `{link}` and its floating joint `{joint}` dropped: the floating base \
                 is `{base}`"
            ),
            Notice::FixedMimicsIgnored { joints } => write!(
                f,
                "<mimic> of {} fixed joints ignored (a fixed joint does not move): {}",
                joints.len(),
                joints.join(", ")
            ),
            Notice::NonPhysicalInertias { links } => write!(
                f,
                "the inertia of {} links breaks the triangle inequality I1 + I2 ≥ I3 (kept as \
                 given; a physics engine may refuse it): {}",
                links.len(),
                links.join(", ")
            ),
        }
    }
}

/// A mimic joint (indices into `q`): its URDF tag q\[joint\] = tag_multiplier·q\[tag_master\] +
/// tag_offset, and the same relation composed down a chain of mimics to `master`, the first
/// joint that is no mimic: q\[joint\] = multiplier·q\[master\] + offset (equal up to rounding).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mimic {
    pub joint: usize,
    /// The first non-mimic joint up the chain: the DoF that moves this joint.
    pub master: usize,
    /// Composed multiplier \[-\] (rad/rad, m/m, or m/rad between prismatic and revolute).
    pub multiplier: f64,
    /// Composed offset \[rad or m\].
    pub offset: f64,
    /// The joint the URDF tag names (`master` unless it is a mimic itself).
    pub tag_master: usize,
    /// The tag's multiplier \[-\] (1 when absent).
    pub tag_multiplier: f64,
    /// The tag's offset \[rad or m\] (0 when absent).
    pub tag_offset: f64,
}

/// Index of a frame (a URDF link) of a [`RobotModel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameId(pub(crate) usize);

/// The six frames of `RobotConfig::frames` (links' frames or frames at an offset from one).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskFrames {
    pub left_sole: FrameId,
    pub right_sole: FrameId,
    pub left_ankle: FrameId,
    pub right_ankle: FrameId,
    pub waist: FrameId,
    pub torso: FrameId,
}

impl TaskFrames {
    /// The six frames in the order of `RobotFrames::ROLES`.
    pub fn all(&self) -> [FrameId; 6] {
        [self.left_sole, self.right_sole, self.left_ankle, self.right_ankle, self.waist, self.torso]
    }
}

/// How a movable joint moves its body, about / along a unit axis of the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum JointMotion {
    /// Rotation by q \[rad\] (revolute and continuous joints).
    Revolute(Unit<Vector3<f64>>),
    /// Translation by q \[m\].
    Prismatic(Unit<Vector3<f64>>),
}

/// A rigid body: a link with the links welded to it by fixed joints.
#[derive(Clone, Debug)]
pub(crate) struct Body {
    /// Parent body; `None` for the floating base (body 0).
    pub parent: Option<usize>,
    /// Joint frame (= this body's frame at q = 0) in the parent body frame.
    pub t_parent_joint: Isometry3<f64>,
    /// `None` for the floating base.
    pub motion: Option<JointMotion>,
    /// Mass of the body with its welded links \[kg\].
    pub mass: f64,
    /// Its CoM in the body frame \[m\].
    pub com_body: Vector3<f64>,
    /// Mass of the subtree rooted at this body \[kg\].
    pub subtree_mass: f64,
}

/// A named frame rigidly attached to a body: a URDF link, or a task frame at an offset from one
/// (`RobotConfig::frames`, named after its key).
#[derive(Clone, Debug)]
pub(crate) struct Frame {
    pub name: String,
    pub body: usize,
    pub t_body_frame: Isometry3<f64>,
}

/// A humanoid's kinematic tree with limits, home posture and task frames (read-only).
#[derive(Clone, Debug)]
pub struct RobotModel {
    name: String,
    pub(crate) bodies: Vec<Body>,
    /// The links' frames (depth-first, those of `frame_index`), then the task frames at an
    /// offset from a link.
    pub(crate) frames: Vec<Frame>,
    frame_index: BTreeMap<String, FrameId>,
    joint_names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity: Vec<f64>,
    home: Vec<f64>,
    task_frames: TaskFrames,
    mimics: Vec<Mimic>,
    pub(crate) notices: Vec<Notice>,
    /// The dropped root link (`world`), if any: a URDF link that is no frame.
    pub(crate) world_link: Option<String>,
    pub(crate) sole_length: f64,
    pub(crate) sole_width: f64,
    pub(crate) mass: f64,
    /// Set by [`RobotModel::from_urdf`] after `RobotModel::build`.
    pub(crate) t_world_base_home: Isometry3<f64>,
    /// Rotational inertias of the bodies, from the same URDF; set by [`RobotModel::from_urdf`]
    /// after `RobotModel::build`.
    pub(crate) centroidal: Option<CentroidalModel>,
}

/// The rotational inertias of a [`RobotModel`]'s bodies, read from its URDF (read-only, like
/// the model; the mutable state is [`crate::CentroidalData`]). Built by [`CentroidalModel::new`]
/// (module `centroidal`, which documents the merge); every model carries its own,
/// [`RobotModel::centroidal`].
#[derive(Clone, Debug)]
pub struct CentroidalModel {
    /// Per body (model order): rotational inertia I_b about the body's CoM, body axes \[kg·m²\].
    pub(crate) inertia_body: Vec<Matrix3<f64>>,
    /// Per body: a frame welded to it, whose pose gives the body's.
    pub(crate) body_frame: Vec<FrameId>,
    /// Per body: the body frame in that frame (the identity for the body's own link).
    pub(crate) t_frame_body: Vec<Isometry3<f64>>,
    /// Links whose inertia slightly breaks the triangle inequality, kept as given.
    pub(crate) non_physical: Vec<String>,
}

/// How far `home.{joint}` of a mimic joint may be from its mimic value \[rad or m\].
const MIMIC_HOME_TOLERANCE: f64 = 1e-9;

/// Narrowest position range a mimic joint may leave its master \[rad or m\].
const MIMIC_MIN_RANGE: f64 = 1e-9;

/// Limits of one joint after the robot config's overrides.
struct Limits {
    lower: f64,
    upper: f64,
    velocity: f64,
}

impl RobotModel {
    /// The tree of `urdf` with the config's limits, home posture, task frames and sole size:
    /// everything [`RobotModel::from_urdf`] reads without kinematics. The base placement at
    /// home (identity here) and the inertias (none) are left to it.
    pub(crate) fn build(
        urdf: &urdf_rs::Robot,
        config: &RobotConfig,
    ) -> Result<RobotModel, ModelError> {
        let tree = Tree::new(urdf)?;
        let mut model = tree.build(urdf)?;
        model.name = config.name.clone();
        if let Some((link, joint)) = &tree.world {
            model.world_link = Some(link.clone());
            let base = urdf.links[tree.root].name.clone();
            model.notices.push(Notice::WorldLinkDropped {
                link: link.clone(),
                joint: joint.clone(),
                base,
            });
        }
        let meshes = urdf
            .links
            .iter()
            .flat_map(|l| {
                l.visual.iter().map(|v| &v.geometry).chain(l.collision.iter().map(|c| &c.geometry))
            })
            .filter(|g| matches!(g, urdf_rs::Geometry::Mesh { .. }))
            .count();
        if meshes > 0 {
            model.notices.push(Notice::MeshesNotLoaded { count: meshes });
        }
        model.apply_limits(urdf, config)?;
        model.resolve_mimics(urdf)?;
        model.apply_home(config)?;
        model.task_frames = model.resolve_task_frames(config)?;
        model.sole_length = config.sole.length_m;
        model.sole_width = config.sole.width_m;
        Ok(model)
    }

    /// The bodies' rotational inertias (read from the URDF with the model).
    pub fn centroidal(&self) -> &CentroidalModel {
        self.centroidal.as_ref().expect("RobotModel::from_urdf sets the inertias")
    }

    /// Robot name (`RobotConfig::name`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of actuated joints n (the length of `q`).
    pub fn nq(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of generalised velocities 6 + n (base linear, base angular, joints).
    pub fn nv(&self) -> usize {
        6 + self.joint_names.len()
    }

    /// Joint names in the order of `q`.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Index of a joint in `q`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }

    /// What the loader did that is no error but worth telling (see [`Notice`]).
    pub fn notices(&self) -> &[Notice] {
        &self.notices
    }

    /// The mimic joints, in the order [`RobotModel::apply_mimic`] sets them: by depth in
    /// their chain (a mimic's tag master before it), then joint order.
    pub fn mimics(&self) -> &[Mimic] {
        &self.mimics
    }

    /// The mimic relation of joint `j`, if it is a mimic joint.
    pub fn mimic_of(&self, j: usize) -> Option<&Mimic> {
        self.mimics.iter().find(|m| m.joint == j)
    }

    /// Set every mimic joint of `q` from its tag master by the URDF relation (exactly, tag by
    /// tag; a chain in order).
    pub fn apply_mimic(&self, q: &mut [f64]) {
        for m in &self.mimics {
            q[m.joint] = m.tag_multiplier * q[m.tag_master] + m.tag_offset;
        }
    }

    /// Fold the mimic joints' columns of a Jacobian (nv columns, joint j at column 6 + j) into
    /// their masters' (col_master += multiplier·col_mimic, col_mimic = 0): the Jacobian of the
    /// independent coordinates, exact for velocities that keep the mimic relation.
    pub fn fold_mimic_columns<R: nalgebra::Dim, S: nalgebra::StorageMut<f64, R, nalgebra::Dyn>>(
        &self,
        j: &mut nalgebra::Matrix<f64, R, nalgebra::Dyn, S>,
    ) {
        for m in &self.mimics {
            for r in 0..j.nrows() {
                let v = std::mem::take(&mut j[(r, 6 + m.joint)]);
                j[(r, 6 + m.master)] += m.multiplier * v;
            }
        }
    }

    /// Lower position limits \[rad or m\] (−∞ for continuous joints); a mimic joint's master is
    /// narrowed to what the mimic's limits allow.
    pub fn position_lower(&self) -> &[f64] {
        &self.lower
    }

    /// Upper position limits \[rad or m\] (+∞ for continuous joints).
    pub fn position_upper(&self) -> &[f64] {
        &self.upper
    }

    /// Velocity limits \[rad/s or m/s\], all finite and positive; a mimic joint's master is held
    /// to what the mimic's limit allows (v_mimic / |multiplier|).
    pub fn velocity_limit(&self) -> &[f64] {
        &self.velocity
    }

    /// The home (walking) posture `RobotConfig::home` \[rad or m\]; unlisted joints at 0, mimic
    /// joints at their mimic value.
    pub fn home(&self) -> &[f64] {
        &self.home
    }

    /// Total mass \[kg\].
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// The frame of a URDF link, merged or not.
    pub fn frame_id(&self, link: &str) -> Option<FrameId> {
        self.frame_index.get(link).copied()
    }

    /// The link names of all link frames (the frames [`RobotModel::frame_id`] finds).
    pub fn frame_names(&self) -> impl Iterator<Item = &str> {
        self.frames[..self.link_frame_count()].iter().map(|f| f.name.as_str())
    }

    /// The soles, ankles, waist and torso frames of `RobotConfig::frames`.
    pub fn task_frames(&self) -> TaskFrames {
        self.task_frames
    }

    /// Floating-base pose at home that puts both soles on the ground plane z = 0, their
    /// midpoint at the world origin, the sole frames' x axes along world x (yaw 0).
    pub fn t_world_base_home(&self) -> Isometry3<f64> {
        self.t_world_base_home
    }

    fn apply_limits(
        &mut self,
        urdf: &urdf_rs::Robot,
        config: &RobotConfig,
    ) -> Result<(), ModelError> {
        for name in config.joints.keys() {
            if self.joint_index(name).is_none() {
                return Err(ModelError::UnknownJoint { section: "joints", joint: name.clone() });
            }
        }
        let n = self.nq();
        self.lower = Vec::with_capacity(n);
        self.upper = Vec::with_capacity(n);
        self.velocity = Vec::with_capacity(n);
        for name in &self.joint_names {
            let Some(joint) = urdf.joints.iter().find(|j| &j.name == name) else {
                return Err(ModelError::UnknownJoint { section: "joints", joint: name.clone() });
            };
            let limits = joint_limits(joint, config.joints.get(name))?;
            self.lower.push(limits.lower);
            self.upper.push(limits.upper);
            self.velocity.push(limits.velocity);
        }
        Ok(())
    }

    fn apply_home(&mut self, config: &RobotConfig) -> Result<(), ModelError> {
        self.home = vec![0.0; self.nq()];
        for (name, &value) in &config.home {
            let i = self
                .joint_index(name)
                .ok_or_else(|| ModelError::UnknownJoint { section: "home", joint: name.clone() })?;
            self.home[i] = value;
        }
        let mut derived = self.home.clone();
        self.apply_mimic(&mut derived);
        for m in &self.mimics {
            let value = derived[m.joint];
            let name = &self.joint_names[m.joint];
            if let Some(&given) = config.home.get(name)
                && (given - value).abs() > MIMIC_HOME_TOLERANCE
            {
                return Err(ModelError::BadMimic {
                    joint: name.clone(),
                    master: self.joint_names[m.master].clone(),
                    reason: format!(
                        "`home.{name}` = {given} contradicts its mimic value {value} \
                             (leave it out: it follows its master)"
                    ),
                });
            }
            self.home[m.joint] = value;
        }
        for (i, name) in self.joint_names.iter().enumerate() {
            let (value, lower, upper) = (self.home[i], self.lower[i], self.upper[i]);
            if !(lower..=upper).contains(&value) {
                return Err(ModelError::HomeOutsideLimits {
                    joint: name.clone(),
                    value,
                    lower,
                    upper,
                });
            }
        }
        Ok(())
    }

    /// Read the `<mimic>` tags: compose chains to their first non-mimic master, refuse what
    /// cannot be a mimic relation, and narrow each master's limits to what its mimics allow.
    fn resolve_mimics(&mut self, urdf: &urdf_rs::Robot) -> Result<(), ModelError> {
        let joint = |name: &str| urdf.joints.iter().find(|j| j.name == name);
        let bad = |joint: &str, master: &str, reason: String| ModelError::BadMimic {
            joint: joint.to_owned(),
            master: master.to_owned(),
            reason,
        };
        let fixed: Vec<String> = urdf
            .joints
            .iter()
            .filter(|j| j.mimic.is_some() && j.joint_type == urdf_rs::JointType::Fixed)
            .map(|j| j.name.clone())
            .collect();
        if !fixed.is_empty() {
            self.notices.push(Notice::FixedMimicsIgnored { joints: fixed });
        }
        self.mimics.clear();
        // Per mimic: the length of its chain to the master.
        let mut depth = Vec::new();
        for (index, name) in self.joint_names.iter().enumerate() {
            let Some(tag) = joint(name).and_then(|j| j.mimic.as_ref()) else { continue };
            let (mut multiplier, mut offset) = (1.0, 0.0);
            let mut current = name.as_str();
            let mut tag = tag;
            let direct =
                (tag.joint.clone(), tag.multiplier.unwrap_or(1.0), tag.offset.unwrap_or(0.0));
            let mut steps = 0;
            // Walk the chain name → master → …; a chain longer than the joint count is a loop.
            let master = loop {
                let (k, o) = (tag.multiplier.unwrap_or(1.0), tag.offset.unwrap_or(0.0));
                if !(k.is_finite() && o.is_finite()) {
                    return Err(bad(
                        current,
                        &tag.joint,
                        format!("multiplier {k} and offset {o} must be finite"),
                    ));
                }
                // q_current = k·q_next + o, and q_name = multiplier·q_current + offset.
                offset += multiplier * o;
                multiplier *= k;
                let next = tag.joint.as_str();
                let Some(master) = joint(next) else {
                    return Err(bad(current, next, "the URDF has no such joint".into()));
                };
                let Some(m_index) = self.joint_index(next) else {
                    return Err(bad(
                        current,
                        next,
                        format!(
                            "`{next}` is a {} joint, which has no position",
                            format!("{:?}", master.joint_type).to_lowercase()
                        ),
                    ));
                };
                steps += 1;
                if m_index == index || steps > self.joint_names.len() {
                    return Err(bad(current, next, "the mimic chain is a loop".into()));
                }
                match &master.mimic {
                    None => break m_index,
                    Some(t) => {
                        current = next;
                        tag = t;
                    }
                }
            };
            let tag_master = self.joint_index(&direct.0).expect("checked in the walk");
            let (tag_multiplier, tag_offset) = (direct.1, direct.2);
            self.mimics.push(Mimic {
                joint: index,
                master,
                multiplier,
                offset,
                tag_master,
                tag_multiplier,
                tag_offset,
            });
            depth.push(steps);
        }
        let mut order: Vec<usize> = (0..self.mimics.len()).collect();
        order.sort_by_key(|&i| (depth[i], self.mimics[i].joint));
        self.mimics = order.iter().map(|&i| self.mimics[i]).collect();
        for m in self.mimics.clone() {
            self.narrow_master(&m)?;
        }
        Ok(())
    }

    /// Position of mimic `m` for its master at `q_master`, evaluated tag by tag as
    /// [`RobotModel::apply_mimic`] does.
    fn chain_value(&self, m: &Mimic, q_master: f64) -> f64 {
        let parent = match self.mimic_of(m.tag_master) {
            Some(up) => self.chain_value(up, q_master),
            None => q_master,
        };
        m.tag_multiplier * parent + m.tag_offset
    }

    /// Intersect the master's position range and velocity limit with those of mimic `m`
    /// mapped through the relation, so that any master position in range keeps the mimic in
    /// its own.
    fn narrow_master(&mut self, m: &Mimic) -> Result<(), ModelError> {
        let (j, k) = (m.joint, m.master);
        let (lo_m, hi_m) = (self.lower[j], self.upper[j]);
        let bad = |reason: String| ModelError::BadMimic {
            joint: self.joint_names[j].clone(),
            master: self.joint_names[k].clone(),
            reason,
        };
        if m.multiplier == 0.0 {
            if !(lo_m..=hi_m).contains(&m.offset) {
                return Err(bad(format!(
                    "multiplier 0 holds it at {} outside its limits [{lo_m}, {hi_m}]",
                    m.offset
                )));
            }
            return Ok(());
        }
        let (a, b) = ((lo_m - m.offset) / m.multiplier, (hi_m - m.offset) / m.multiplier);
        let (mapped_lo, mapped_hi) = if m.multiplier > 0.0 { (a, b) } else { (b, a) };
        let inside = |q: f64| (lo_m..=hi_m).contains(&self.chain_value(m, q));
        let mut lower = self.lower[k].max(mapped_lo);
        let mut upper = self.upper[k].min(mapped_hi);
        // Rounding of the division: step each bound inward (by about one rounding) until its
        // mimic value is in range.
        let ulp = |x: f64| f64::EPSILON * x.abs().max(1.0);
        for _ in 0..4 {
            if lower.is_finite() && !inside(lower) {
                lower += ulp(lower);
            }
            if upper.is_finite() && !inside(upper) {
                upper -= ulp(upper);
            }
        }
        let range = upper - lower;
        let outside = |q: f64| q.is_finite() && !inside(q);
        if range.is_nan() || range <= MIMIC_MIN_RANGE || outside(lower) || outside(upper) {
            return Err(bad(format!(
                "its limits [{lo_m}, {hi_m}] leave `{}` no range within [{}, {}]",
                self.joint_names[k], self.lower[k], self.upper[k]
            )));
        }
        self.lower[k] = lower;
        self.upper[k] = upper;
        self.velocity[k] = self.velocity[k].min(self.velocity[j] / m.multiplier.abs());
        Ok(())
    }

    /// The frames of `RobotConfig::frames`: a link's own frame, or a frame at an offset from
    /// one, added after the links' frames (a frame of its own, not a link: no name to look up).
    fn resolve_task_frames(&mut self, config: &RobotConfig) -> Result<TaskFrames, ModelError> {
        let mut ids = [FrameId(0); 6];
        for (id, (role, frame)) in ids.iter_mut().zip(config.frames.roles()) {
            let link = self
                .frame_id(&frame.link)
                .ok_or_else(|| ModelError::MissingFrame { role, name: frame.link.clone() })?;
            *id = if frame.is_link() {
                link
            } else {
                let pose =
                    urdf_rs::Pose { xyz: urdf_rs::Vec3(frame.xyz), rpy: urdf_rs::Vec3(frame.rpy) };
                let at = &self.frames[link.0];
                let t_body_frame = at.t_body_frame * urdf_pose(&pose);
                let body = at.body;
                self.frames.push(Frame { name: format!("frames.{role}"), body, t_body_frame });
                FrameId(self.frames.len() - 1)
            };
        }
        let [left_sole, right_sole, left_ankle, right_ankle, waist, torso] = ids;
        Ok(TaskFrames { left_sole, right_sole, left_ankle, right_ankle, waist, torso })
    }

    /// The number of link frames: the first frames, those [`RobotModel::frame_id`] finds.
    pub(crate) fn link_frame_count(&self) -> usize {
        self.frame_index.len()
    }

    /// Whether `frame` is a link's (else a task frame at an offset from one).
    pub fn is_link_frame(&self, frame: FrameId) -> bool {
        frame.0 < self.link_frame_count()
    }
}

/// Position and velocity limits of a movable joint, the config's override applied key by key.
fn joint_limits(
    joint: &urdf_rs::Joint,
    over: Option<&wpg_common::config::JointOverride>,
) -> Result<Limits, ModelError> {
    let continuous = joint.joint_type == urdf_rs::JointType::Continuous;
    let (urdf_lower, urdf_upper) = if continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (joint.limit.lower, joint.limit.upper)
    };
    let lower = over.and_then(|o| o.lower).unwrap_or(urdf_lower);
    let upper = over.and_then(|o| o.upper).unwrap_or(urdf_upper);
    let velocity = over.and_then(|o| o.velocity).unwrap_or(joint.limit.velocity);
    let name = || joint.name.clone();
    let range_ok = if continuous && lower == f64::NEG_INFINITY && upper == f64::INFINITY {
        true
    } else {
        lower.is_finite() && upper.is_finite() && lower < upper
    };
    if !range_ok {
        return Err(ModelError::NoPositionLimits { joint: name(), lower, upper });
    }
    if !(velocity.is_finite() && velocity > 0.0) {
        return Err(ModelError::NoVelocityLimit { joint: name(), velocity });
    }
    Ok(Limits { lower, upper, velocity })
}

/// The URDF's links and joints indexed, with the tree checked: one root, one parent per link,
/// every link reachable from the root.
struct Tree<'a> {
    urdf: &'a urdf_rs::Robot,
    link_index: BTreeMap<&'a str, usize>,
    /// Joints (URDF indices) whose parent is each link, in URDF order.
    children: Vec<Vec<usize>>,
    /// The floating base's link.
    root: usize,
    /// The dropped `world` link and its floating joint, if the URDF has them.
    world: Option<(String, String)>,
}

impl<'a> Tree<'a> {
    fn new(urdf: &'a urdf_rs::Robot) -> Result<Tree<'a>, ModelError> {
        if urdf.links.is_empty() {
            return Err(ModelError::NoLink);
        }
        let mut link_index = BTreeMap::new();
        for (i, link) in urdf.links.iter().enumerate() {
            if link_index.insert(link.name.as_str(), i).is_some() {
                return Err(ModelError::DuplicateLink { name: link.name.clone() });
            }
        }
        let mut joint_names = BTreeMap::new();
        let mut children = vec![Vec::new(); urdf.links.len()];
        let mut parents: Vec<Vec<&str>> = vec![Vec::new(); urdf.links.len()];
        for (j, joint) in urdf.joints.iter().enumerate() {
            if joint_names.insert(joint.name.as_str(), j).is_some() {
                return Err(ModelError::DuplicateJoint { name: joint.name.clone() });
            }
            let find = |link: &str| {
                link_index.get(link).copied().ok_or_else(|| ModelError::UnknownLink {
                    joint: joint.name.clone(),
                    link: link.to_owned(),
                })
            };
            let parent = find(&joint.parent.link)?;
            let child = find(&joint.child.link)?;
            children[parent].push(j);
            parents[child].push(&joint.name);
        }
        for (i, p) in parents.iter().enumerate() {
            if p.len() > 1 {
                return Err(ModelError::SeveralParents {
                    link: urdf.links[i].name.clone(),
                    joints: p.iter().map(|s| s.to_string()).collect(),
                });
            }
        }
        let roots: Vec<usize> = (0..urdf.links.len()).filter(|&i| parents[i].is_empty()).collect();
        let root = match roots.as_slice() {
            [root] => *root,
            // Every link has a parent: the joints form a loop through all of them.
            [] => return Err(ModelError::Disconnected { link: urdf.links[0].name.clone() }),
            _ => {
                return Err(ModelError::SeveralRoots {
                    roots: roots.iter().map(|&i| urdf.links[i].name.clone()).collect(),
                });
            }
        };
        let mut tree = Tree { urdf, link_index, children, root, world: None };
        let mut reached = vec![false; urdf.links.len()];
        let mut stack = vec![root];
        while let Some(link) = stack.pop() {
            reached[link] = true;
            stack.extend(tree.children[link].iter().map(|&j| tree.child_of(j)));
        }
        if let Some(i) = reached.iter().position(|r| !r) {
            return Err(ModelError::Disconnected { link: urdf.links[i].name.clone() });
        }
        tree.find_floating_base()?;
        Ok(tree)
    }

    /// Drop a root `world` link joined by a `floating` joint (module doc); refuse a root
    /// `world` link with any other joint, a fixed base.
    fn find_floating_base(&mut self) -> Result<(), ModelError> {
        let link = &self.urdf.links[self.root];
        let joints = &self.children[self.root];
        let floating = joints
            .iter()
            .find(|&&j| self.urdf.joints[j].joint_type == urdf_rs::JointType::Floating);
        if let Some(&j) = floating {
            let joint = &self.urdf.joints[j];
            let empty = link.inertial.mass.value == 0.0
                && link.visual.is_empty()
                && link.collision.is_empty();
            if !empty || joints.len() != 1 {
                return Err(ModelError::UnsupportedJoint {
                    joint: joint.name.clone(),
                    kind: "floating".into(),
                    reason: format!(
                        "a floating joint is the floating base only from a root link without \
                         mass, geometry or other joints, and root link `{}` has {}",
                        link.name,
                        if empty { "other joints" } else { "mass or geometry" }
                    ),
                });
            }
            self.world = Some((link.name.clone(), joint.name.clone()));
            self.root = self.child_of(j);
        } else if link.name == "world"
            && let Some(&j) = joints.first()
        {
            let joint = &self.urdf.joints[j];
            return Err(ModelError::FixedBase {
                joint: joint.name.clone(),
                kind: format!("{:?}", joint.joint_type).to_lowercase(),
                link: link.name.clone(),
            });
        }
        Ok(())
    }

    fn child_of(&self, joint: usize) -> usize {
        self.link_index[self.urdf.joints[joint].child.link.as_str()]
    }

    /// Bodies, frames and joint names in depth-first order; limits, home and task frames are
    /// filled in afterwards by the caller.
    fn build(&self, urdf: &urdf_rs::Robot) -> Result<RobotModel, ModelError> {
        let mut model = RobotModel {
            name: String::new(),
            bodies: vec![Body {
                parent: None,
                t_parent_joint: Isometry3::identity(),
                motion: None,
                mass: 0.0,
                com_body: Vector3::zeros(),
                subtree_mass: 0.0,
            }],
            frames: Vec::new(),
            frame_index: BTreeMap::new(),
            joint_names: Vec::new(),
            lower: Vec::new(),
            upper: Vec::new(),
            velocity: Vec::new(),
            home: Vec::new(),
            mimics: Vec::new(),
            notices: Vec::new(),
            world_link: None,
            task_frames: TaskFrames {
                left_sole: FrameId(0),
                right_sole: FrameId(0),
                left_ankle: FrameId(0),
                right_ankle: FrameId(0),
                waist: FrameId(0),
                torso: FrameId(0),
            },
            sole_length: 0.0,
            sole_width: 0.0,
            mass: 0.0,
            t_world_base_home: Isometry3::identity(),
            centroidal: None,
        };
        // Mass moments Σ m·c per body, in the body frame, divided by the mass at the end.
        let mut moments = vec![Vector3::zeros()];
        self.visit(urdf, self.root, 0, Isometry3::identity(), &mut model, &mut moments)?;
        for (body, moment) in model.bodies.iter_mut().zip(&moments) {
            if body.mass > 0.0 {
                body.com_body = moment / body.mass;
            }
        }
        for b in (0..model.bodies.len()).rev() {
            model.bodies[b].subtree_mass += model.bodies[b].mass;
            if let Some(p) = model.bodies[b].parent {
                let m = model.bodies[b].subtree_mass;
                model.bodies[p].subtree_mass += m;
            }
        }
        model.mass = model.bodies[0].subtree_mass;
        if model.mass.is_nan() || model.mass <= 0.0 {
            return Err(ModelError::NoMass);
        }
        Ok(model)
    }

    /// Add link `link`, attached to `body` at `t_body_link`, and everything below it.
    fn visit(
        &self,
        urdf: &urdf_rs::Robot,
        link: usize,
        body: usize,
        t_body_link: Isometry3<f64>,
        model: &mut RobotModel,
        moments: &mut Vec<Vector3<f64>>,
    ) -> Result<(), ModelError> {
        let l = &urdf.links[link];
        let mass = l.inertial.mass.value;
        if !(mass.is_finite() && mass >= 0.0) {
            return Err(ModelError::BadInertial {
                link: l.name.clone(),
                reason: format!("mass {mass} kg is not a finite non-negative number"),
            });
        }
        let com = (t_body_link * Point3::from(l.inertial.origin.xyz.0)).coords;
        if !com.iter().all(|c| c.is_finite()) {
            return Err(ModelError::BadInertial {
                link: l.name.clone(),
                reason: "its origin is not finite".into(),
            });
        }
        model.bodies[body].mass += mass;
        moments[body] += mass * com;
        model.frame_index.insert(l.name.clone(), FrameId(model.frames.len()));
        model.frames.push(Frame { name: l.name.clone(), body, t_body_frame: t_body_link });

        for &j in &self.children[link] {
            let joint = &urdf.joints[j];
            let t_body_joint = t_body_link * urdf_pose(&joint.origin);
            let child = self.child_of(j);
            let axis = || {
                let v = Vector3::from(joint.axis.xyz.0);
                let n = v.norm();
                if n.is_finite() && n > 1e-9 {
                    Ok(Unit::new_normalize(v))
                } else {
                    Err(ModelError::BadAxis { joint: joint.name.clone() })
                }
            };
            let motion = match joint.joint_type {
                urdf_rs::JointType::Fixed => {
                    self.visit(urdf, child, body, t_body_joint, model, moments)?;
                    continue;
                }
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointMotion::Revolute(axis()?)
                }
                urdf_rs::JointType::Prismatic => JointMotion::Prismatic(axis()?),
                ref other => {
                    let reason = match other {
                        urdf_rs::JointType::Floating => {
                            "a floating joint is supported only as the floating base, from a \
                             root link without mass or geometry"
                        }
                        urdf_rs::JointType::Planar => {
                            "a planar joint (3 DoF in a plane) is not supported: the walking \
                             robot needs a free 6-D base and 1-DoF joints"
                        }
                        _ => {
                            "only revolute, continuous, prismatic and fixed joints are supported \
                             (model a multi-DoF joint as a chain of 1-DoF joints)"
                        }
                    };
                    return Err(ModelError::UnsupportedJoint {
                        joint: joint.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                        reason: reason.into(),
                    });
                }
            };
            let new_body = model.bodies.len();
            model.bodies.push(Body {
                parent: Some(body),
                t_parent_joint: t_body_joint,
                motion: Some(motion),
                mass: 0.0,
                com_body: Vector3::zeros(),
                subtree_mass: 0.0,
            });
            moments.push(Vector3::zeros());
            model.joint_names.push(joint.name.clone());
            self.visit(urdf, child, new_body, Isometry3::identity(), model, moments)?;
        }
        Ok(())
    }
}

/// Rotation of a revolute joint or translation of a prismatic one at position `q`.
pub(crate) fn joint_transform(motion: &JointMotion, q: f64) -> Isometry3<f64> {
    match motion {
        JointMotion::Revolute(axis) => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(axis, q),
        ),
        JointMotion::Prismatic(axis) => Isometry3::from_parts(
            Translation3::from(axis.into_inner() * q),
            UnitQuaternion::identity(),
        ),
    }
}
