//! The whole-body IK of sec. 6.2: the strict-priority stack of eq. 14,
//!
//! ```text
//! (ᵂT_LFoot + ᵂT_RFoot) / (ᵂT_CoM + ᵂT_Waist^RPY) / T_TorsoRoll / T_Posture  ≪  C_joint + C_vel
//! ```
//!
//! solved at the velocity level and integrated once per tick, with `IkConfig::iterations`
//! re-linearised passes.
//!
//! - **Level 1**: both sole frames, 6-D each (position + orientation, world).
//! - **Level 2**: the CoM (3-D, world) and the waist orientation (3-D, world), equal weights
//!   (the "+" soft priority of eq. 14, identity weights as in OpenSoT).
//! - **Level 3**: torso roll about the walking direction: with ψ the heading of the reference
//!   (`CartesianRef::sagittal.heading`), h = (cos ψ, sin ψ, 0) and n = (−sin ψ, cos ψ, 0), the
//!   roll of the torso frame's z axis z_t is atan2(−z_t·n, z_t·ẑ), driven to 0 (torso upright
//!   in the lateral plane of the heading frame). The authors' stack drives the torso roll
//!   relative to the waist instead; ours is what the paper states ("keeping the torso
//!   perpendicular to the ground") and does not depend on the waist's own error.
//!   With `IkConfig::yaw_momentum` a second row holds the centroidal yaw momentum L_z = A_L,z·v (the z row of the centroidal momentum
//!   matrix, [`wpg_model::MomentumJacobian`]) at I_zz ω_waist, that of the robot turning rigidly
//!   with the waist reference (I_zz its yaw inertia about the CoM, ω_waist =
//!   `SagittalState::waist_yaw_rate`): the swinging legs' yaw momentum is taken up by the free
//!   joints (the arms swing against the legs, as people's do) instead of by a yaw moment on
//!   the stance foot, which its friction must supply and which makes the stance foot slip in
//!   physics. The row is scaled by 1 / I_zz(home) to be an angle like the torso roll's. Not in
//!   the paper.
//! - **Level 4**: every joint towards the posture target (`RobotConfig::home` unless set).
//!
//! Mimic joints ([`wpg_model::Mimic`]) are no DoF of the solve: the model's Jacobians carry
//! their motion in their masters' columns, their box is \[0, 0\] and their posture row is zero,
//! and after every integration they are set from their masters (the masters' limits already
//! keep them within theirs). Continuous joints have an infinite position range: their box is
//! the velocity limit alone.
//!
//! Gains λ are per tick: at the start of a tick each task's target is moved the fraction λ of
//! its error (λ = 1: the whole error in this tick); the passes of the tick then all aim at that
//! target, so λ does not depend on the number of passes. The constraints of the tick are the
//! joint position limits and |q̇| ≤ q̇_max, i.e. |q_end − q_start| ≤ q̇_max·dt; the floating
//! base is free.
//!
//! Passes: each of the `IkConfig::iterations` passes re-linearises at the current iterate and
//! solves the whole stack for the tick's displacement Δ from the start configuration (a
//! Gauss-Newton step on the tick's problem, so a higher level always has the whole joint box
//! of the tick, whatever the lower levels took in an earlier pass). A lower level moves in the
//! nullspace of the higher ones' linearisation only, so a large lower-level step disturbs the
//! feet at second order; when the feet end more than 1e-7 m/rad away from what the last pass
//! predicted, up to `iterations` correction passes move them back with a small step that holds
//! every other level. The status is `Ok` when levels 1 and 2 end within [`TASK_TOLERANCE`] of
//! the tick's targets.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, UnitQuaternion, Vector3};
use wpg_common::config::{IkConfig, IkSolver};
use wpg_common::msgs::{CartesianRef, Header, IkStatus, JointState, Pose, TaskErrors};
use wpg_model::{
    CentroidalModel, FrameId, KinematicsData, MomentumJacobian, RobotModel, integrate, log_so3,
    quat_from_xyzw, quat_to_xyzw, scale_rotation,
};

use crate::nullspace::NullspaceSolver;
use crate::qp::{ClarabelStack, QpFailure};
use crate::stack::{LEVEL_NAMES, Stack, dot};

/// A level counts as met when, after the tick, its task is within this distance of the
/// tick's target \[m or rad\].
pub const TASK_TOLERANCE: f64 = 1e-6;

/// A joint within this distance of a position bound is reported at the limit \[rad or m\].
pub const LIMIT_TOLERANCE: f64 = 1e-7;

/// How far a given posture's mimic joint may be from its mimic value; the IK then sets it
/// exactly \[rad or m\].
pub const MIMIC_TOLERANCE: f64 = 1e-9;

/// Extra passes run while levels 1-2 end further than this from what the last pass's
/// linearisation predicted \[m or rad\].
const CORRECTION_TOLERANCE: f64 = 1e-7;

/// A pass that changes Δ by less than this ends the full passes early \[m or rad\].
const CONVERGED_STEP: f64 = 1e-12;

/// Tick period used only to set up the QP solvers' structures \[s\].
const SETUP_DT: f64 = 0.01;

/// A problem setting up the IK.
#[derive(Debug, thiserror::Error)]
pub enum IkError {
    #[error("IK config: {0}")]
    Config(String),
    #[error("{solver} set-up failed: {message}")]
    SolverSetup { solver: &'static str, message: String },
    #[error("solver `osqp` is not built in: build wpg-wbik with the `osqp` feature")]
    OsqpNotBuilt,
    #[error("the posture has {got} entries, the model {expected} joints")]
    PostureLength { expected: usize, got: usize },
    #[error("the posture puts `{joint}` at {value} outside its limits [{lower}, {upper}]")]
    PostureOutsideLimits { joint: String, value: f64, lower: f64, upper: f64 },
    #[error("the base pose to resume from is not finite with a unit quaternion: {0:?}")]
    BadBasePose(Pose),
    #[error(
        "the posture puts mimic joint `{joint}` at {value}, not at its mimic value {expected} \
         (from `{master}`)"
    )]
    PostureBreaksMimic { joint: String, master: String, value: f64, expected: f64 },
}

/// The outcome of one tick: what the service publishes as a `JointState`, plus workings.
#[derive(Clone, Debug, PartialEq)]
pub struct IkResult {
    /// Floating-base pose in world.
    pub base: Pose,
    /// Joint positions in the order of [`RobotModel::joint_names`] \[rad or m\].
    pub q: Vec<f64>,
    /// (q_end − q_start)/dt of this tick \[rad/s or m/s\].
    pub q_vel: Vec<f64>,
    /// Task errors after the update, against the reference.
    pub errors: TaskErrors,
    /// Indices of joints within [`LIMIT_TOLERANCE`] of a position limit.
    pub at_position_limit: Vec<u16>,
    /// Indices of joints moving at their velocity limit.
    pub at_velocity_limit: Vec<u16>,
    pub status: IkStatus,
    /// Linearise-and-solve passes run this tick: `IkConfig::iterations` (fewer once converged),
    /// plus at most as many again while levels 1-2 miss their linearised prediction.
    pub passes: u32,
    /// Solver iterations over the passes: active-set steps (nullspace) or QP iterations.
    pub solver_iterations: u32,
    /// Largest move back into the joint box after a solve \[rad or m\]: rounding (≈1e-16) for
    /// the nullspace solver, the QP solver's constraint tolerance for the others.
    pub bound_projection: f64,
    /// Wall time of the tick's solve.
    pub solve_time: Duration,
}

impl IkResult {
    /// Write this result into the `JointState` message `out`, stamped with `header`, reusing
    /// `out`'s buffers (allocation-free once they have grown).
    pub fn write_joint_state(&self, header: &Header, out: &mut JointState) {
        out.header.clone_from(header);
        out.base = self.base;
        out.q.clone_from(&self.q);
        out.q_vel.clone_from(&self.q_vel);
        out.errors = self.errors;
        out.at_position_limit.clone_from(&self.at_position_limit);
        out.at_velocity_limit.clone_from(&self.at_velocity_limit);
        match (&mut out.status, &self.status) {
            (IkStatus::Degraded { reason: o }, IkStatus::Degraded { reason: r })
            | (IkStatus::Holding { reason: o }, IkStatus::Holding { reason: r }) => o.clone_from(r),
            (o, r) => o.clone_from(r),
        }
        out.solver_iterations = self.solver_iterations;
        out.solve_time_us = self.solve_time.as_secs_f64() * 1e6;
    }

    /// The `JointState` message of this result, stamped with `header`.
    pub fn to_joint_state(&self, header: Header) -> JointState {
        JointState {
            header,
            base: self.base,
            q: self.q.clone(),
            q_vel: self.q_vel.clone(),
            errors: self.errors,
            at_position_limit: self.at_position_limit.clone(),
            at_velocity_limit: self.at_velocity_limit.clone(),
            status: self.status.clone(),
            solver_iterations: self.solver_iterations,
            solve_time_us: self.solve_time.as_secs_f64() * 1e6,
        }
    }
}

enum Backend {
    Nullspace(Box<NullspaceSolver>),
    Clarabel(Box<ClarabelStack>),
    #[cfg(feature = "osqp")]
    Osqp(Box<crate::qp::OsqpStack>),
}

impl Backend {
    /// Solve the stack for Δ; on failure Δ holds the solution of the levels above the failed
    /// one.
    fn solve(&mut self, stack: &Stack, delta: &mut [f64]) -> Result<u32, QpFailure> {
        match self {
            Backend::Nullspace(s) => Ok(s.solve(stack, delta)),
            Backend::Clarabel(s) => s.solve(stack, delta).map(|o| o.iterations),
            #[cfg(feature = "osqp")]
            Backend::Osqp(s) => s.solve(stack, delta).map(|o| o.iterations),
        }
    }
}

/// Targets of levels 1 and 2.
#[derive(Clone, Copy, Debug)]
struct HigherTargets {
    t_world_lsole: Isometry3<f64>,
    t_world_rsole: Isometry3<f64>,
    com: Vector3<f64>,
    waist: UnitQuaternion<f64>,
}

/// This tick's targets: the reference blended by the gains from where the robot was at the
/// start of the tick.
#[derive(Clone, Debug)]
struct Targets {
    higher: HigherTargets,
    torso_roll: f64,
    heading: f64,
    posture: Vec<f64>,
}

/// The reference, parsed and checked.
struct Reference {
    t_world_lsole: Isometry3<f64>,
    t_world_rsole: Isometry3<f64>,
    com: Vector3<f64>,
    waist: UnitQuaternion<f64>,
    heading: f64,
    /// Waist yaw rate \[rad/s\].
    waist_yaw_rate: f64,
}

/// The level-3 yaw-momentum task's model and workspace (module doc).
struct YawMomentum {
    centroidal: CentroidalModel,
    jacobian: MomentumJacobian,
    /// A_L at the current iterate (3 × nv) \[kg·m² per unit of v\].
    a: Matrix3xX<f64>,
    /// Row scale: the yaw inertia about the CoM at home \[kg·m²\].
    inertia_home: f64,
    /// This tick's target L_z \[kg·m²/s\].
    target: f64,
}

/// Whole-body IK state: the robot's configuration, solver and buffers (the mutable "data"
/// beside the read-only [`RobotModel`]). Allocated in [`WholeBodyIk::new`]; with the nullspace
/// solver a tick allocates nothing (a `Degraded` reason longer than 256 bytes aside).
pub struct WholeBodyIk {
    config: IkConfig,
    data: KinematicsData,
    t_world_base: Isometry3<f64>,
    q: Vec<f64>,
    q_start: Vec<f64>,
    posture_target: Vec<f64>,
    targets: Targets,
    /// Levels 1-2 task values the last full pass's linearisation predicted, and whether that
    /// pass met the feet (then correction passes restore them).
    predicted: HigherTargets,
    feet_met: bool,
    /// Configuration at the start of the tick: Δ is measured from it.
    t_world_base_start: Isometry3<f64>,
    stack: Stack,
    j6: Matrix6xX<f64>,
    j3: Matrix3xX<f64>,
    /// The tick's displacement Δ from the start configuration (this pass's solution), its
    /// value before this pass, and their difference.
    delta: Vec<f64>,
    delta_prev: Vec<f64>,
    step: Vec<f64>,
    backend: Backend,
    result: IkResult,
    spare_reason: String,
    momentum: Option<YawMomentum>,
    /// Per joint: a mimic joint (no DoF of the solve).
    is_mimic: Vec<bool>,
}

impl WholeBodyIk {
    /// Start at the home posture with the base placed as in [`RobotModel::gait_geometry`].
    /// A `JointState` buffer for [`IkResult::write_joint_state`]: this model's joint count, the
    /// robot's name, room for every joint at a limit.
    pub fn empty_joint_state(&self, robot: &str, dt: f64) -> JointState {
        let n = self.q.len();
        JointState {
            header: Header::new(robot, 0, dt, 0),
            base: wpg_common::msgs::Pose::default(),
            q: Vec::with_capacity(n),
            q_vel: Vec::with_capacity(n),
            errors: Default::default(),
            at_position_limit: Vec::with_capacity(n),
            at_velocity_limit: Vec::with_capacity(n),
            status: IkStatus::Ok,
            solver_iterations: 0,
            solve_time_us: 0.0,
        }
    }

    pub fn new(model: &RobotModel, config: &IkConfig) -> Result<WholeBodyIk, IkError> {
        check_config(config)?;
        let (nq, nv) = (model.nq(), model.nv());
        let q = model.home().to_vec();
        let t_world_base = model.t_world_base_home();
        let mut data = KinematicsData::new(model);
        data.update(model, &t_world_base, &q);
        let f = model.task_frames();
        let higher = HigherTargets {
            t_world_lsole: data.t_world_frame(model, f.left_sole),
            t_world_rsole: data.t_world_frame(model, f.right_sole),
            com: data.com(),
            waist: data.t_world_frame(model, f.waist).rotation,
        };
        let targets = Targets { higher, torso_roll: 0.0, heading: 0.0, posture: q.clone() };
        let momentum = match config.yaw_momentum {
            false => None,
            true => {
                let centroidal = model.centroidal().clone();
                let mut jacobian = MomentumJacobian::new(model);
                let mut a = Matrix3xX::zeros(nv);
                jacobian.compute(model, &centroidal, &data, &mut a);
                let inertia_home = jacobian.yaw_inertia(&data);
                Some(YawMomentum { centroidal, jacobian, a, inertia_home, target: 0.0 })
            }
        };
        let mut stack = Stack::new(nq, 1 + usize::from(momentum.is_some()));
        stack.drop_posture_rows(model.mimics().iter().map(|m| m.joint));
        let mut is_mimic = vec![false; nq];
        for m in model.mimics() {
            is_mimic[m.joint] = true;
        }
        let mut ik = WholeBodyIk {
            config: config.clone(),
            data,
            t_world_base,
            q_start: q.clone(),
            posture_target: q.clone(),
            targets,
            predicted: higher,
            feet_met: false,
            t_world_base_start: t_world_base,
            j6: Matrix6xX::zeros(nv),
            j3: Matrix3xX::zeros(nv),
            delta: vec![0.0; nv],
            delta_prev: vec![0.0; nv],
            step: vec![0.0; nv],
            backend: Backend::Nullspace(Box::new(NullspaceSolver::new(&stack, config.damping))),
            result: IkResult {
                base: pose_of(&t_world_base),
                q: q.clone(),
                q_vel: vec![0.0; nq],
                errors: TaskErrors::default(),
                at_position_limit: Vec::with_capacity(nq),
                at_velocity_limit: Vec::with_capacity(nq),
                status: IkStatus::Ok,
                passes: 0,
                solver_iterations: 0,
                bound_projection: 0.0,
                solve_time: Duration::ZERO,
            },
            spare_reason: String::with_capacity(256),
            momentum,
            is_mimic,
            q,
            stack,
        };
        ik.targets.torso_roll = ik.torso_roll(model, 0.0).0;
        ik.build_stack(model, SETUP_DT, false);
        ik.backend = match config.solver {
            IkSolver::Nullspace => {
                Backend::Nullspace(Box::new(NullspaceSolver::new(&ik.stack, config.damping)))
            }
            IkSolver::Clarabel => Backend::Clarabel(Box::new(
                ClarabelStack::new(&ik.stack, config.damping)
                    .map_err(|message| IkError::SolverSetup { solver: "clarabel", message })?,
            )),
            #[cfg(feature = "osqp")]
            IkSolver::Osqp => Backend::Osqp(Box::new(
                crate::qp::OsqpStack::new(&ik.stack, config.damping)
                    .map_err(|message| IkError::SolverSetup { solver: "osqp", message })?,
            )),
            #[cfg(not(feature = "osqp"))]
            IkSolver::Osqp => return Err(IkError::OsqpNotBuilt),
        };
        ik.update_limit_flags(model, SETUP_DT);
        Ok(ik)
    }

    /// The last result (also returned by [`WholeBodyIk::solve`]).
    pub fn result(&self) -> &IkResult {
        &self.result
    }

    /// Current joint positions \[rad or m\].
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Current floating-base pose in world.
    pub fn t_world_base(&self) -> &Isometry3<f64> {
        &self.t_world_base
    }

    /// Kinematics at the current configuration.
    pub fn kinematics(&self) -> &KinematicsData {
        &self.data
    }

    /// Resume from a published state (a restarted service picks up its last `JointState`):
    /// joint positions `q` within the limits and the base pose. The quaternion is taken as
    /// published, without renormalising, so the next tick is bit-identical to an
    /// uninterrupted run. Refused input leaves the state unchanged.
    pub fn set_state(&mut self, model: &RobotModel, q: &[f64], base: &Pose) -> Result<(), IkError> {
        self.check_joint_vector(model, q)?;
        let [x, y, z, w] = base.orientation;
        let quat = nalgebra::Quaternion::new(w, x, y, z);
        let finite = base.position.iter().chain(base.orientation.iter()).all(|v| v.is_finite());
        if !(finite && (quat.norm() - 1.0).abs() <= 1e-9) {
            return Err(IkError::BadBasePose(*base));
        }
        self.t_world_base = Isometry3::from_parts(
            nalgebra::Translation3::new(base.position[0], base.position[1], base.position[2]),
            UnitQuaternion::new_unchecked(quat),
        );
        self.q.copy_from_slice(q);
        model.apply_mimic(&mut self.q);
        self.data.update(model, &self.t_world_base, &self.q);
        self.result.base = *base;
        self.result.q.copy_from_slice(&self.q);
        Ok(())
    }

    /// A joint vector of the model's length, finite, within the position limits, and with its
    /// mimic joints within [`MIMIC_TOLERANCE`] of their mimic values.
    fn check_joint_vector(&self, model: &RobotModel, q: &[f64]) -> Result<(), IkError> {
        if q.len() != model.nq() {
            return Err(IkError::PostureLength { expected: model.nq(), got: q.len() });
        }
        for (j, &value) in q.iter().enumerate() {
            let (lower, upper) = (model.position_lower()[j], model.position_upper()[j]);
            if !(value.is_finite() && lower <= value && value <= upper) {
                let joint = model.joint_names()[j].clone();
                return Err(IkError::PostureOutsideLimits { joint, value, lower, upper });
            }
        }
        for m in model.mimics() {
            let (value, expected) = (q[m.joint], m.tag_multiplier * q[m.tag_master] + m.tag_offset);
            if (value - expected).abs() > MIMIC_TOLERANCE {
                return Err(IkError::PostureBreaksMimic {
                    joint: model.joint_names()[m.joint].clone(),
                    master: model.joint_names()[m.tag_master].clone(),
                    value,
                    expected,
                });
            }
        }
        Ok(())
    }

    /// Set the level-4 posture target (default: `RobotConfig::home`).
    pub fn set_posture_target(&mut self, model: &RobotModel, q: &[f64]) -> Result<(), IkError> {
        self.check_joint_vector(model, q)?;
        self.posture_target.copy_from_slice(q);
        Ok(())
    }

    /// One tick: move the robot towards `reference` over `dt` \[s\] (eq. 14), within the joint
    /// position limits and the joint velocity limits × dt. Invalid input (a non-finite value,
    /// a non-unit quaternion, dt ≤ 0) holds the posture and answers `IkStatus::Holding`.
    ///
    /// Panics if `model` is not the model this IK was made for (joint count differs).
    pub fn solve(&mut self, model: &RobotModel, reference: &CartesianRef, dt: f64) -> &IkResult {
        assert_eq!(model.nq(), self.q.len(), "WholeBodyIk used with another model");
        let start = Instant::now();
        let reference = match parse_reference(reference, dt) {
            Ok(r) => r,
            Err(what) => {
                self.hold(what);
                self.result.solve_time = start.elapsed();
                return &self.result;
            }
        };
        self.q_start.copy_from_slice(&self.q);
        self.data.update(model, &self.t_world_base, &self.q);
        self.set_targets(model, &reference);

        let mut failure = None;
        let mut iterations = 0;
        let mut projection: f64 = 0.0;
        let full = self.config.iterations;
        self.t_world_base_start = self.t_world_base;
        self.delta.fill(0.0);
        self.delta_prev.fill(0.0);
        let mut pass = 0;
        // `full` Gauss-Newton passes on the tick's displacement Δ, then up to `full` correction
        // passes while the feet, which the last full pass met to first order, are off by more
        // than CORRECTION_TOLERANCE: a second-order effect of a large step of the lower levels,
        // largest when many joints saturate. A correction pass moves the feet back and holds
        // every other level where it is (levels 2-4 aim at zero change), so its step is small
        // and does not disturb level 2 to first order. (Restoring level 2 as well was tried:
        // its linear prediction is too coarse near saturation and singularities, and chasing
        // it moved the feet again.)
        while pass < 2 * full {
            if pass > 0 {
                self.data.update(model, &self.t_world_base, &self.q);
            }
            if pass >= full
                && !(self.feet_met
                    && self.level_residuals(model, &self.predicted)[0] > CORRECTION_TOLERANCE)
            {
                break;
            }
            let correcting = pass >= full;
            self.build_stack(model, dt, correcting);
            // A failed level leaves Δ at the solution of the levels above it; the next pass
            // tries again, and the status reports the last pass's failure.
            failure = match self.backend.solve(&self.stack, &mut self.delta) {
                Ok(it) => {
                    iterations += it;
                    None
                }
                Err(f) => Some(f),
            };
            if correcting {
                // The correction was solved for the step from Δ_prev.
                for (d, p) in self.delta.iter_mut().zip(&self.delta_prev) {
                    *d += p;
                }
            }
            if !self.delta.iter().all(|d| d.is_finite()) {
                self.delta.copy_from_slice(&self.delta_prev);
                failure = Some(QpFailure { level: 0, status: "non-finite step".into() });
            }
            if pass < full {
                self.predicted = self.predict_higher(model);
                self.feet_met = self.stack.linear_residual(0, &self.delta) <= TASK_TOLERANCE;
            }
            self.t_world_base = self.t_world_base_start;
            self.q.copy_from_slice(&self.q_start);
            integrate(&mut self.t_world_base, &mut self.q, &self.delta);
            projection = projection.max(self.project_to_limits(model, dt));
            let change = self
                .delta
                .iter()
                .zip(&self.delta_prev)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            self.delta_prev.copy_from_slice(&self.delta);
            pass += 1;
            if change < CONVERGED_STEP && pass < full {
                // Converged: no further full pass needed; check levels 1-2 once.
                pass = full;
            }
        }
        let passes = pass;
        self.data.update(model, &self.t_world_base, &self.q);

        self.result.base = pose_of(&self.t_world_base);
        self.result.q.copy_from_slice(&self.q);
        for j in 0..self.q.len() {
            let v = (self.q[j] - self.q_start[j]) / dt;
            // Rounding of (q_start + q̇_max·dt − q_start)/dt only: q is inside the bound.
            let vmax = model.velocity_limit()[j];
            self.result.q_vel[j] = v.clamp(-vmax, vmax);
        }
        self.result.errors = self.task_errors(model, &reference);
        self.result.passes = passes;
        self.result.solver_iterations = iterations;
        self.result.bound_projection = projection;
        self.update_limit_flags(model, dt);
        self.update_status(model, failure);
        self.result.solve_time = start.elapsed();
        &self.result
    }

    fn hold(&mut self, what: &str) {
        let mut reason = self.take_reason();
        reason.push_str("reference rejected: ");
        reason.push_str(what);
        self.result.status = IkStatus::Holding { reason };
        self.result.q_vel.fill(0.0);
        self.result.at_velocity_limit.clear();
        self.result.passes = 0;
        self.result.solver_iterations = 0;
        self.result.bound_projection = 0.0;
    }

    /// A cleared String for a status reason, reusing the buffer of the last one.
    fn take_reason(&mut self) -> String {
        let mut s = match std::mem::replace(&mut self.result.status, IkStatus::Ok) {
            IkStatus::Degraded { reason } | IkStatus::Holding { reason } => reason,
            IkStatus::Ok => std::mem::take(&mut self.spare_reason),
        };
        s.clear();
        s
    }

    fn set_targets(&mut self, model: &RobotModel, reference: &Reference) {
        let c = &self.config;
        let f = model.task_frames();
        let blend = |t: Isometry3<f64>, r: &Isometry3<f64>, gain: f64| {
            let p = t.translation.vector + gain * (r.translation.vector - t.translation.vector);
            let rot = scale_rotation(&(r.rotation * t.rotation.inverse()), gain) * t.rotation;
            Isometry3::from_parts(p.into(), rot)
        };
        let t_l = self.data.t_world_frame(model, f.left_sole);
        let t_r = self.data.t_world_frame(model, f.right_sole);
        let com = self.data.com();
        let r_waist = self.data.t_world_frame(model, f.waist).rotation;
        self.targets.higher = HigherTargets {
            t_world_lsole: blend(t_l, &reference.t_world_lsole, c.gain_feet),
            t_world_rsole: blend(t_r, &reference.t_world_rsole, c.gain_feet),
            com: com + c.gain_com * (reference.com - com),
            waist: scale_rotation(&(reference.waist * r_waist.inverse()), c.gain_waist) * r_waist,
        };
        self.targets.heading = reference.heading;
        if let Some(m) = &mut self.momentum {
            m.jacobian.compute(model, &m.centroidal, &self.data, &mut m.a);
            m.target = m.jacobian.yaw_inertia(&self.data) * reference.waist_yaw_rate;
        }
        let (roll, _) = self.torso_roll(model, reference.heading);
        self.targets.torso_roll = (1.0 - c.gain_torso) * roll;
        for j in 0..self.q.len() {
            self.targets.posture[j] =
                self.q[j] + c.gain_posture * (self.posture_target[j] - self.q[j]);
        }
    }

    /// Torso roll about the heading direction ψ \[rad\] and its gradient with respect to the
    /// torso's world angular velocity (see the module doc).
    fn torso_roll(&self, model: &RobotModel, heading: f64) -> (f64, Vector3<f64>) {
        let r = self.data.t_world_frame(model, model.task_frames().torso).rotation;
        let z_t = r * Vector3::z();
        let n = Vector3::new(-heading.sin(), heading.cos(), 0.0);
        let (a, b) = (-z_t.dot(&n), z_t.z);
        let norm2 = a * a + b * b;
        if norm2 < 1e-12 {
            // Torso axis along the heading: roll undefined, no task.
            return (0.0, Vector3::zeros());
        }
        let grad = (-b * z_t.cross(&n) - a * z_t.cross(&Vector3::z())) / norm2;
        (a.atan2(b), grad)
    }

    /// Linearise the four levels at the current configuration and set the tick's box. In a
    /// correction pass the feet aim at `self.predicted`, every other level at staying put.
    fn build_stack(&mut self, model: &RobotModel, dt: f64, correcting: bool) {
        let nv = model.nv();
        let f = model.task_frames();
        let t = if correcting { self.predicted } else { self.targets.higher };
        let feet = [(f.left_sole, t.t_world_lsole), (f.right_sole, t.t_world_rsole)];
        for (side, (frame, target)) in feet.iter().enumerate() {
            self.data.frame_jacobian(model, *frame, &mut self.j6);
            let t = self.data.t_world_frame(model, *frame);
            let e_lin = target.translation.vector - t.translation.vector;
            let e_ang = log_so3(&(target.rotation * t.rotation.inverse()));
            let level = &mut self.stack.levels[0];
            for k in 0..6 {
                let i = 6 * side + k;
                copy_row(&self.j6, k, &mut level.at[i * nv..(i + 1) * nv]);
                level.b[i] = if k < 3 { e_lin[k] } else { e_ang[k - 3] };
            }
        }

        self.data.com_jacobian(model, &mut self.j3);
        self.data.frame_jacobian(model, f.waist, &mut self.j6);
        let e_com = t.com - self.data.com();
        let r_waist = self.data.t_world_frame(model, f.waist).rotation;
        let e_waist = log_so3(&(t.waist * r_waist.inverse()));
        let level = &mut self.stack.levels[1];
        for k in 0..3 {
            for c in 0..nv {
                level.at[k * nv + c] = self.j3[(k, c)];
            }
            level.b[k] = if correcting { 0.0 } else { e_com[k] };
            copy_row(&self.j6, 3 + k, &mut level.at[(3 + k) * nv..(4 + k) * nv]);
            level.b[3 + k] = if correcting { 0.0 } else { e_waist[k] };
        }

        let (roll, grad) = self.torso_roll(model, self.targets.heading);
        self.data.frame_jacobian(model, f.torso, &mut self.j6);
        let level = &mut self.stack.levels[2];
        for c in 0..nv {
            level.at[c] = (0..3).map(|k| grad[k] * self.j6[(3 + k, c)]).sum();
        }
        level.b[0] = if correcting { 0.0 } else { self.targets.torso_roll - roll };
        if let Some(m) = &mut self.momentum {
            // L_z·dt = A_z·Δ over the tick: the row A_z / I_home, aiming at target·dt / I_home.
            // (The generic A·Δ_prev added below turns "target − current" into "target".)
            m.jacobian.compute(model, &m.centroidal, &self.data, &mut m.a);
            let row = &mut level.at[nv..2 * nv];
            for (c, r) in row.iter_mut().enumerate() {
                *r = m.a[(2, c)] / m.inertia_home;
            }
            level.b[1] = if correcting {
                0.0
            } else {
                m.target * dt / m.inertia_home - dot(row, &self.delta_prev)
            };
        }

        let level = &mut self.stack.levels[3];
        for j in 0..self.q.len() {
            level.b[j] = if correcting || self.is_mimic[j] {
                0.0
            } else {
                self.targets.posture[j] - self.q[j]
            };
        }

        // A full pass solves for the tick's displacement Δ from the start configuration,
        // linearised at the current iterate Δ_prev: A·(Δ − Δ_prev) = b, i.e. A·Δ = b + A·Δ_prev.
        // Each full pass thus re-solves the whole tick, and a higher level always has the
        // tick's whole joint box at its disposal, whatever lower levels took in earlier passes.
        // A correction pass solves for the small step δ = Δ − Δ_prev instead, from Δ_prev, so
        // that the joints the lower levels moved stay where they are.
        if !correcting {
            for level in &mut self.stack.levels {
                for i in 0..level.m {
                    level.b[i] += dot(&level.at[i * nv..(i + 1) * nv], &self.delta_prev);
                }
            }
        }
        let (lower, upper, vmax) =
            (model.position_lower(), model.position_upper(), model.velocity_limit());
        for j in 0..self.q.len() {
            if self.is_mimic[j] {
                // No DoF: set from its master after integration.
                self.stack.lo[6 + j] = 0.0;
                self.stack.hi[6 + j] = 0.0;
                continue;
            }
            let offset = if correcting { self.delta_prev[6 + j] } else { 0.0 };
            let lo = (lower[j] - self.q_start[j]).max(-vmax[j] * dt) - offset;
            let hi = (upper[j] - self.q_start[j]).min(vmax[j] * dt) - offset;
            // The current iterate is inside the box: 0 is feasible, whatever rounding did.
            self.stack.lo[6 + j] = lo.min(0.0);
            self.stack.hi[6 + j] = hi.max(0.0);
        }
    }

    /// Keep q inside \[max(q_min, q_start − q̇_max·dt), min(q_max, q_start + q̇_max·dt)\] after
    /// integration (±∞ bounds of continuous joints leave the velocity box), then set the mimic
    /// joints from their masters; returns the largest correction (rounding or solver
    /// tolerance) of the independent joints.
    fn project_to_limits(&mut self, model: &RobotModel, dt: f64) -> f64 {
        let (lower, upper, vmax) =
            (model.position_lower(), model.position_upper(), model.velocity_limit());
        let mut worst: f64 = 0.0;
        for j in 0..self.q.len() {
            if self.is_mimic[j] {
                continue;
            }
            let lo = lower[j].max(self.q_start[j] - vmax[j] * dt);
            let hi = upper[j].min(self.q_start[j] + vmax[j] * dt);
            let v = self.q[j].clamp(lo, hi);
            worst = worst.max((v - self.q[j]).abs());
            self.q[j] = v;
        }
        model.apply_mimic(&mut self.q);
        worst
    }

    fn task_errors(&self, model: &RobotModel, reference: &Reference) -> TaskErrors {
        let f = model.task_frames();
        let pose_error = |frame: FrameId, r: &Isometry3<f64>| {
            let t = self.data.t_world_frame(model, frame);
            (
                (r.translation.vector - t.translation.vector).norm(),
                log_so3(&(r.rotation * t.rotation.inverse())).norm(),
            )
        };
        let (pl, ol) = pose_error(f.left_sole, &reference.t_world_lsole);
        let (pr, or) = pose_error(f.right_sole, &reference.t_world_rsole);
        let r_waist = self.data.t_world_frame(model, f.waist).rotation;
        let posture = self
            .q
            .iter()
            .zip(&self.posture_target)
            .zip(&self.is_mimic)
            .filter(|(_, mimic)| !**mimic)
            .map(|((q, t), _)| (t - q) * (t - q))
            .sum::<f64>()
            .sqrt();
        TaskErrors {
            feet_position: pl.max(pr),
            feet_orientation: ol.max(or),
            com: (reference.com - self.data.com()).norm(),
            waist: log_so3(&(reference.waist * r_waist.inverse())).norm(),
            torso: self.torso_roll(model, reference.heading).0.abs(),
            posture,
        }
    }

    /// Distance of levels 1 and 2 from `targets` \[m or rad\].
    fn level_residuals(&self, model: &RobotModel, targets: &HigherTargets) -> [f64; 2] {
        let f = model.task_frames();
        let foot = |frame: FrameId, target: &Isometry3<f64>| {
            let t = self.data.t_world_frame(model, frame);
            let p = (target.translation.vector - t.translation.vector).norm();
            p.max(log_so3(&(target.rotation * t.rotation.inverse())).norm())
        };
        let feet = foot(f.left_sole, &targets.t_world_lsole)
            .max(foot(f.right_sole, &targets.t_world_rsole));
        let r_waist = self.data.t_world_frame(model, f.waist).rotation;
        let com = (targets.com - self.data.com()).norm();
        [feet, com.max(log_so3(&(targets.waist * r_waist.inverse())).norm())]
    }

    /// Levels 1-2 task values after this pass's step Δ − Δ_prev as the linearisation
    /// predicts them (x + A·step; orientations exp(A_ω·step)·R), before integration.
    fn predict_higher(&mut self, model: &RobotModel) -> HigherTargets {
        let (nv, f) = (model.nv(), model.task_frames());
        for ((s, d), p) in self.step.iter_mut().zip(&self.delta).zip(&self.delta_prev) {
            *s = d - p;
        }
        let moved = |level: usize, row0: usize| {
            let l = &self.stack.levels[level];
            Vector3::from_fn(|k, _| dot(l.row(row0 + k, nv), &self.step))
        };
        let foot = |frame: FrameId, row0: usize| {
            let t = self.data.t_world_frame(model, frame);
            let p = t.translation.vector + moved(0, row0);
            Isometry3::from_parts(
                p.into(),
                UnitQuaternion::from_scaled_axis(moved(0, row0 + 3)) * t.rotation,
            )
        };
        let r_waist = self.data.t_world_frame(model, f.waist).rotation;
        HigherTargets {
            t_world_lsole: foot(f.left_sole, 0),
            t_world_rsole: foot(f.right_sole, 6),
            com: self.data.com() + moved(1, 0),
            waist: UnitQuaternion::from_scaled_axis(moved(1, 3)) * r_waist,
        }
    }

    fn update_limit_flags(&mut self, model: &RobotModel, dt: f64) {
        let (lower, upper, vmax) =
            (model.position_lower(), model.position_upper(), model.velocity_limit());
        self.result.at_position_limit.clear();
        self.result.at_velocity_limit.clear();
        for j in 0..self.q.len() {
            let q = self.q[j];
            if q - lower[j] <= LIMIT_TOLERANCE || upper[j] - q <= LIMIT_TOLERANCE {
                self.result.at_position_limit.push(j as u16);
            }
            if self.result.q_vel[j].abs() * dt >= vmax[j] * dt - LIMIT_TOLERANCE {
                self.result.at_velocity_limit.push(j as u16);
            }
        }
    }

    /// Ok when levels 1 and 2 reached this tick's targets (levels 3 and 4 are best effort in
    /// the nullspace by design and never degrade the status); else Degraded, naming the level.
    fn update_status(&mut self, model: &RobotModel, failure: Option<QpFailure>) {
        let residuals = self.level_residuals(model, &self.targets.higher);
        let missed = residuals.iter().position(|&r| r.is_nan() || r > TASK_TOLERANCE);
        if failure.is_none() && missed.is_none() {
            if let IkStatus::Degraded { reason } | IkStatus::Holding { reason } =
                std::mem::replace(&mut self.result.status, IkStatus::Ok)
            {
                self.spare_reason = reason;
            }
            return;
        }
        let mut reason = self.take_reason();
        if let Some(f) = &failure {
            let _ = write!(reason, "{}: solver failed ({}); ", LEVEL_NAMES[f.level], f.status);
        }
        if let Some(level) = missed {
            let _ = write!(
                reason,
                "{} is {:.2e} m/rad from this tick's target",
                LEVEL_NAMES[level], residuals[level]
            );
        }
        let names = model.joint_names();
        push_joints(&mut reason, "position", &self.result.at_position_limit, names);
        push_joints(&mut reason, "velocity", &self.result.at_velocity_limit, names);
        self.result.status = IkStatus::Degraded { reason };
    }
}

/// How many joints at a limit a `Degraded` reason names (then how many more there are).
const NAMED_AT_LIMIT: usize = 4;

/// Append "; at a `kind` limit: " and the names of `joints` (indices into `names`) to
/// `reason`, the first [`NAMED_AT_LIMIT`] of them and how many more; nothing if none.
fn push_joints(reason: &mut String, kind: &str, joints: &[u16], names: &[String]) {
    if joints.is_empty() {
        return;
    }
    let _ = write!(reason, "; at a {kind} limit:");
    for &j in joints.iter().take(NAMED_AT_LIMIT) {
        reason.push(' ');
        reason.push_str(&names[usize::from(j)]);
    }
    if joints.len() > NAMED_AT_LIMIT {
        let _ = write!(reason, " and {} more", joints.len() - NAMED_AT_LIMIT);
    }
}

fn check_config(c: &IkConfig) -> Result<(), IkError> {
    for (name, v) in [
        ("gain_feet", c.gain_feet),
        ("gain_com", c.gain_com),
        ("gain_waist", c.gain_waist),
        ("gain_torso", c.gain_torso),
        ("gain_posture", c.gain_posture),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(IkError::Config(format!("{name} = {v} is outside [0, 1]")));
        }
    }
    if !(c.damping.is_finite() && c.damping >= 0.0) {
        return Err(IkError::Config(format!("damping = {} is not a finite value ≥ 0", c.damping)));
    }
    if c.iterations == 0 {
        return Err(IkError::Config("iterations must be at least 1".into()));
    }
    Ok(())
}

fn copy_row(j: &Matrix6xX<f64>, row: usize, out: &mut [f64]) {
    for (c, o) in out.iter_mut().enumerate() {
        *o = j[(row, c)];
    }
}

fn pose_of(t: &Isometry3<f64>) -> Pose {
    Pose { position: t.translation.vector.into(), orientation: quat_to_xyzw(&t.rotation) }
}

/// The reference as transforms, or what is wrong with it.
fn parse_reference(r: &CartesianRef, dt: f64) -> Result<Reference, &'static str> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err("dt is not a positive finite tick period");
    }
    let pose = |p: &Pose| {
        let rot = quat_from_xyzw(&p.orientation)?;
        p.position
            .iter()
            .all(|v| v.is_finite())
            .then(|| Isometry3::from_parts(Vector3::from(p.position).into(), rot))
    };
    let Some(t_world_lsole) = pose(&r.t_world_lsole) else {
        return Err("t_world_lsole is not finite with a unit quaternion");
    };
    let Some(t_world_rsole) = pose(&r.t_world_rsole) else {
        return Err("t_world_rsole is not finite with a unit quaternion");
    };
    if !r.com.iter().all(|v| v.is_finite()) {
        return Err("com is not finite");
    }
    let Some(waist) = quat_from_xyzw(&r.waist_orientation) else {
        return Err("waist_orientation is not a unit quaternion");
    };
    if !r.sagittal.heading.is_finite() {
        return Err("sagittal.heading is not finite");
    }
    if !r.sagittal.waist_yaw_rate.is_finite() {
        return Err("sagittal.waist_yaw_rate is not finite");
    }
    Ok(Reference {
        t_world_lsole,
        t_world_rsole,
        com: r.com.into(),
        waist,
        heading: r.sagittal.heading,
        waist_yaw_rate: r.sagittal.waist_yaw_rate,
    })
}
