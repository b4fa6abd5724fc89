//! Sagittal plane of the hybrid walking pattern generator (Ruscelli et al. 2021, sec. 3, 6.1,
//! 7): virtual-constraint stepping driven by the phase variable α_sag, online footstep
//! generation at every impact, steering, the walking state machine and the teleop command
//! intake. A pure library: [`FootstepStage`] is its pipeline stage, which the runtime
//! (`wpg-node`, `wpg-stages`) wires to the network.
//!
//! One [`Footstep::next_tick`] per generator tick turns the commands received during the
//! tick into acknowledgements and produces the tick's [`GaitState`]: the sagittal CoM point,
//! both feet, the heading, α_sag with its per-step bounds, and the ZMP plan (footholds ahead)
//! from which the sync service builds the lateral preview window.
//!
//! Where we differ from the paper and the authors' code (docs/design.md §3): ticks are counted with
//! integers (a 0.4 s step is exactly 40 ticks at 100 Hz); a command received during step k is
//! applied to step k+1; the feet distance is applied; start, stop, stride changes and steering
//! change the template's CoM velocity continuously within eq. 19; the heading turns smoothly over
//! the steering step instead of jumping at the impact; every step begins with a short double
//! support; and the ZMP plan is two-dimensional (world xy): on each stance sole's centre line, at
//! the template CoM's progress along the sole, so that the preview controller can run on both
//! horizontal axes and keep the ZMP on the soles in turns and speed changes too.

mod intake;
pub mod limits;
pub mod machine;
pub mod multibody;
pub mod plan;
mod stage;
pub mod template;
pub mod trajectory;

use nalgebra::Vector2;
use wpg_common::geometry::rotate;
use wpg_common::msgs::{
    AckOutcome, Command, CommandAck, CommandKind, FootPose, Foothold, GaitState, Header,
    SagittalState, Side, Support, WalkState, ZmpPlan, ZmpSegment,
};

use crate::plan::side_index;
pub use crate::plan::{GaitModel, PlanInput, SteerLimit, StepKind, StepPlan, plan_step};
pub use crate::stage::FootstepStage;
use crate::trajectory::WaistTurn;

/// A foot touching down.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landing {
    /// Number of the step that ended.
    pub step: u32,
    pub tick: u64,
    pub side: Side,
    pub pose: FootPose,
}

/// Number of the step that starts at the tick after the one `s` describes, if one does: how
/// a script (offline runner, network driver) delivers a command "at the first tick of step k"
/// from the published state alone.
pub fn step_starting_next(s: &SagittalState) -> Option<u32> {
    if s.phase_ticks == 0 || s.phase_tick < s.phase_ticks {
        return None;
    }
    match (s.state, s.support) {
        (WalkState::Idle | WalkState::LastStep, _) => None,
        (WalkState::Starting, Support::Double) => Some(1),
        _ => Some(s.step + 1),
    }
}

/// The landing a published state shows, if its tick is an impact: how a subscriber (the
/// network recorder) recovers the footsteps without a message of their own. Agrees with the
/// `landing` event of the tick.
pub fn landing_of(header_tick: u64, s: &SagittalState) -> Option<Landing> {
    match s.support {
        Support::Single(stance) if s.phase_ticks > 0 && s.phase_tick == s.phase_ticks => {
            let side = stance.other();
            let pose = match side {
                Side::Left => s.lfoot,
                Side::Right => s.rfoot,
            };
            Some(Landing { step: s.step, tick: header_tick, side, pose })
        }
        _ => None,
    }
}

/// Side effects of one tick besides the gait state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickEvents {
    /// One acknowledgement per command received this tick, in order.
    pub acks: Vec<CommandAck>,
    pub landing: Option<Landing>,
    /// The deadman stopped the walk this tick: what the stop does.
    pub released: Option<String>,
}

/// Why a footstep generator cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FootstepError {
    #[error(
        "feet distance {initial} m is below {min} m, the least that keeps the soles {gap} m apart"
    )]
    FeetTooClose { initial: f64, min: f64, gap: f64 },
    #[error("robot geometry: {0}")]
    Geometry(String),
    #[error("snapshot does not decode: {0}")]
    Snapshot(String),
    #[error("snapshot was taken with another gait model or robot; refusing to resume from it")]
    SnapshotMismatch,
    #[error("snapshot is implausible, refusing to resume from it: {0}")]
    SnapshotImplausible(String),
}

/// Version of the [`Footstep::snapshot`] encoding.
pub const SNAPSHOT_FORMAT: u32 = 5;

/// Most steps the ZMP plan looks ahead (the preview horizon is a few steps long; this only
/// bounds the loop for degenerate configurations).
const MAX_LOOKAHEAD_STEPS: usize = 64;

/// The walking state, one value: what the feet are doing and the plan they follow. The
/// published [`WalkState`] is derived from it ([`Phase::walk_state`]), so the two can never
/// disagree (no "Idle in the middle of a step").
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum Phase {
    /// Standing on both feet (Idle).
    Standing,
    /// Double-support weight shift before the first step, whose plan is already made
    /// (Starting).
    Shift { first: StepPlan, ticks: u32 },
    /// A step in progress; `stopping` once a stop was taken during it (a first or walking
    /// step then reports Stopping).
    Step { plan: StepPlan, stopping: bool },
}

impl Phase {
    fn walk_state(&self) -> WalkState {
        match self {
            Phase::Standing => WalkState::Idle,
            Phase::Shift { .. } => WalkState::Starting,
            Phase::Step { plan, stopping } => machine::walk_state(plan.kind, *stopping),
        }
    }
}

/// The sagittal-plane generator: model (read-only) and walking state (mutable).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Footstep {
    robot: String,
    model: GaitModel,
    started: bool,
    tick: u64,
    step: u32,
    phase: Phase,
    /// Ticks elapsed in the phase, 1 ..= phase length.
    phase_tick: u32,
    /// Sole poses on the ground, \[left, right\] (the swing foot's entry is its lift-off pose).
    feet: [FootPose; 2],
    /// Template CoM point and velocity at the start of the phase \[m, m/s\].
    com: Vector2<f64>,
    com_vel: Vector2<f64>,
    /// Heading at the start of the phase \[rad\].
    heading: f64,
    /// Heading changes of the two previous steps \[rad\], the last one first: the waist's turns
    /// still finishing (`trajectory::WaistTurn`).
    prev_turns: [f64; 2],
    /// ZMP reference where the current phase begins (the end of the previous one), world
    /// xy \[m\].
    zmp_start: [f64; 2],
    /// Commanded stride \[m\] and feet distance \[m\].
    stride: f64,
    feet_distance: f64,
    /// Heading change waiting for the next walking step \[rad\].
    pending_steer: f64,
    plan_version: u64,
    /// Swing phase τ of the previous tick (the swing foot never moves backwards).
    tau_prev: f64,
    /// The last commands taken, by id, with what was answered: a command sent again (a
    /// client retrying until acknowledged, a clock re-driving a tick after a restart) is
    /// taken once, and every copy gets the first answer.
    recent: std::collections::VecDeque<Taken>,
    /// The ZMP plan of the current phase and pending commands, with the `plan_version` it
    /// was made for: it changes only when the plan does (derived state, not snapshotted).
    #[serde(skip)]
    zmp_cache: Option<(u64, ZmpPlan)>,
    /// Whether an operator holds the walk (the deadman's lease; always with the deadman off).
    /// Set by the runtime every tick, so not part of the snapshot.
    #[serde(skip, default = "held_by_default")]
    held: bool,
}

fn held_by_default() -> bool {
    true
}

/// A command already taken and its answer.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Taken {
    id: u64,
    kind: CommandKind,
    outcome: AckOutcome,
    effective_step: u32,
}

/// How many commands are remembered for de-duplication: a client re-sends for at most a few
/// seconds, and the snapshot carries them every tick, so a few dozen suffice.
const RECENT_COMMANDS: usize = 64;

impl Footstep {
    /// A generator standing at the robot's home posture.
    pub fn new(robot: &str, model: GaitModel) -> Result<Self, FootstepError> {
        let p = &model.params;
        if p.feet_distance_initial < model.feet_distance_min {
            return Err(FootstepError::FeetTooClose {
                initial: p.feet_distance_initial,
                min: model.feet_distance_min,
                gap: p.sole_gap,
            });
        }
        let g = &model.geometry;
        if !(model.h_sag > 0.1 && model.h_com > model.h_sag) {
            return Err(FootstepError::Geometry(format!(
                "ankle → CoM height {:.4} m and sole → CoM height {:.4} m are not plausible",
                model.h_sag, model.h_com
            )));
        }
        Ok(Footstep {
            robot: robot.to_owned(),
            started: false,
            tick: 0,
            step: 0,
            phase: Phase::Standing,
            phase_tick: 1,
            feet: [g.home_lsole, g.home_rsole],
            com: Vector2::new(g.home_com[0], g.home_com[1]),
            com_vel: Vector2::zeros(),
            heading: 0.0,
            prev_turns: [0.0; 2],
            zmp_start: [g.home_com[0], g.home_com[1]],
            stride: p.stride_initial,
            feet_distance: p.feet_distance_initial,
            pending_steer: 0.0,
            plan_version: 0,
            tau_prev: 0.0,
            recent: std::collections::VecDeque::with_capacity(RECENT_COMMANDS),
            zmp_cache: None,
            held: true,
            model,
        })
    }

    pub fn model(&self) -> &GaitModel {
        &self.model
    }

    /// The whole walking state, for a restarted service to resume from (format
    /// [`SNAPSHOT_FORMAT`]). `out` is overwritten.
    pub fn snapshot(&self, out: &mut Vec<u8>) {
        out.clear();
        bincode::serialize_into(&mut *out, self)
            .expect("serializing plain data into a Vec cannot fail");
    }

    /// Resume from a snapshot taken by [`Self::snapshot`] with the same robot and model.
    pub fn restore(bytes: &[u8], robot: &str, model: &GaitModel) -> Result<Self, FootstepError> {
        let fs: Footstep =
            bincode::deserialize(bytes).map_err(|e| FootstepError::Snapshot(e.to_string()))?;
        let same = fs.robot == robot
            && fs.model.params == model.params
            && fs.model.geometry == model.geometry
            && fs.model.gravity == model.gravity
            && fs.model.multibody == model.multibody;
        if !same {
            return Err(FootstepError::SnapshotMismatch);
        }
        fs.check_plausible().map_err(FootstepError::SnapshotImplausible)?;
        Ok(fs)
    }

    /// Whether a decoded walking state is one this generator could have reached: commands
    /// within their limits, a finite pose, a CoM speed within one step's eq. 19 change of the
    /// fastest steady walk, a phase no longer than its own length. What a forged or corrupt
    /// snapshot violates.
    fn check_plausible(&self) -> Result<(), String> {
        let p = &self.model.params;
        let within = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo - 1e-9..=hi + 1e-9).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} {v} outside [{lo}, {hi}]"))
            }
        };
        within("stride [m]", self.stride, p.stride_min, p.stride_max)?;
        within("feet distance [m]", self.feet_distance, p.feet_distance_min, p.feet_distance_max)?;
        within("pending steer [rad]", self.pending_steer, -p.steer_max, p.steer_max)?;
        let v_max = self.model.speed_of_stride(p.stride_max) + self.model.speed_change_per_step();
        within("CoM speed [m/s]", self.com_vel.norm(), 0.0, v_max)?;
        let finite = self.com.iter().chain(self.zmp_start.iter()).all(|v| v.is_finite())
            && self.heading.is_finite()
            && self.feet.iter().all(|f| [f.x, f.y, f.z, f.yaw].iter().all(|v| v.is_finite()));
        if !finite {
            return Err("a pose that is not finite".into());
        }
        if self.phase_tick == 0 || self.phase_tick > self.phase_ticks() {
            return Err(format!(
                "phase tick {} outside 1..={} of its phase",
                self.phase_tick,
                self.phase_ticks()
            ));
        }
        Ok(())
    }

    /// The last tick produced.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Number the ticks of a generator that has not run yet after `tick`: its first
    /// [`Self::next_tick`] produces `tick + 1` (standing, as a fresh generator does). How a
    /// restarted generator whose snapshot was refused goes on after the pipeline's ticks.
    pub fn start_after(&mut self, tick: u64) {
        if !self.started {
            self.tick = tick;
            self.started = true;
        }
    }

    pub fn state(&self) -> WalkState {
        self.phase.walk_state()
    }

    /// Number of the step in progress (0 before the first).
    pub fn step(&self) -> u32 {
        self.step
    }

    /// The plan of the step in progress, if any.
    pub fn current_plan(&self) -> Option<&StepPlan> {
        match &self.phase {
            Phase::Step { plan, .. } => Some(plan),
            _ => None,
        }
    }

    /// A `GaitState` with the right robot name, to be filled by [`Self::next_tick`].
    pub fn empty_state(&self) -> GaitState {
        GaitState {
            header: Header::new(&self.robot, 0, self.model.params.dt, 0),
            sagittal: SagittalState::default(),
            zmp_plan: ZmpPlan {
                segments: Vec::with_capacity(32),
                compensation: Vec::with_capacity(64),
                footholds: Vec::with_capacity(MAX_LOOKAHEAD_STEPS),
            },
            plan_version: 0,
        }
    }

    /// Run one tick: the first call produces tick 0, each later call the next tick. Commands
    /// are taken in order before the tick's state is evaluated; each gets an acknowledgement
    /// in `events.acks`. `out` is overwritten (its allocations are reused).
    pub fn next_tick(
        &mut self,
        commands: &[Command],
        out: &mut GaitState,
        events: &mut TickEvents,
    ) {
        events.acks.clear();
        events.landing = None;
        events.released = None;
        if self.started {
            self.tick += 1;
            if !matches!(self.phase, Phase::Standing) {
                self.phase_tick += 1;
                if self.phase_tick > self.phase_ticks() {
                    events.landing = self.end_phase();
                }
            }
        } else {
            self.started = true;
        }
        if !self.held {
            events.released = self.release();
        }
        for cmd in commands {
            let ack = self.handle(cmd);
            events.acks.push(ack);
        }
        self.evaluate(out);
    }

    fn phase_ticks(&self) -> u32 {
        match &self.phase {
            Phase::Standing => 1,
            Phase::Shift { ticks, .. } => *ticks,
            Phase::Step { plan, .. } => plan.ticks,
        }
    }

    /// Inputs of the plan made at the end of the current step.
    fn plan_input_at_impact(&self, plan: &StepPlan, kind: StepKind) -> PlanInput {
        self.input_after(plan, &self.feet, kind, self.pending_steer)
    }

    /// Inputs of the plan that follows `plan`, whose step starts with the feet at
    /// `feet_before`, under the current commands and the heading change `steer` \[rad\].
    fn input_after(
        &self,
        plan: &StepPlan,
        feet_before: &[FootPose; 2],
        kind: StepKind,
        steer: f64,
    ) -> PlanInput {
        let mut feet = *feet_before;
        feet[side_index(plan.swing_side())] = plan.swing.goal;
        PlanInput {
            kind,
            stance: plan.swing_side(),
            feet,
            com: plan.com.p1,
            com_vel: plan.com.v1,
            heading: plan.heading_end(),
            speed_target: self.model.speed_of_stride(self.stride),
            feet_distance: self.feet_distance,
            steer,
        }
    }

    /// What the next step will be if no further command arrives: the plan the next impact
    /// will make. `None` when the walk ends at the next impact or no step is in progress.
    pub fn predict_next(&self) -> Option<StepPlan> {
        let (plan, kind) = match (
            &self.phase,
            machine::next_step_kind(self.state(), self.speed_end(), &self.model),
        ) {
            (Phase::Step { plan, .. }, Some(kind)) => (plan, kind),
            (Phase::Shift { first, .. }, _) => (first, StepKind::Walk),
            _ => return None,
        };
        Some(plan_step(&self.model, &self.plan_input_at_impact(plan, kind)))
    }

    /// CoM speed at the end of the current phase \[m/s\].
    fn speed_end(&self) -> f64 {
        match &self.phase {
            Phase::Step { plan, .. } => plan.speed_end,
            Phase::Shift { first, .. } => first.speed_end,
            Phase::Standing => 0.0,
        }
    }

    /// The current phase is over: impact or lift-off. Returns the landing, if a foot landed.
    fn end_phase(&mut self) -> Option<Landing> {
        self.phase_tick = 1;
        self.tau_prev = 0.0;
        self.plan_version += 1;
        let phase = std::mem::replace(&mut self.phase, Phase::Standing);
        match phase {
            Phase::Standing => None,
            Phase::Shift { first, .. } => {
                self.step = 1;
                self.zmp_start = self.standing_zmp(&self.feet, self.heading);
                self.phase = Phase::Step { plan: first, stopping: false };
                None
            }
            Phase::Step { plan, stopping } => {
                let landing = Landing {
                    step: self.step,
                    tick: self.tick - 1,
                    side: plan.swing_side(),
                    pose: plan.swing.goal,
                };
                let state = machine::walk_state(plan.kind, stopping);
                let next = machine::next_step_kind(state, plan.speed_end, &self.model);
                let input = next.map(|kind| self.plan_input_at_impact(&plan, kind));
                self.feet[side_index(plan.swing_side())] = plan.swing.goal;
                self.com = plan.com.p1;
                self.com_vel = plan.com.v1;
                self.heading = plan.heading_end();
                self.prev_turns = [plan.heading.phi, self.prev_turns[0]];
                self.zmp_start = self.zmp_ref_at(&plan, plan.ticks);
                if let Some(input) = input {
                    if input.kind == StepKind::Walk {
                        self.pending_steer = 0.0;
                    }
                    self.step += 1;
                    self.phase =
                        Phase::Step { plan: plan_step(&self.model, &input), stopping: false };
                } else {
                    self.phase = Phase::Standing;
                }
                Some(landing)
            }
        }
    }

    /// The waist's turn profile: ramps as long as the double support, at least a tenth of a
    /// step.
    fn waist_turn(&self) -> WaistTurn {
        let p = &self.model.params;
        let ramp = f64::from(p.ds_ticks.max(p.step_ticks.div_ceil(10))) * p.dt;
        WaistTurn { step: self.model.step_duration(), ramp }
    }

    /// ZMP reference standing on `feet` at heading `heading` \[rad\]: where the home posture
    /// puts the CoM over its feet, so that standing still moves nothing, world xy \[m\].
    fn standing_zmp(&self, feet: &[FootPose; 2], heading: f64) -> [f64; 2] {
        let g = &self.model.geometry;
        let home_mid = feet_midpoint(&[g.home_lsole, g.home_rsole]);
        let offset = Vector2::new(g.home_com[0], g.home_com[1]) - home_mid;
        (feet_midpoint(feet) + rotate(offset, heading)).into()
    }

    /// ZMP reference at tick `tick` of `plan` \[m\] (see [`StepPlan::zmp_ref_at`]).
    fn zmp_ref_at(&self, plan: &StepPlan, tick: u32) -> [f64; 2] {
        plan.zmp_ref_at(tick, self.model.geometry.sole_length, self.model.params.zmp_sole_margin)
    }

    /// Fill the tick's gait state.
    fn evaluate(&mut self, out: &mut GaitState) {
        let dt = self.model.params.dt;
        out.header.tick = self.tick;
        out.header.t = self.tick as f64 * dt;
        out.header.origin_ns = 0;
        out.plan_version = self.plan_version;
        let s = &mut out.sagittal;
        s.state = self.state();
        s.step = self.step;
        s.com_z = self.model.geometry.home_com[2];
        s.phase_tick = self.phase_tick;
        s.phase_ticks = self.phase_ticks();
        let [lfoot, rfoot] = self.feet;
        s.lfoot = lfoot;
        s.rfoot = rfoot;
        s.stride_cmd = self.stride;
        s.feet_distance_cmd = self.feet_distance;
        match &self.phase {
            Phase::Standing | Phase::Shift { .. } => {
                s.support = Support::Double;
                let (amin, amax) = match &self.phase {
                    Phase::Shift { first, .. } => (first.alpha_min, first.alpha_max),
                    _ => (0.0, 0.0),
                };
                s.alpha_sag = amin;
                s.alpha_sag_min = amin;
                s.alpha_sag_max = amax;
                s.heading = self.heading;
                s.heading_rate = 0.0;
                s.waist_yaw = self.heading;
                s.waist_yaw_rate = 0.0;
                s.com_sag = self.com.into();
                s.com_sag_vel = [0.0; 2];
                s.com_sag_acc = [0.0; 2];
            }
            Phase::Step { plan, .. } => {
                let t = f64::from(self.phase_tick) * dt;
                let c = plan.com.at(t);
                let (psi, psi_rate, _) = plan.heading.at(t);
                let alpha = plan.alpha_at(self.phase_tick, self.model.h_sag);
                if self.phase_tick <= plan.ds_ticks {
                    // Double support: the swing foot waits at its lift-off pose.
                    s.support = Support::Double;
                } else {
                    // The swing foot follows α_sag (the virtual constraint) over the single
                    // support, from lift-off (α_lift) to the impact (α_max); never backwards.
                    let tau = plan.swing_tau(self.phase_tick, self.model.h_sag).max(self.tau_prev);
                    self.tau_prev = tau;
                    let swing = plan.swing.at(tau);
                    match plan.swing_side() {
                        Side::Left => s.lfoot = swing,
                        Side::Right => s.rfoot = swing,
                    }
                    s.support = Support::Single(plan.stance);
                }
                s.alpha_sag = alpha;
                s.alpha_sag_min = plan.alpha_min;
                s.alpha_sag_max = plan.alpha_max;
                s.heading = psi;
                s.heading_rate = psi_rate;
                // The waist's share of the turns φ_k, φ_{k−1}, φ_{k−2} still under way:
                // ψ_waist = ψ_k + φ_k·S(t) − φ_{k−1}·(1 − S(t + D)) − φ_{k−2}·(1 − S(t + 2D)).
                let d = plan.com.duration;
                let turn = self.waist_turn();
                let (k0, k1, k2) = (turn.at(t), turn.at(t + d), turn.at(t + 2.0 * d));
                let [p1, p2] = self.prev_turns;
                s.waist_yaw = plan.heading.psi0 + plan.heading.phi * k0.0
                    - p1 * (1.0 - k1.0)
                    - p2 * (1.0 - k2.0);
                s.waist_yaw_rate = plan.heading.phi * k0.1 + p1 * k1.1 + p2 * k2.1;
                s.com_sag = c.p.into();
                s.com_sag_vel = c.v.into();
                s.com_sag_acc = c.a.into();
            }
        }
        if self.zmp_cache.as_ref().is_none_or(|(v, _)| *v != self.plan_version) {
            let mut plan = self.zmp_cache.take().map_or_else(
                || ZmpPlan {
                    segments: Vec::with_capacity(32),
                    compensation: Vec::with_capacity(64),
                    footholds: Vec::with_capacity(MAX_LOOKAHEAD_STEPS),
                },
                |(_, p)| p,
            );
            self.fill_zmp_plan(&mut plan);
            self.zmp_cache = Some((self.plan_version, plan));
        }
        if let Some((_, plan)) = &self.zmp_cache {
            // Field by field: `Vec::clone_from` reuses the buffers (the derived one would not).
            out.zmp_plan.segments.clone_from(&plan.segments);
            out.zmp_plan.compensation.clone_from(&plan.compensation);
            out.zmp_plan.footholds.clone_from(&plan.footholds);
        }
    }

    /// The ZMP reference ahead (sec. 5 on both axes) from the first tick of the current
    /// phase: the current support, then the steps the pending commands lead to, predicted
    /// with the same planner, until the preview horizon is covered or the walk ends; held
    /// beyond. Each step is a double-support ramp from the previous stance sole onto its own
    /// and a single-support ramp along it ([`StepPlan::zmp_ref_at`]); standing, the ZMP is
    /// the feet midpoint.
    fn fill_zmp_plan(&self, plan: &mut ZmpPlan) {
        plan.segments.clear();
        plan.compensation.clear();
        plan.footholds.clear();
        let mid = self.standing_zmp(&self.feet, self.heading);
        let (first, start, shift) = match &self.phase {
            Phase::Standing => {
                plan.segments.push(ZmpSegment::hold(mid, 1));
                return;
            }
            Phase::Shift { first, ticks } => (first, mid, *ticks),
            Phase::Step { plan, .. } => (plan, self.zmp_start, 0),
        };
        if shift > 0 {
            plan.segments.push(ZmpSegment::hold(mid, shift));
        }
        if shift > 0 && self.model.multibody.is_some() {
            plan.compensation.push(ZmpSegment::hold([0.0; 2], shift));
        }
        let need = self.phase_ticks() + self.model.preview_ticks;
        let mut covered = shift;
        let mut state = self.state();
        let mut steer = self.pending_steer;
        let mut feet = self.feet;
        let mut prev = start;
        let mut step = first.clone();
        for _ in 0..MAX_LOOKAHEAD_STEPS {
            let lift = self.zmp_ref_at(&step, step.ds_ticks);
            let impact = self.zmp_ref_at(&step, step.ticks);
            if step.ds_ticks > 0 {
                plan.segments.push(ZmpSegment { start: prev, end: lift, ticks: step.ds_ticks });
            }
            plan.segments.push(ZmpSegment {
                start: lift,
                end: impact,
                ticks: step.ticks - step.ds_ticks,
            });
            self.push_compensation(&step, &mut plan.compensation);
            plan.footholds.push(Foothold { side: step.swing_side(), pose: step.swing.goal });
            covered += step.ticks;
            prev = impact;
            let Some(kind) = machine::next_step_kind(state, step.speed_end, &self.model) else {
                // The walk ends with this step: the feet side by side, the ZMP between them.
                feet[side_index(step.swing_side())] = step.swing.goal;
                let standing = self.standing_zmp(&feet, step.heading_end());
                plan.segments.push(ZmpSegment::hold(standing, 1));
                return;
            };
            if covered >= need {
                return;
            }
            let input = self.input_after(&step, &feet, kind, steer);
            feet = input.feet;
            if kind == StepKind::Walk {
                steer = 0.0;
            }
            state = machine::walk_state(kind, false);
            step = plan_step(&self.model, &input);
        }
    }
}

/// Pieces of the predicted whole-body ZMP error over one single support: a polyline through
/// this many points of it.
const COMPENSATION_PIECES: u32 = 8;

impl Footstep {
    /// The predicted whole-body ZMP error of `step` (`StepPlan::swing_zmp_error`) appended
    /// to `out` as pieces: 0 through the double support, a polyline over the single support.
    /// Nothing without a multibody model.
    fn push_compensation(&self, step: &StepPlan, out: &mut Vec<ZmpSegment>) {
        if self.model.multibody.is_none() {
            return;
        }
        if step.ds_ticks > 0 {
            out.push(ZmpSegment::hold([0.0; 2], step.ds_ticks));
        }
        let ss = step.ticks - step.ds_ticks;
        let pieces = COMPENSATION_PIECES.min(ss);
        let mut start = step.swing_zmp_error(step.ds_ticks, &self.model);
        let mut at = step.ds_ticks;
        for i in 1..=pieces {
            let next = step.ds_ticks + (ss * i).div_ceil(pieces);
            let end = step.swing_zmp_error(next, &self.model);
            out.push(ZmpSegment { start, end, ticks: next - at });
            (start, at) = (end, next);
        }
    }
}

/// Midpoint of the two sole centres, world xy \[m\].
fn feet_midpoint(feet: &[FootPose; 2]) -> Vector2<f64> {
    let [l, r] = feet;
    Vector2::new(0.5 * (l.x + r.x), 0.5 * (l.y + r.y))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A walking generator's snapshot with one field set to `forge`, restored.
    fn restored_after(forge: impl Fn(&mut Footstep)) -> Result<Footstep, FootstepError> {
        let model = crate::machine::tests::model();
        let mut fs = Footstep::new("r", model.clone()).unwrap();
        let (mut out, mut ev) = (fs.empty_state(), TickEvents::default());
        let start =
            Command { robot: "r".into(), id: 1, kind: wpg_common::msgs::CommandKind::Start };
        fs.next_tick(&[start], &mut out, &mut ev);
        for _ in 0..300 {
            fs.next_tick(&[], &mut out, &mut ev);
        }
        forge(&mut fs);
        let mut bytes = Vec::new();
        fs.snapshot(&mut bytes);
        Footstep::restore(&bytes, "r", &model)
    }

    #[test]
    fn a_fresh_generator_started_after_a_tick_numbers_on_from_it_standing() {
        let model = crate::machine::tests::model();
        let dt = model.params.dt;
        let mut fs = Footstep::new("r", model).unwrap();
        fs.start_after(236);
        let (mut out, mut ev) = (fs.empty_state(), TickEvents::default());
        fs.next_tick(&[], &mut out, &mut ev);
        assert_eq!((out.header.tick, fs.tick()), (237, 237));
        assert_eq!(out.header.t, 237.0 * dt);
        assert_eq!(out.sagittal.state, WalkState::Idle);
        // Only before the first tick: a running generator keeps its numbering.
        fs.start_after(5);
        fs.next_tick(&[], &mut out, &mut ev);
        assert_eq!(out.header.tick, 238);
    }

    #[test]
    fn a_forged_snapshot_outside_the_command_limits_is_refused_with_the_field() {
        assert!(restored_after(|_| {}).is_ok(), "the real snapshot resumes");
        let refused = |forge: fn(&mut Footstep), field: &str| match restored_after(forge) {
            Err(FootstepError::SnapshotImplausible(why)) => assert!(why.contains(field), "{why}"),
            other => panic!("{field}: {:?}", other.map(|_| ())),
        };
        refused(|fs| fs.stride = 3.0, "stride");
        refused(|fs| fs.feet_distance = 0.01, "feet distance");
        refused(|fs| fs.com_vel = Vector2::new(1.5, 0.0), "CoM speed");
        refused(|fs| fs.pending_steer = f64::NAN, "pending steer");
        refused(|fs| fs.com[1] = f64::INFINITY, "not finite");
        refused(|fs| fs.phase_tick = 10_000, "phase tick");
    }
}
