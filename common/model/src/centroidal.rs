//! Centroidal momentum of a joint motion and the whole-body ZMP it implies: is the motion the
//! IK produces dynamically feasible on flat ground?
//!
//! # Centroidal momentum
//!
//! For a configuration (`t_world_base`, `q`) with generalised velocity `v` (the convention of
//! [`crate::KinematicsData`]: base-origin linear velocity and base angular velocity in world
//! axes, then q̇), with body i of mass m_i, CoM c_i, CoM velocity ċ_i, angular velocity ω_i
//! and rotational inertia I_i about its CoM in its own axes (rotation R_i to world):
//!
//! ```text
//! m   = Σ m_i                                          total mass [kg]
//! c   = Σ m_i c_i / m                                  CoM [m]
//! P   = Σ m_i ċ_i = m ċ                                linear momentum [kg·m/s]
//! L_G = Σ m_i (c_i − c) × ċ_i + R_i I_i R_iᵀ ω_i       angular momentum about c [kg·m²/s]
//! ```
//!
//! The body velocities come from one pass down the tree (o_b: the origin of body b's frame,
//! which is its joint's origin; a_b: the joint axis in world; p: the parent body):
//!
//! ```text
//! revolute:  ω_b = ω_p + a_b q̇_b,  ȯ_b = ȯ_p + ω_p × (o_b − o_p)
//! prismatic: ω_b = ω_p,            ȯ_b = ȯ_p + ω_p × (o_b − o_p) + a_b q̇_b
//! ċ_b = ȯ_b + ω_b × (c_b − o_b)
//! ```
//!
//! A body is a link with the links welded to it by fixed joints (see [`crate::RobotModel`]).
//! [`RobotModel`] keeps only masses and CoMs, so [`CentroidalModel`] reads the rotational
//! inertias from the same URDF: each `<inertial>` (mass m_l, CoM c_l and inertia tensor I_l
//! in the frame of its `<origin xyz rpy>`, rotation R_l to the body frame) is merged into its
//! body by the parallel-axis theorem,
//!
//! ```text
//! I_b = Σ_l R_l I_l R_lᵀ + m_l (|d_l|² E − d_l d_lᵀ),   d_l = c_l − c_b.
//! ```
//!
//! # Whole-body ZMP
//!
//! With gravity g⃗ = (0, 0, −g), the ground must supply the force F and, about the CoM, the
//! moment τ_G that produce the momentum rates (Newton and Euler about the CoM):
//!
//! ```text
//! F = Ṗ − m g⃗ = (Ṗ_x, Ṗ_y, Ṗ_z + m g),      τ_G = L̇_G.
//! ```
//!
//! The ZMP p = (p_x, p_y, z_g) is the point of the ground where that reaction has no moment
//! about horizontal axes: τ_G = τ_p + (p − c) × F with τ_p,x = τ_p,y = 0. The x and y rows,
//!
//! ```text
//! L̇_G,x =  (p_y − c_y) F_z + (c_z − z_g) F_y
//! L̇_G,y = −(p_x − c_x) F_z − (c_z − z_g) F_x
//! ```
//!
//! give
//!
//! ```text
//! p_x = c_x − (c_z − z_g) Ṗ_x / (Ṗ_z + m g) − L̇_G,y / (Ṗ_z + m g)
//! p_y = c_y − (c_z − z_g) Ṗ_y / (Ṗ_z + m g) + L̇_G,x / (Ṗ_z + m g)
//! ```
//!
//! With L̇_G = 0 and Ṗ_z = 0 this is the cart-table ZMP p = c − (c_z − z_g) c̈ / g of the
//! lateral plane (sec. 4, eq. 10, C = \[1, 0, −h/g\]); the difference between the two is what
//! the template ignores (limb swing, vertical CoM motion). The ZMP is undefined when the
//! ground would have to pull (F_z ≤ 0): [`zmp_from_momentum_rate`] returns `None` then.
//!
//! # From a trajectory
//!
//! [`whole_body_zmp`] takes what the IK publishes per tick (base pose and q at the period dt)
//! and differentiates it in time with central differences, then differentiates the momenta
//! again in the same way (k: sample index):
//!
//! ```text
//! q̇_k ≈ (q_{k+1} − q_{k−1}) / (2 dt)                 (base origin alike)
//! ω_k ≈ (log(R_{k+1} R_kᵀ) − log(R_{k−1} R_kᵀ)) / (2 dt)   (world axes, SO(3) log)
//! Ṗ_k ≈ (P_{k+1} − P_{k−1}) / (2 dt),   L̇_k ≈ (L_{k+1} − L_{k−1}) / (2 dt)
//! ```
//!
//! The first and last samples use the three-point one-sided rule
//! ẋ_0 ≈ (−3 x_0 + 4 x_1 − x_2) / (2 dt) (mirrored at the end), so every sample has an output.
//! Interior errors are O(dt²); the momentum rate of the first two and last two samples mixes a
//! one-sided velocity with central ones and is only O(dt): those samples are marked
//! [`Stencil::Boundary`]. All three rules are exact on quadratics in time (and on rotations
//! about a fixed axis by an angle quadratic in time).
//!
//! Comparing with MuJoCo: its free-joint `qvel` has the angular velocity in the body frame
//! (here world axes), and rotor inertia (`armature`) is joint-space inertia that no link
//! carries, so it changes joint torques but not the centroidal momentum nor the ZMP.

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Translation3, Vector2, Vector3};
use wpg_common::msgs::{JointState, Pose};

use crate::kinematics::KinematicsData;
use crate::model::{CentroidalModel, FrameId, JointMotion, RobotModel};
use crate::spatial::{log_so3, quat_from_xyzw, urdf_pose};

/// Standard gravity g \[m/s²\], the default of [`ZmpSettings`].
pub const STANDARD_GRAVITY: f64 = 9.81;

/// Relative tolerance of the inertia checks: principal moments may be negative, or break the
/// triangle inequality, by this fraction of the trace \[–\] (URDFs carry ~10 significant digits).
const INERTIA_TOLERANCE: f64 = 1e-9;

/// A link whose principal moments break the triangle inequality by at most this fraction of
/// the trace \[–\] is kept as given and reported ([`CentroidalModel::non_physical_links`]):
/// URDFs exported from CAD ship such links (Talos's `gripper_*_motor_single_link`, by 1.3 %),
/// and Pinocchio loads them. A larger break is refused: more likely a typo or a unit error.
pub const NON_PHYSICAL_TOLERANCE: f64 = 0.05;

/// Relative tolerance of the check that the URDF's masses and CoMs are the model's \[–\].
const MATCH_TOLERANCE: f64 = 1e-9;

/// A problem with the inertias or with a trajectory, naming the link or the sample.
#[derive(Debug, thiserror::Error)]
pub enum CentroidalError {
    #[error("{}: cannot read the URDF: {message}", path.display())]
    Urdf { path: PathBuf, message: String },
    #[error("link `{link}` of the URDF is not a frame of the robot model (another URDF?)")]
    UnknownLink { link: String },
    #[error("link `{link}` has an invalid inertia: {reason}")]
    BadInertia { link: String, reason: String },
    #[error("the URDF's inertials do not match the robot model: {detail}")]
    ModelMismatch { detail: String },
    #[error("{0}")]
    Settings(String),
    #[error("a trajectory needs at least 3 samples, got {count}")]
    TooFewSamples { count: usize },
    #[error("sample {sample}: q has {got} entries, the model {expected} joints")]
    JointCount { sample: usize, got: usize, expected: usize },
    #[error("sample {sample}: q is not finite")]
    NonFiniteJoints { sample: usize },
    #[error("sample {sample}: the base pose is not finite or its quaternion is not unit")]
    BadBasePose { sample: usize },
}

// The struct is data only and defined in `model`, so that every `RobotModel` carries its own
// without `model` depending on this module.
impl CentroidalModel {
    /// Merge the `<inertial>` of every link of `urdf` into the bodies of `model` (built from
    /// that URDF). Checks every inertia tensor: finite, symmetric by construction, principal
    /// moments ≥ 0 and satisfying the triangle inequality I_1 + I_2 ≥ I_3 (a physical rigid
    /// body; MuJoCo refuses the others too), within 1e-9 of the trace — a link breaking it by
    /// at most [`NON_PHYSICAL_TOLERANCE`] of the trace is kept and listed in
    /// [`CentroidalModel::non_physical_links`], a larger break refused; and that the merged
    /// masses and CoMs are the model's. A link without `<inertial>` has no mass and no
    /// inertia; a massless link's inertia, if any, is kept as given.
    pub fn new(
        model: &RobotModel,
        urdf: &urdf_rs::Robot,
    ) -> Result<CentroidalModel, CentroidalError> {
        let nb = model.bodies.len();
        // The dropped `world` link (module `model`) has no mass and is no frame.
        let model_links =
            || urdf.links.iter().filter(|l| model.world_link.as_ref() != Some(&l.name));
        if model_links().count() != model.link_frame_count() {
            return Err(CentroidalError::ModelMismatch {
                detail: format!(
                    "the URDF has {} links, the model {} link frames",
                    model_links().count(),
                    model.link_frame_count()
                ),
            });
        }
        // Each link's mass, CoM in its body frame and inertia in the body axes about that CoM.
        let mut links = Vec::with_capacity(urdf.links.len());
        let mut non_physical = Vec::new();
        for link in model_links() {
            let id = model
                .frame_id(&link.name)
                .ok_or_else(|| CentroidalError::UnknownLink { link: link.name.clone() })?;
            let frame = &model.frames[id.0];
            let inertial = &link.inertial;
            let i = &inertial.inertia;
            let inertia_inertial = Matrix3::new(
                i.ixx, i.ixy, i.ixz, //
                i.ixy, i.iyy, i.iyz, //
                i.ixz, i.iyz, i.izz,
            );
            if !check_inertia(&link.name, &inertia_inertial)? {
                non_physical.push(link.name.clone());
            }
            let t_body_inertial = frame.t_body_frame * urdf_pose(&inertial.origin);
            let r = t_body_inertial.rotation.to_rotation_matrix();
            let inertia = r.matrix() * inertia_inertial * r.matrix().transpose();
            links.push((
                frame.body,
                inertial.mass.value,
                t_body_inertial.translation.vector,
                inertia,
            ));
        }
        let mut mass = vec![0.0; nb];
        let mut moment = vec![Vector3::zeros(); nb];
        for &(b, m, c, _) in &links {
            mass[b] += m;
            moment[b] += m * c;
        }
        let com: Vec<Vector3<f64>> = (0..nb)
            .map(|b| if mass[b] > 0.0 { moment[b] / mass[b] } else { Vector3::zeros() })
            .collect();
        let mut inertia_body = vec![Matrix3::zeros(); nb];
        for &(b, m, c, inertia) in &links {
            let d = c - com[b];
            inertia_body[b] +=
                inertia + m * (Matrix3::identity() * d.norm_squared() - d * d.transpose());
        }
        for (b, body) in model.bodies.iter().enumerate() {
            let mass_scale = model.mass.max(f64::MIN_POSITIVE);
            if (mass[b] - body.mass).abs() > MATCH_TOLERANCE * mass_scale
                || (com[b] - body.com_body).norm() > MATCH_TOLERANCE * (1.0 + body.com_body.norm())
            {
                return Err(CentroidalError::ModelMismatch {
                    detail: format!(
                        "body {b}: mass {} kg, CoM {:?} m in the URDF; {} kg, {:?} m in the model",
                        mass[b],
                        com[b].as_slice(),
                        body.mass,
                        body.com_body.as_slice()
                    ),
                });
            }
        }
        let mut body_frame = Vec::with_capacity(nb);
        let mut t_frame_body = Vec::with_capacity(nb);
        for b in 0..nb {
            // Every body has its own link's frame (the first one of the body), at the identity.
            let Some(f) = model.frames.iter().position(|f| f.body == b) else {
                return Err(CentroidalError::ModelMismatch {
                    detail: format!("body {b} has no frame"),
                });
            };
            body_frame.push(FrameId(f));
            t_frame_body.push(model.frames[f].t_body_frame.inverse());
        }
        Ok(CentroidalModel { inertia_body, body_frame, t_frame_body, non_physical })
    }

    /// The links whose inertia breaks the triangle inequality by less than
    /// [`NON_PHYSICAL_TOLERANCE`] of its trace, kept as given (URDF order).
    pub fn non_physical_links(&self) -> &[String] {
        &self.non_physical
    }

    /// Rotational inertia of every body about its CoM, in the body frame \[kg·m²\], in model
    /// body order (body 0 is the floating base; body j + 1 is moved by joint j of `q`).
    pub fn body_inertias(&self) -> &[Matrix3<f64>] {
        &self.inertia_body
    }
}

/// An inertia tensor \[kg·m²\] is that of a physical rigid body: finite, principal moments
/// non-negative and each at most the sum of the two others (within [`INERTIA_TOLERANCE`]).
/// `Ok(false)`: it breaks the triangle inequality by at most [`NON_PHYSICAL_TOLERANCE`].
fn check_inertia(link: &str, inertia: &Matrix3<f64>) -> Result<bool, CentroidalError> {
    let bad = |reason: String| CentroidalError::BadInertia { link: link.to_owned(), reason };
    if !inertia.iter().all(|x| x.is_finite()) {
        return Err(bad("an entry is not finite".into()));
    }
    let moments = SymmetricEigen::new(*inertia).eigenvalues;
    let tol = INERTIA_TOLERANCE * inertia.trace().abs();
    let (lo, hi) = (moments.min(), moments.max());
    if lo < -tol {
        return Err(bad(format!("principal moments {moments:?} kg·m²: one is negative")));
    }
    let excess = hi - (moments.sum() - hi);
    if excess > NON_PHYSICAL_TOLERANCE * inertia.trace().abs() {
        return Err(bad(format!(
            "principal moments {:?} kg·m² break the triangle inequality I1 + I2 ≥ I3 by \
             {excess:.3e} kg·m², more than {} % of the trace",
            moments.as_slice(),
            100.0 * NON_PHYSICAL_TOLERANCE
        )));
    }
    Ok(excess <= tol)
}

/// Mutable centroidal state of one configuration with velocity: forward kinematics, every
/// body's twist, the CoM and the centroidal momentum. Allocated once for a model;
/// [`CentroidalData::update`] allocates nothing.
#[derive(Clone, Debug)]
pub struct CentroidalData {
    kinematics: KinematicsData,
    /// Per body: pose in world.
    t_world_body: Vec<Isometry3<f64>>,
    /// Per body: linear velocity ȯ_b of the body frame's origin, world \[m/s\].
    v_origin: Vec<Vector3<f64>>,
    /// Per body: angular velocity ω_b, world \[rad/s\].
    omega: Vec<Vector3<f64>>,
    /// Per body: CoM velocity ċ_b, world \[m/s\].
    v_com: Vec<Vector3<f64>>,
    /// Per body: CoM c_b, world \[m\].
    com_body: Vec<Vector3<f64>>,
    linear_momentum: Vector3<f64>,
    angular_momentum: Vector3<f64>,
    mass: f64,
}

impl CentroidalData {
    /// Workspace for `model`, at rest at the identity configuration until the first update.
    pub fn new(model: &RobotModel) -> Self {
        let nb = model.bodies.len();
        CentroidalData {
            kinematics: KinematicsData::new(model),
            t_world_body: vec![Isometry3::identity(); nb],
            v_origin: vec![Vector3::zeros(); nb],
            omega: vec![Vector3::zeros(); nb],
            v_com: vec![Vector3::zeros(); nb],
            com_body: vec![Vector3::zeros(); nb],
            linear_momentum: Vector3::zeros(),
            angular_momentum: Vector3::zeros(),
            mass: model.mass(),
        }
    }

    /// Kinematics, body twists and centroidal momentum (module doc) at the configuration
    /// (`t_world_base`, `q` \[rad or m\]) moving with `v` (6 + n: base-origin linear velocity
    /// \[m/s\] and base angular velocity \[rad/s\], both world axes, then q̇ \[rad/s or m/s\]).
    ///
    /// Panics if `q` is not `model.nq()` long or `v` not `model.nv()` long, or if
    /// `centroidal` was built for another model.
    pub fn update(
        &mut self,
        model: &RobotModel,
        centroidal: &CentroidalModel,
        t_world_base: &Isometry3<f64>,
        q: &[f64],
        v: &[f64],
    ) {
        let nb = model.bodies.len();
        assert_eq!(v.len(), model.nv(), "v has {} entries, need {}", v.len(), model.nv());
        assert_eq!(centroidal.inertia_body.len(), nb, "CentroidalModel of another model");
        self.kinematics.update(model, t_world_base, q);
        for b in 0..nb {
            self.t_world_body[b] = self.kinematics.t_world_frame(model, centroidal.body_frame[b])
                * centroidal.t_frame_body[b];
        }
        self.v_origin[0] = Vector3::new(v[0], v[1], v[2]);
        self.omega[0] = Vector3::new(v[3], v[4], v[5]);
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            let (Some(p), Some(motion)) = (body.parent, &body.motion) else { continue };
            let qd = v[6 + b - 1];
            let t = &self.t_world_body[b];
            let lever = t.translation.vector - self.t_world_body[p].translation.vector;
            let mut v_o = self.v_origin[p] + self.omega[p].cross(&lever);
            let mut w = self.omega[p];
            match motion {
                JointMotion::Revolute(axis) => w += t.rotation * axis.into_inner() * qd,
                JointMotion::Prismatic(axis) => v_o += t.rotation * axis.into_inner() * qd,
            }
            self.v_origin[b] = v_o;
            self.omega[b] = w;
        }
        let mut p_sum = Vector3::zeros();
        for (b, body) in model.bodies.iter().enumerate() {
            let t = &self.t_world_body[b];
            let c = t.rotation * body.com_body + t.translation.vector;
            self.com_body[b] = c;
            self.v_com[b] = self.v_origin[b] + self.omega[b].cross(&(c - t.translation.vector));
            p_sum += body.mass * self.v_com[b];
        }
        let com = self.kinematics.com();
        let mut l_sum = Vector3::zeros();
        for (b, body) in model.bodies.iter().enumerate() {
            let r = self.t_world_body[b].rotation.to_rotation_matrix();
            let inertia_world = r.matrix() * centroidal.inertia_body[b] * r.matrix().transpose();
            l_sum += body.mass * (self.com_body[b] - com).cross(&self.v_com[b])
                + inertia_world * self.omega[b];
        }
        self.linear_momentum = p_sum;
        self.angular_momentum = l_sum;
        self.mass = model.mass();
    }

    /// The forward kinematics of the last update (frame poses, CoM Jacobian, ...).
    pub fn kinematics(&self) -> &KinematicsData {
        &self.kinematics
    }

    /// Whole-body CoM c, world \[m\].
    pub fn com(&self) -> Vector3<f64> {
        self.kinematics.com()
    }

    /// CoM velocity ċ = P / m, world \[m/s\].
    pub fn com_velocity(&self) -> Vector3<f64> {
        self.linear_momentum / self.mass
    }

    /// Linear momentum P = Σ m_i ċ_i, world \[kg·m/s\].
    pub fn linear_momentum(&self) -> Vector3<f64> {
        self.linear_momentum
    }

    /// Angular momentum about the CoM L_G = Σ m_i (c_i − c) × ċ_i + R_i I_i R_iᵀ ω_i, world
    /// axes \[kg·m²/s\].
    pub fn angular_momentum(&self) -> Vector3<f64> {
        self.angular_momentum
    }
}

/// The whole-body ZMP on the ground plane z = `z_ground` \[m\], world (x, y) \[m\], of a robot of
/// `mass` \[kg\] with CoM `com` \[m\] whose linear momentum changes at `linear_momentum_rate` Ṗ
/// \[N\] and angular momentum about the CoM at `angular_momentum_rate` L̇_G \[N·m\], under gravity
/// `gravity` g \[m/s²\] along −z:
///
/// ```text
/// p_x = c_x − (c_z − z_g) Ṗ_x / (Ṗ_z + m g) − L̇_G,y / (Ṗ_z + m g)
/// p_y = c_y − (c_z − z_g) Ṗ_y / (Ṗ_z + m g) + L̇_G,x / (Ṗ_z + m g)
/// ```
///
/// (derivation in the module doc). `None` when the ground would have to pull (Ṗ_z + m g ≤ 0)
/// or an input is not finite.
pub fn zmp_from_momentum_rate(
    com: &Vector3<f64>,
    linear_momentum_rate: &Vector3<f64>,
    angular_momentum_rate: &Vector3<f64>,
    mass: f64,
    z_ground: f64,
    gravity: f64,
) -> Option<Vector2<f64>> {
    let f_z = linear_momentum_rate.z + mass * gravity;
    let height = com.z - z_ground;
    let (pd, ld) = (linear_momentum_rate, angular_momentum_rate);
    let zmp = Vector2::new(
        com.x - height * pd.x / f_z - ld.y / f_z,
        com.y - height * pd.y / f_z + ld.x / f_z,
    );
    (f_z > 0.0 && zmp.iter().all(|x| x.is_finite())).then_some(zmp)
}

/// One configuration of a trajectory: the floating-base pose and the joint positions in the
/// model's joint order, as the IK publishes them ([`JointState`]).
pub trait BaseAndJoints {
    /// Floating-base pose in world; `None` if it is not a valid pose.
    fn t_world_base(&self) -> Option<Isometry3<f64>>;
    /// Joint positions \[rad or m\].
    fn q(&self) -> &[f64];
}

/// `base.position` \[m\] and `base.orientation` \[x, y, z, w\] (unit within 1e-6).
fn pose_to_isometry(base: &Pose) -> Option<Isometry3<f64>> {
    let rotation = quat_from_xyzw(&base.orientation)?;
    let [x, y, z] = base.position;
    [x, y, z]
        .iter()
        .all(|c| c.is_finite())
        .then(|| Isometry3::from_parts(Translation3::new(x, y, z), rotation))
}

impl BaseAndJoints for JointState {
    fn t_world_base(&self) -> Option<Isometry3<f64>> {
        pose_to_isometry(&self.base)
    }
    fn q(&self) -> &[f64] {
        &self.q
    }
}

impl BaseAndJoints for (Pose, Vec<f64>) {
    fn t_world_base(&self) -> Option<Isometry3<f64>> {
        pose_to_isometry(&self.0)
    }
    fn q(&self) -> &[f64] {
        &self.1
    }
}

impl BaseAndJoints for (Isometry3<f64>, Vec<f64>) {
    fn t_world_base(&self) -> Option<Isometry3<f64>> {
        let ok = self.0.translation.vector.iter().all(|c| c.is_finite())
            && self.0.rotation.coords.iter().all(|c| c.is_finite());
        ok.then_some(self.0)
    }
    fn q(&self) -> &[f64] {
        &self.1
    }
}

/// Sampling and ground of [`whole_body_zmp`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZmpSettings {
    /// Sample period dt \[s\] (the tick period).
    pub dt: f64,
    /// Height z_g of the flat ground in world \[m\] (0 with the base at
    /// [`RobotModel::t_world_base_home`]).
    pub z_ground: f64,
    /// Gravity g along −z \[m/s²\].
    pub gravity: f64,
}

impl ZmpSettings {
    /// Period `dt` \[s\], ground at z = 0, g = [`STANDARD_GRAVITY`].
    pub fn new(dt: f64) -> Self {
        ZmpSettings { dt, z_ground: 0.0, gravity: STANDARD_GRAVITY }
    }
}

/// Which finite differences gave a sample's momentum rate (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stencil {
    /// Central differences of momenta that come from central velocities: error O(dt²).
    Central,
    /// The first two or last two samples: one-sided velocities enter the rate, error O(dt).
    Boundary,
}

/// The centroidal state of one sample of a trajectory: world frame, SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentroidalSample {
    /// CoM c, world \[m\].
    pub com: Vector3<f64>,
    /// Linear momentum P = m ċ, world \[kg·m/s\].
    pub linear_momentum: Vector3<f64>,
    /// Angular momentum about the CoM L_G, world axes \[kg·m²/s\].
    pub angular_momentum: Vector3<f64>,
    /// Ṗ, world \[N\]: the ground's force is Ṗ − m g⃗.
    pub linear_momentum_rate: Vector3<f64>,
    /// L̇_G, world axes \[N·m\]: the ground's moment about the CoM.
    pub angular_momentum_rate: Vector3<f64>,
    /// Vertical ground reaction F_z = Ṗ_z + m g \[N\].
    pub normal_force: f64,
    /// Whole-body ZMP on z = z_g, world (x, y) \[m\]; `None` if F_z ≤ 0.
    pub zmp: Option<Vector2<f64>>,
    /// Cart-table ZMP of the same CoM motion, c − (c_z − z_g) Ṗ / (m g), world (x, y) \[m\]:
    /// what the lateral plane's model (eq. 10) predicts; the whole-body ZMP minus this is
    /// the effect of L̇_G and of the vertical CoM acceleration.
    pub cart_table_zmp: Vector2<f64>,
    /// How the momentum rate was differenced.
    pub stencil: Stencil,
}

/// d/dt at sample `k` of `n` (period `dt` \[s\]) of the sequence `x`: central inside, three-point
/// one-sided at both ends (module doc), written on differences so that a constant gives
/// exactly 0. Needs n ≥ 3.
fn d_dt<T>(n: usize, k: usize, dt: f64, x: impl Fn(usize) -> T) -> T
where
    T: Copy
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<f64, Output = T>,
{
    let s = 1.0 / (2.0 * dt);
    if k == 0 {
        ((x(1) - x(0)) * 3.0 - (x(2) - x(1))) * s
    } else if k == n - 1 {
        ((x(k) - x(k - 1)) * 3.0 - (x(k - 1) - x(k - 2))) * s
    } else {
        (x(k + 1) - x(k - 1)) * s
    }
}

/// Centroidal momentum, its rate and the whole-body ZMP at every sample of a trajectory: the
/// configurations `samples` (what the IK publishes per tick) at the period `settings.dt`,
/// differentiated in time as the module doc says. One output per sample, same order.
///
/// Errors: fewer than 3 samples, a non-positive or non-finite period or gravity, a
/// non-finite ground height, and samples whose base pose is invalid or whose q has the wrong
/// length or is not finite.
pub fn whole_body_zmp<S: BaseAndJoints>(
    model: &RobotModel,
    centroidal: &CentroidalModel,
    samples: &[S],
    settings: &ZmpSettings,
) -> Result<Vec<CentroidalSample>, CentroidalError> {
    let ZmpSettings { dt, z_ground, gravity } = *settings;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(CentroidalError::Settings(format!("period dt = {dt} s is not positive")));
    }
    if !(gravity.is_finite() && gravity > 0.0) {
        return Err(CentroidalError::Settings(format!("gravity {gravity} m/s² is not positive")));
    }
    if !z_ground.is_finite() {
        return Err(CentroidalError::Settings(format!("ground height {z_ground} m is not finite")));
    }
    let n = samples.len();
    if n < 3 {
        return Err(CentroidalError::TooFewSamples { count: n });
    }
    let nq = model.nq();
    let mut poses = Vec::with_capacity(n);
    for (k, s) in samples.iter().enumerate() {
        poses.push(s.t_world_base().ok_or(CentroidalError::BadBasePose { sample: k })?);
        let q = s.q();
        if q.len() != nq {
            return Err(CentroidalError::JointCount { sample: k, got: q.len(), expected: nq });
        }
        if !q.iter().all(|x| x.is_finite()) {
            return Err(CentroidalError::NonFiniteJoints { sample: k });
        }
    }

    let mut data = CentroidalData::new(model);
    let mut v = vec![0.0; model.nv()];
    let mut states = Vec::with_capacity(n);
    for k in 0..n {
        let lin = d_dt(n, k, dt, |i| poses[i].translation.vector);
        // Rotation vectors of the samples in the chart at R_k: log(R_i R_kᵀ) is 0 at i = k
        // and has derivative ω (world axes) there.
        let r_k_inv = poses[k].rotation.inverse();
        let ang = d_dt(n, k, dt, |i| log_so3(&(poses[i].rotation * r_k_inv)));
        v[..3].copy_from_slice(lin.as_slice());
        v[3..6].copy_from_slice(ang.as_slice());
        for j in 0..nq {
            v[6 + j] = d_dt(n, k, dt, |i| samples[i].q()[j]);
        }
        data.update(model, centroidal, &poses[k], samples[k].q(), &v);
        states.push((data.com(), data.linear_momentum(), data.angular_momentum()));
    }

    let mass = model.mass();
    let out = (0..n)
        .map(|k| {
            let (com, linear_momentum, angular_momentum) = states[k];
            let linear_momentum_rate = d_dt(n, k, dt, |i| states[i].1);
            let angular_momentum_rate = d_dt(n, k, dt, |i| states[i].2);
            let height = com.z - z_ground;
            let cart_table_zmp = Vector2::new(
                com.x - height * linear_momentum_rate.x / (mass * gravity),
                com.y - height * linear_momentum_rate.y / (mass * gravity),
            );
            CentroidalSample {
                com,
                linear_momentum,
                angular_momentum,
                linear_momentum_rate,
                angular_momentum_rate,
                normal_force: linear_momentum_rate.z + mass * gravity,
                zmp: zmp_from_momentum_rate(
                    &com,
                    &linear_momentum_rate,
                    &angular_momentum_rate,
                    mass,
                    z_ground,
                    gravity,
                ),
                cart_table_zmp,
                stencil: if (2..n - 2).contains(&k) { Stencil::Central } else { Stencil::Boundary },
            }
        })
        .collect();
    Ok(out)
}
