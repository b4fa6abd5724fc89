//! Planning one step at its lift-off: footstep generation (sec. 6.1), steering (sec. 7,
//! eq. 15-16), smooth speed changes (eq. 19) and the capture-point check (eq. 20).

use nalgebra::Vector2;
use wpg_common::config::{GaitParams, LateralParams, MultibodyConfig};
use wpg_common::geometry::{left_normal, rotate, tangent};
use wpg_common::msgs::{FootPose, Side};
use wpg_common::robot::GaitGeometry;

use crate::limits::{capture_point, eq19_max_accel, lipm_omega, steer_geometric_limit};
use crate::multibody::{features_at, zmp_error};
use crate::template::{alpha_max_of_stride, alpha_of_offset, stride_of_alpha_max};
use crate::trajectory::{CubicHermite2, HeadingBlend, SwingTrajectory};

/// The gait's fixed knowledge: parameters, robot geometry and derived constants (read-only).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct GaitModel {
    pub params: GaitParams,
    pub geometry: GaitGeometry,
    /// g \[m/s²\] (the lateral configuration's value: one source of truth).
    pub gravity: f64,
    /// h: ankle → CoM height of the virtual leg (eq. 3-5, 15) \[m\].
    pub h_sag: f64,
    /// h_com: sole → CoM height (eq. 17-20) \[m\].
    pub h_com: f64,
    /// Sagittal CoM acceleration limit: `accel_fraction` × eq. 19 \[m/s²\].
    pub accel_limit: f64,
    /// Smallest feet distance: the configured minimum, raised so the soles keep
    /// `sole_gap` between their edges \[m\].
    pub feet_distance_min: f64,
    /// LIPM ω = √(g / h_com) \[1/s\].
    pub omega: f64,
    /// N, the preview horizon of the ZMP preview controller \[ticks\]: how far ahead the ZMP
    /// plan must reach.
    pub preview_ticks: u32,
    /// The robot's swing-leg ZMP model (`crate::multibody`); `None`: no compensation.
    pub multibody: Option<MultibodyConfig>,
}

impl GaitModel {
    /// The gait of `geometry` with `params`; gravity and the preview horizon come from the
    /// preview controller's parameters (one source of truth). No multibody compensation
    /// (see [`Self::with_multibody`]).
    pub fn new(params: GaitParams, geometry: GaitGeometry, lateral: &LateralParams) -> Self {
        let gravity = lateral.gravity;
        let preview_ticks = lateral.horizon;
        let h_com = geometry.h_com();
        let h_sag = geometry.h_sag();
        let accel_limit =
            params.accel_fraction * eq19_max_accel(gravity, geometry.sole_length, h_com);
        let feet_distance_min = params.feet_distance_min.max(geometry.sole_width + params.sole_gap);
        let omega = lipm_omega(gravity, h_com);
        GaitModel {
            params,
            geometry,
            gravity,
            h_sag,
            h_com,
            accel_limit,
            feet_distance_min,
            omega,
            preview_ticks,
            multibody: None,
        }
    }

    /// The same gait compensating the swing leg's whole-body ZMP error with `multibody`.
    pub fn with_multibody(self, multibody: Option<MultibodyConfig>) -> Self {
        GaitModel { multibody, ..self }
    }

    /// Step duration D \[s\].
    pub fn step_duration(&self) -> f64 {
        self.params.step_duration()
    }

    /// CoM speed of steady straight walking with stride `stride` \[m\]: the CoM advances half a
    /// stride per step, v = stride / (2D) \[m/s\].
    pub fn speed_of_stride(&self, stride: f64) -> f64 {
        0.5 * stride / self.step_duration()
    }

    /// α_sag^max of steady walking with stride `stride` \[rad\].
    pub fn alpha_max_of_stride(&self, stride: f64) -> f64 {
        alpha_max_of_stride(stride, self.h_sag)
    }

    /// Stride of steady walking at α_sag^max `alpha_max` \[m\].
    pub fn stride_of_alpha_max(&self, alpha_max: f64) -> f64 {
        stride_of_alpha_max(alpha_max, self.h_sag)
    }

    /// Largest change of the CoM speed over one step, a_lim·D \[m/s\].
    pub fn speed_change_per_step(&self) -> f64 {
        self.accel_limit * self.step_duration()
    }

    /// Ankle of foot `side` at sole pose `sole`, world xy \[m\].
    pub fn ankle_xy(&self, side: Side, sole: &FootPose) -> Vector2<f64> {
        let a = match side {
            Side::Left => self.geometry.l_ankle_in_sole,
            Side::Right => self.geometry.r_ankle_in_sole,
        };
        Vector2::new(sole.x, sole.y) + rotate(Vector2::new(a[0], a[1]), sole.yaw)
    }
}

/// What kind of step is planned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StepKind {
    /// First step from rest (Starting).
    First,
    /// A walking step: stride, heading and feet distance follow the commands.
    Walk,
    /// Stopping, but too fast to close in one step: slow down by a_lim·D.
    Decelerate,
    /// The closing step: the swing foot lands beside the stance foot, the CoM comes to rest.
    Closing,
}

/// Why a steering request was reduced at planning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SteerLimit {
    /// atan(step / d) towards the swing side (sec. 7).
    Geometric,
}

/// What the planner needs at a lift-off.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlanInput {
    pub kind: StepKind,
    /// The foot that stays on the ground during the step.
    pub stance: Side,
    /// Current sole poses, \[left, right\].
    pub feet: [FootPose; 2],
    /// Sagittal CoM point and its velocity at lift-off \[m, m/s\].
    pub com: Vector2<f64>,
    pub com_vel: Vector2<f64>,
    /// Heading at lift-off \[rad\].
    pub heading: f64,
    /// Commanded steady CoM speed \[m/s\].
    pub speed_target: f64,
    /// Feet distance d for this step \[m\].
    pub feet_distance: f64,
    /// Requested heading change φ \[rad\] (already within the per-step limit).
    pub steer: f64,
}

/// One planned step: everything needed to answer "where at tick j".
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepPlan {
    pub kind: StepKind,
    pub stance: Side,
    pub stance_pose: FootPose,
    /// Stance ankle, world xy \[m\]: the virtual leg's foot.
    pub stance_ankle: Vector2<f64>,
    pub swing: SwingTrajectory,
    /// The template's CoM point over the step (sec. 3): its tilt over the stance ankle is
    /// α_sag, its progress along the stance sole the sagittal ZMP reference.
    pub com: CubicHermite2,
    pub heading: HeadingBlend,
    /// α_sag at the start of the step, the previous impact (the sensed tilt, eq. 15-16, in
    /// the step's final heading) \[rad\].
    pub alpha_min: f64,
    /// α_sag at lift-off, the end of the double support \[rad\].
    pub alpha_lift: f64,
    /// α_sag at the impact \[rad\].
    pub alpha_max: f64,
    /// Duration \[ticks\].
    pub ticks: u32,
    /// Double support at the start of the step \[ticks\]: the swing foot lifts off after it.
    pub ds_ticks: u32,
    pub feet_distance: f64,
    /// Requested and applied heading change \[rad\].
    pub steer_requested: f64,
    pub steer: f64,
    pub steer_limit: Option<SteerLimit>,
    /// Sagittal CoM speed at the impact \[m/s\].
    pub speed_end: f64,
    /// The end speed was reduced by the eq. 20 capture-point check.
    pub capture_limited: bool,
    /// Largest sagittal (along the heading) CoM acceleration of the step \[m/s²\].
    pub peak_sagittal_accel: f64,
}

impl StepPlan {
    /// The swing foot.
    pub fn swing_side(&self) -> Side {
        self.stance.other()
    }

    /// Heading at the impact \[rad\].
    pub fn heading_end(&self) -> f64 {
        self.heading.psi0 + self.heading.phi
    }

    /// Time of tick `tick` of the step since its start \[s\] (tick 0 is the previous impact).
    fn time_of(&self, tick: u32) -> f64 {
        self.com.duration * f64::from(tick) / f64::from(self.ticks)
    }

    /// Swing phase τ ∈ \[0, 1\] at tick `tick` of the step (0 through the double support): the
    /// virtual constraint, τ = (α − α_lift)/(α_max − α_lift) with α the template's tilt over
    /// the stance ankle (h_sag \[m\]: ankle → CoM height); by time over the single support when
    /// α does not move.
    pub fn swing_tau(&self, tick: u32, h_sag: f64) -> f64 {
        if tick <= self.ds_ticks {
            return 0.0;
        }
        if tick >= self.ticks {
            return 1.0;
        }
        let span = self.alpha_max - self.alpha_lift;
        if span.abs() > 1e-9 {
            ((self.alpha_at(tick, h_sag) - self.alpha_lift) / span).clamp(0.0, 1.0)
        } else {
            f64::from(tick - self.ds_ticks) / f64::from(self.ticks - self.ds_ticks)
        }
    }

    /// α_sag at tick `tick` of the step \[rad\] (h_sag \[m\]).
    pub fn alpha_at(&self, tick: u32, h_sag: f64) -> f64 {
        let c = self.com.at(self.time_of(tick)).p;
        alpha_of_offset((c - self.stance_ankle).dot(&tangent(self.heading_end())), h_sag)
    }

    /// The swing foot's pose at tick `tick` of the step (h_sag \[m\]).
    pub fn swing_at(&self, tick: u32, h_sag: f64) -> FootPose {
        self.swing.at(self.swing_tau(tick, h_sag))
    }

    /// The whole-body ZMP error (`crate::multibody`) the swing leg causes at tick `tick` of
    /// the step, world xy \[m\]; zero in double support. `dt` the tick period \[s\].
    pub fn swing_zmp_error(&self, tick: u32, model: &GaitModel) -> [f64; 2] {
        let Some(w) = &model.multibody else { return [0.0; 2] };
        if tick <= self.ds_ticks {
            return [0.0; 2];
        }
        let h = model.h_sag;
        let at = |k: u32| self.swing_at(k.min(self.ticks), h);
        let com = self.com.at(self.time_of(tick)).p;
        let yaw = self.stance_pose.yaw;
        let phi = features_at(
            &at(tick - 1),
            &at(tick),
            &at(tick + 1),
            com,
            yaw,
            model.params.dt,
            self.swing_side(),
        );
        rotate(zmp_error(w, &phi), yaw).into()
    }

    /// ZMP reference at tick `tick` of the step, world xy \[m\]: on the stance sole's centre
    /// line (the lateral plane's reference, sec. 5), at the template CoM's progress along the
    /// sole (the compass walker's ZMP, which at constant speed is its CoM), held `margin` \[m\]
    /// inside the heel and toe. `sole_length` l \[m\].
    pub fn zmp_ref_at(&self, tick: u32, sole_length: f64, margin: f64) -> [f64; 2] {
        let sole = Vector2::new(self.stance_pose.x, self.stance_pose.y);
        let axis = tangent(self.stance_pose.yaw);
        let half = (0.5 * sole_length - margin).max(0.0);
        let along = (self.com.at(self.time_of(tick)).p - sole).dot(&axis).clamp(-half, half);
        (sole + axis * along).into()
    }
}

/// Samples used to find the peak acceleration of a step's CoM path.
const ACCEL_SAMPLES: usize = 16;

/// Peak of the CoM path's acceleration along the path heading over the step \[m/s²\].
fn peak_sagittal_accel(com: &CubicHermite2, heading: &HeadingBlend) -> f64 {
    (0..=ACCEL_SAMPLES)
        .map(|i| {
            let t = com.duration * i as f64 / ACCEL_SAMPLES as f64;
            com.at(t).a.dot(&tangent(heading.at(t).0)).abs()
        })
        .fold(0.0, f64::max)
}

/// Plan one step (sec. 6.1, 7). Pure: the same input gives the same plan.
pub fn plan_step(model: &GaitModel, input: &PlanInput) -> StepPlan {
    let p = &model.params;
    let duration = model.step_duration();
    let sigma = input.stance.sign();
    let d = input.feet_distance;
    let stance_pose = input.feet[side_index(input.stance)];
    let swing_pose = input.feet[side_index(input.stance.other())];
    let stance_xy = Vector2::new(stance_pose.x, stance_pose.y);
    let psi = input.heading;
    let t0 = tangent(psi);
    let n0 = left_normal(psi);

    // The template's CoM point runs on the path, d/2 beside the stance sole: put it there
    // at lift-off (its lateral position carries no dynamics: the preview controller's CoM
    // is the reference, and the template only lends α_sag and the sagittal ZMP progress).
    let delta = (stance_xy - input.com).dot(&n0) - sigma * 0.5 * d;
    let com0 = input.com + n0 * delta;

    let stance_ankle = model.ankle_xy(input.stance, &stance_pose);
    let v0 = input.com_vel.dot(&t0).max(0.0);
    let dv = model.speed_change_per_step();
    let target = input.speed_target.max(0.0);
    let mut v1 = match input.kind {
        StepKind::First => target.min(dv),
        StepKind::Walk => target.clamp((v0 - dv).max(0.0), v0 + dv),
        StepKind::Decelerate => (v0 - dv).max(0.0),
        StepKind::Closing => 0.0,
    };

    // Straight plan: constant acceleration (v1 − v0)/D; the CoM advances (v0 + v1)·D/2. The
    // swing foot lands half the next step's advance ahead of the CoM's impact position, so the
    // CoM passes over the new stance ankle at mid-step (α_min = −α_max in steady walking).
    let x_start = (com0 - stance_ankle).dot(&t0);
    let foot_ahead = |v1: f64| -> (f64, f64) {
        let x_end = x_start + 0.5 * (v0 + v1) * duration;
        let x_goal = match input.kind {
            StepKind::Closing => 2.0 * x_end,
            _ => x_end + 0.5 * v1 * duration,
        };
        (x_end, x_goal)
    };

    // Eq. 20: at the planned touchdown the sagittal capture point must lie on the landing
    // sole, x_cp = x + ẋ/ω ≤ l/2 ahead of it — otherwise the robot could not stop on that
    // foot. Checked when the speed changes; the end speed is reduced towards v0 if needed.
    let capture_ok = |v1: f64| {
        let (x_end, x_goal) = foot_ahead(v1);
        capture_point(x_end - x_goal, v1, model.omega) <= 0.5 * model.geometry.sole_length
    };
    let mut capture_limited = false;
    if v1 != v0 && !capture_ok(v1) {
        capture_limited = true;
        let (mut ok, mut bad) = (v0.min(v1), v1.max(v0));
        for _ in 0..40 {
            let mid = 0.5 * (ok + bad);
            if capture_ok(mid) { ok = mid } else { bad = mid }
        }
        v1 = ok;
    }
    let (_, x_goal) = foot_ahead(v1);

    let swing_of = |goal_xy: Vector2<f64>, yaw: f64| SwingTrajectory {
        start: swing_pose,
        goal: FootPose { x: goal_xy.x, y: goal_xy.y, z: stance_pose.z, yaw },
        clearance: p.clearance,
    };

    let mut steer = if input.kind == StepKind::Walk { input.steer } else { 0.0 };
    let mut steer_limit = None;
    // Towards the swing side the rotated goal would fall behind the stance foot beyond
    // atan(step / d).
    if steer * input.stance.other().sign() > 0.0 {
        let limit = steer_geometric_limit(x_goal, d);
        if steer.abs() > limit {
            steer = steer.signum() * limit;
            steer_limit = Some(SteerLimit::Geometric);
        }
    }

    let (com, heading, swing) = if steer == 0.0 {
        // Constant acceleration along the heading.
        let goal_xy = stance_xy + t0 * x_goal - n0 * (sigma * d);
        let com = CubicHermite2 {
            p0: com0,
            v0: t0 * v0,
            p1: com0 + t0 * (0.5 * (v0 + v1) * duration),
            v1: t0 * v1,
            duration,
        };
        (com, HeadingBlend { psi0: psi, phi: 0.0, duration }, swing_of(goal_xy, psi))
    } else {
        // Steering step (sec. 7): the straight swing goal rotated by φ about the stance foot
        // (d kept), the template CoM goal midway between the stance foot and that goal, the
        // path heading blended from ψ to ψ + φ, the CoM leaving along ψ and arriving along
        // ψ + φ at the planned speeds, so the next step starts as a steady one. (How the CoM
        // really turns is the preview controller's: it keeps the ZMP on the soles.)
        let psi1 = psi + steer;
        let goal_xy = stance_xy + rotate(Vector2::new(x_goal, -sigma * d), psi1);
        let com_goal = 0.5 * (stance_xy + goal_xy);
        let com =
            CubicHermite2 { p0: com0, v0: t0 * v0, p1: com_goal, v1: tangent(psi1) * v1, duration };
        (com, HeadingBlend { psi0: psi, phi: steer, duration }, swing_of(goal_xy, psi1))
    };

    let alpha_heading = heading.psi0 + heading.phi;
    let alpha = |x: Vector2<f64>| {
        alpha_of_offset((x - stance_ankle).dot(&tangent(alpha_heading)), model.h_sag)
    };
    let ds_ticks = p.ds_ticks;
    let lift_off = duration * f64::from(ds_ticks) / f64::from(p.step_ticks);
    let peak = peak_sagittal_accel(&com, &heading);
    StepPlan {
        kind: input.kind,
        stance: input.stance,
        stance_pose,
        stance_ankle,
        swing,
        alpha_min: alpha(com.p0),
        alpha_lift: alpha(com.at(lift_off).p),
        alpha_max: alpha(com.p1),
        com,
        heading,
        ticks: p.step_ticks,
        ds_ticks,
        feet_distance: d,
        steer_requested: input.steer,
        steer,
        steer_limit,
        speed_end: v1,
        capture_limited,
        peak_sagittal_accel: peak,
    }
}

/// Index of `side` in `[left, right]` arrays.
pub fn side_index(side: Side) -> usize {
    match side {
        Side::Left => 0,
        Side::Right => 1,
    }
}
