//! Every message exchanged between the services, one type per Zenoh topic.
//!
//! Conventions (all messages):
//! - world frame: x forward, y left, z up, origin on the ground midway between the soles at
//!   start-up; angles in radians, positive counter-clockwise about z (a positive heading
//!   change is a left turn);
//! - lengths in metres, times in seconds, velocities in m/s, accelerations in m/s²;
//! - quaternions are `[x, y, z, w]` (Hamilton, unit norm);
//! - every per-tick message starts with a [`Header`] so a consumer can detect a lost, stale
//!   or reordered tick.
//!
//! The byte layout of every type is the bincode 1.x fixed-width little-endian layout described
//! in `common/wire.md`; [`crate::wire`] adds a 4-byte prefix (schema version, type id).

use serde::{Deserialize, Serialize};

/// Stamp carried by every per-tick message. Its `clone_from` reuses the robot name's buffer
/// (the per-tick path copies headers without allocating).
#[derive(Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Header {
    /// Robot name: the `{robot}` segment of every key expression.
    pub robot: String,
    /// Generator tick number, 0 at start-up, +1 per tick.
    pub tick: u64,
    /// Generator time t = tick · dt \[s\]: computed from the integer tick, never accumulated.
    pub t: f64,
    /// Wall-clock time the tick was issued by its clock \[ns since the UNIX epoch\], carried
    /// unchanged down the chain so each hop can measure its latency; 0 in offline runs.
    pub origin_ns: u64,
}

impl Clone for Header {
    fn clone(&self) -> Self {
        Header { robot: self.robot.clone(), tick: self.tick, t: self.t, origin_ns: self.origin_ns }
    }

    fn clone_from(&mut self, source: &Self) {
        self.robot.clone_from(&source.robot);
        self.tick = source.tick;
        self.t = source.t;
        self.origin_ns = source.origin_ns;
    }
}

impl Header {
    /// The stamp of tick `tick` of `robot` at period `dt` \[s\], issued at `origin_ns`.
    pub fn new(robot: &str, tick: u64, dt: f64, origin_ns: u64) -> Self {
        Self { robot: robot.to_owned(), tick, t: tick as f64 * dt, origin_ns }
    }
}

/// The walking state machine (docs/design.md §3): Idle → Starting → Walking → Stopping →
/// LastStep → Idle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum WalkState {
    /// Standing on both feet, the CoM at rest midway between them.
    Idle,
    /// Weight shift onto the stance foot, then the first (half-stride) step from rest.
    Starting,
    /// Steady stepping; stride, heading and feet distance follow the commands.
    Walking,
    /// A stop was accepted: the current step ends, then the walk decelerates (eq. 19).
    Stopping,
    /// The closing step that brings the feet side by side, the CoM coming to rest.
    LastStep,
}

impl WalkState {
    /// The state's name as written in `trajectory.csv`.
    pub fn name(self) -> &'static str {
        match self {
            WalkState::Idle => "Idle",
            WalkState::Starting => "Starting",
            WalkState::Walking => "Walking",
            WalkState::Stopping => "Stopping",
            WalkState::LastStep => "LastStep",
        }
    }
}

/// A foot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// The other foot.
    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }

    /// +1 for the left foot, −1 for the right: the sign of its lateral offset from the path.
    pub fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }

    /// `L` or `R`.
    pub fn letter(self) -> char {
        match self {
            Side::Left => 'L',
            Side::Right => 'R',
        }
    }
}

/// Which feet carry the robot. Every step begins with a short double support (both feet on
/// the ground while the ZMP moves from the old stance sole to the new one), then single
/// support while the other foot swings; the robot also stands on both feet while Idle and
/// during the weight shift before the first step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum Support {
    Double,
    Single(Side),
}

impl Support {
    /// `L`, `R` or `-` as written in `trajectory.csv`.
    pub fn letter(self) -> char {
        match self {
            Support::Double => '-',
            Support::Single(side) => side.letter(),
        }
    }
}

/// Pose of a sole frame on flat ground: position \[m\] and yaw \[rad\] (roll = pitch = 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct FootPose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

/// A rigid transform: translation \[m\] and unit quaternion `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl Default for Pose {
    /// The identity.
    fn default() -> Self {
        Pose { position: [0.0; 3], orientation: [0.0, 0.0, 0.0, 1.0] }
    }
}

/// What the sagittal plane (footstep service) decided for one tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct SagittalState {
    pub state: WalkState,
    /// Number of the step in progress, 1 for the first; 0 before the first step.
    pub step: u32,
    pub support: Support,
    /// Phase variable α_sag: tilt of the virtual leg, stance ankle → CoM (eq. 15) \[rad\].
    pub alpha_sag: f64,
    /// α_sag at the start of the current step (the sensed tilt, §6.1) \[rad\].
    pub alpha_sag_min: f64,
    /// α_sag at the planned impact ending the current step \[rad\].
    pub alpha_sag_max: f64,
    /// Ticks elapsed in the current support phase, 1 ..= `phase_ticks` (0 while idle).
    pub phase_tick: u32,
    /// Length of the current support phase \[ticks\].
    pub phase_ticks: u32,
    /// Heading ψ of the path frame (x axis along the direction of walking) \[rad\].
    pub heading: f64,
    /// dψ/dt \[rad/s\].
    pub heading_rate: f64,
    /// Yaw of the waist reference \[rad\]: the heading, with each steering step's turn spread
    /// over that step and the next, so that the upper body's yaw acceleration (which the
    /// stance foot's friction must react) stays low; it ends on the heading.
    pub waist_yaw: f64,
    /// Its rate \[rad/s\].
    pub waist_yaw_rate: f64,
    /// CoM of the sagittal template (the compass walker, sec. 3): on the path midway between
    /// the feet, moving at the commanded speed; α_sag is its tilt over the stance ankle, and
    /// its progress along the stance sole is the sagittal part of the ZMP reference. World
    /// xy \[m\]. The CoM of the reference is the preview controller's, which equals this one
    /// along the path in steady straight walking.
    pub com_sag: [f64; 2],
    /// Its velocity, world xy \[m/s\].
    pub com_sag_vel: [f64; 2],
    /// Its acceleration, world xy \[m/s²\]; its component along the heading obeys eq. 19.
    pub com_sag_acc: [f64; 2],
    /// CoM height above the world ground plane, held constant (docs/design.md §3) \[m\].
    pub com_z: f64,
    pub lfoot: FootPose,
    pub rfoot: FootPose,
    /// Commanded stride \[m\] and feet distance \[m\] (what the next steps aim for).
    pub stride_cmd: f64,
    pub feet_distance_cmd: f64,
}

impl Default for SagittalState {
    /// Standing: Idle, double support, everything at zero.
    fn default() -> Self {
        let foot = FootPose { x: 0.0, y: 0.0, z: 0.0, yaw: 0.0 };
        SagittalState {
            state: WalkState::Idle,
            step: 0,
            support: Support::Double,
            alpha_sag: 0.0,
            alpha_sag_min: 0.0,
            alpha_sag_max: 0.0,
            phase_tick: 0,
            phase_ticks: 0,
            heading: 0.0,
            heading_rate: 0.0,
            waist_yaw: 0.0,
            waist_yaw_rate: 0.0,
            com_sag: [0.0; 2],
            com_sag_vel: [0.0; 2],
            com_sag_acc: [0.0; 2],
            com_z: 0.0,
            lfoot: foot,
            rfoot: foot,
            stride_cmd: 0.0,
            feet_distance_cmd: 0.0,
        }
    }
}

/// One piece of the ZMP reference: it moves linearly, in the world's ground plane, from
/// `start` to `end` over `ticks` samples — sample j ∈ \[0, ticks) is
/// `start + (end − start)·(j + 1)/ticks`, so the last one is `end` and `start` is where the
/// piece begins (the previous piece's end, when they join). A constant piece has
/// `start == end`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ZmpSegment {
    /// ZMP reference where the piece begins, world xy \[m\].
    pub start: [f64; 2],
    /// ZMP reference of its last sample, world xy \[m\].
    pub end: [f64; 2],
    /// Duration \[ticks\], ≥ 1.
    pub ticks: u32,
}

impl ZmpSegment {
    /// A piece holding `p` \[m\] for `ticks` samples.
    pub fn hold(p: [f64; 2], ticks: u32) -> Self {
        ZmpSegment { start: p, end: p, ticks }
    }

    /// Sample `j` ∈ \[0, ticks) of the piece \[m\].
    pub fn sample(&self, j: u32) -> [f64; 2] {
        let s = f64::from(j + 1) / f64::from(self.ticks);
        [
            self.start[0] + (self.end[0] - self.start[0]) * s,
            self.start[1] + (self.end[1] - self.start[1]) * s,
        ]
    }

    /// The same piece without its first `skip` samples (`skip` < `ticks`).
    pub fn skip(&self, skip: u32) -> Self {
        let s = f64::from(skip) / f64::from(self.ticks);
        ZmpSegment {
            start: [
                self.start[0] + (self.end[0] - self.start[0]) * s,
                self.start[1] + (self.end[1] - self.start[1]) * s,
            ],
            end: self.end,
            ticks: self.ticks - skip,
        }
    }
}

/// The ZMP reference ahead (sec. 5, extended to both horizontal axes): the footholds the
/// sagittal plane has planned and predicted, as consecutive pieces starting at the first tick
/// of the current support phase. Beyond its last piece the reference holds that piece's end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ZmpPlan {
    pub segments: Vec<ZmpSegment>,
    /// The whole-body ZMP error the planned swing-leg motion will cause (whole-body ZMP minus
    /// the cart-table ZMP of the same CoM motion), predicted from the robot's multibody model,
    /// as pieces from the same first tick, 0 beyond; empty when the robot has no such model.
    /// The preview controller's second stage cancels it.
    pub compensation: Vec<ZmpSegment>,
    /// Where the pieces put the feet: the landing of every step they cover, in order, the
    /// current step's first (its planned swing goal), then the predicted ones; empty while
    /// standing. World frame \[m, rad\].
    pub footholds: Vec<Foothold>,
}

/// A planned landing: which foot, and the pose its sole frame will have.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Foothold {
    pub side: Side,
    pub pose: FootPose,
}

/// Footstep → sync, once per tick (`keys::gait_state`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct GaitState {
    pub header: Header,
    pub sagittal: SagittalState,
    pub zmp_plan: ZmpPlan,
    /// Incremented whenever the footstep plan changes (impact, accepted command).
    pub plan_version: u64,
}

/// A piecewise-linear preview window: `Y_ref` of eq. 12 on both world axes, sample 0
/// aligned with this tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct PreviewWindow {
    /// Consecutive pieces; their lengths sum to exactly `horizon` samples.
    pub segments: Vec<ZmpSegment>,
    /// The predicted whole-body ZMP error over the same samples (`ZmpPlan::compensation`):
    /// pieces summing to `horizon` samples, or empty (no compensation).
    pub compensation: Vec<ZmpSegment>,
    /// N, the preview horizon \[samples\].
    pub horizon: u32,
}

impl PreviewWindow {
    /// The window as N samples, world xy \[m\].
    pub fn samples(&self) -> Vec<[f64; 2]> {
        self.segments.iter().flat_map(|s| (0..s.ticks).map(|j| s.sample(j))).collect()
    }
}

/// Sync → lateral, once per tick (`keys::preview`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct LateralInput {
    pub header: Header,
    pub sagittal: SagittalState,
    /// Lateral phase α_lat ∈ (0, 1\]: progress of the support phase, driven by α_sag (sec. 5).
    pub alpha_lat: f64,
    pub window: PreviewWindow,
    pub plan_version: u64,
}

impl LateralInput {
    /// A buffer for `wpg_sync::Synchronizer::preview` to fill, with room for a window of `horizon`.
    pub fn empty(header: Header, sagittal: SagittalState, horizon: u32) -> Self {
        LateralInput {
            header,
            sagittal,
            alpha_lat: 0.0,
            window: PreviewWindow {
                segments: Vec::with_capacity(16),
                compensation: Vec::with_capacity(64),
                horizon,
            },
            plan_version: 0,
        }
    }
}

/// The cart-table (LIPM) state of the preview controller after this tick's update (eq. 8,
/// 12), on each horizontal world axis: index 0 is x, 1 is y.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct CartTableState {
    /// CoM position \[m\].
    pub com: [f64; 2],
    /// CoM velocity \[m/s\].
    pub com_vel: [f64; 2],
    /// CoM acceleration \[m/s²\].
    pub com_acc: [f64; 2],
    /// ZMP of the cart-table model, C·x (eq. 10) \[m\].
    pub zmp: [f64; 2],
    /// The reference it tracks, Y_ref\[0\] \[m\].
    pub zmp_ref: [f64; 2],
    /// Jerk input u = u_fb + u_ff (eq. 12) \[m/s³\].
    pub jerk: [f64; 2],
    /// Feedback part K_fb·x \[m/s³\].
    pub jerk_fb: [f64; 2],
    /// Preview part K_ff·Y_ref \[m/s³\].
    pub jerk_ff: [f64; 2],
}

/// The whole-body Cartesian reference of one tick (lateral → wbik, `keys::reference`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct CartesianRef {
    pub header: Header,
    pub sagittal: SagittalState,
    /// Lateral phase α_lat the preview window slid with this tick (sec. 5).
    pub alpha_lat: f64,
    /// The preview controller's cart-table state (first stage): the gait's CoM pattern and its
    /// ZMP, on the soles.
    pub cart_table: CartTableState,
    /// The second stage: the CoM offset that cancels the predicted whole-body ZMP error of the
    /// swing motion (its `zmp` tracks minus that error); zero without a multibody model.
    pub compensation: CartTableState,
    /// CoM position, world \[m\]: the pattern plus the compensation's offset.
    pub com: [f64; 3],
    /// CoM velocity, world \[m/s\].
    pub com_vel: [f64; 3],
    /// Left sole pose in world.
    pub t_world_lsole: Pose,
    /// Right sole pose in world.
    pub t_world_rsole: Pose,
    /// Waist orientation in world, quaternion `[x, y, z, w]`.
    pub waist_orientation: [f64; 4],
}

impl CartesianRef {
    /// A buffer for `wpg_lateral::compose` to fill.
    pub fn empty(header: Header, sagittal: SagittalState) -> Self {
        CartesianRef {
            header,
            sagittal,
            alpha_lat: 0.0,
            cart_table: CartTableState::default(),
            compensation: CartTableState::default(),
            com: [0.0; 3],
            com_vel: [0.0; 3],
            t_world_lsole: Pose::default(),
            t_world_rsole: Pose::default(),
            waist_orientation: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// Result of one whole-body IK tick (wbik → robot, `keys::joints`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct JointState {
    pub header: Header,
    /// Floating-base pose in world.
    pub base: Pose,
    /// Joint positions in the order of `RobotInfo::joint_names` \[rad\].
    pub q: Vec<f64>,
    /// Joint velocities of this tick's solution \[rad/s\].
    pub q_vel: Vec<f64>,
    /// Task-error norms after the update, per level (m or rad, see `TaskErrors`).
    pub errors: TaskErrors,
    /// Indices of joints at a position limit.
    pub at_position_limit: Vec<u16>,
    /// Indices of joints at their velocity limit.
    pub at_velocity_limit: Vec<u16>,
    /// How the solve went.
    pub status: IkStatus,
    /// Solver iterations this tick (active-set steps or QP iterations, over all passes).
    pub solver_iterations: u32,
    /// Wall time of the solve \[µs\] (not reproducible between runs).
    pub solve_time_us: f64,
}

/// Norms of each stack level's error after a tick: position parts in m, orientation parts in rad.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct TaskErrors {
    /// Level 1: both soles, max of position error \[m\].
    pub feet_position: f64,
    /// Level 1: both soles, max of orientation error \[rad\].
    pub feet_orientation: f64,
    /// Level 2: CoM position error \[m\].
    pub com: f64,
    /// Level 2: waist orientation error \[rad\].
    pub waist: f64,
    /// Level 3: torso roll error \[rad\].
    pub torso: f64,
    /// Level 4: posture error, Euclidean norm over the joints \[rad\].
    pub posture: f64,
}

/// Outcome of one IK tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum IkStatus {
    /// Every level solved to tolerance.
    Ok,
    /// A level could not be met exactly (limits, singularity, unreachable): the solution is
    /// the damped least-squares one and the reason names the level.
    Degraded { reason: String },
    /// No valid input this tick: the last safe posture is held.
    Holding { reason: String },
}

/// Static description of the robot behind `keys::joints` (`keys::robot_info`, latched).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct RobotInfo {
    pub robot: String,
    pub joint_names: Vec<String>,
    /// Generator tick period \[s\].
    pub dt: f64,
}

/// A teleop / script command (client → footstep, `keys::command`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Command {
    /// Robot the command is meant for; another robot's footstep service refuses it.
    pub robot: String,
    /// Client-chosen identifier echoed in the acknowledgement. The footstep service takes an
    /// id once and acknowledges later copies of the same command with the first answer, so a
    /// client re-sends the same command until it is acknowledged; another command under a
    /// taken id is refused. Ids must therefore be unique across clients, and an interactive
    /// client's unguessable ([`CommandIds`]), so that no other client can take them first.
    pub id: u64,
    pub kind: CommandKind,
}

/// The ids one client gives its commands: its tag in the high 32 bits, a counter from 1 in
/// the low 32. The offline scenario runner (`wpg sim`) uses tag 0 (ids 1, 2, …: a run is
/// reproducible). A client on a network, interactive or the scenario driver of `wpg up
/// --walk`, instead draws every id at random ([`CommandIds::interactive`]): another operator
/// who saw its earlier ids in the acknowledgements cannot predict the next one and take it
/// first.
#[derive(Clone, Debug)]
pub struct CommandIds {
    tag: u32,
    counter: u32,
}

impl CommandIds {
    pub fn new(tag: u32) -> Self {
        CommandIds { tag, counter: 0 }
    }

    /// The next id (the counter wraps after 2³² commands, skipping 0).
    pub fn next_id(&mut self) -> u64 {
        self.counter = self.counter.checked_add(1).unwrap_or(1);
        (u64::from(self.tag) << 32) | u64::from(self.counter)
    }

    /// An interactive client's id from `random`, 64 bits of a cryptographic generator: those
    /// bits, with the high half made nonzero so it never is a script's id.
    pub fn interactive(random: u64) -> u64 {
        if random >> 32 == 0 { random | 1 << 32 } else { random }
    }
}

/// What a command asks for (sec. 6.1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum CommandKind {
    Start,
    Stop,
    /// Incremental heading change φ for the next step \[rad\], positive = left turn.
    Steer {
        phi: f64,
    },
    /// Stride: same-foot travel per step in steady walking \[m\] (sets α_sag^max).
    Stride {
        stride: f64,
    },
    /// Lateral distance between the sole centres \[m\].
    FeetDistance {
        distance: f64,
    },
}

impl CommandKind {
    /// The same command as `other`, value bits and all (a NaN equals the same NaN: a client
    /// re-sending a refused NaN gets the first answer again).
    pub fn same_as(&self, other: &CommandKind) -> bool {
        use CommandKind::*;
        match (self, other) {
            (Start, Start) | (Stop, Stop) => true,
            (Steer { phi: a }, Steer { phi: b })
            | (Stride { stride: a }, Stride { stride: b })
            | (FeetDistance { distance: a }, FeetDistance { distance: b }) => {
                a.to_bits() == b.to_bits()
            }
            _ => false,
        }
    }
}

/// Footstep → client: what was done with a command (`keys::ack`), sent within one tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct CommandAck {
    /// Stamp of the tick that took the command.
    pub header: Header,
    pub id: u64,
    /// The command as received; `None` when its bytes did not decode (id is then 0).
    pub requested: Option<CommandKind>,
    pub outcome: AckOutcome,
    /// Step number the command takes effect on (the step planned at the next impact);
    /// 0 when refused.
    pub effective_step: u32,
}

/// Outcome of a command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub enum AckOutcome {
    /// Taken as requested.
    Accepted { note: String },
    /// Taken after clamping its value to `applied` (same unit as requested).
    Clamped { applied: f64, reason: String },
    /// Not taken; the walk goes on unchanged.
    Refused { reason: String },
}

/// A tick of the external clock (simulator → footstep, `keys::clock`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Tick {
    pub header: Header,
}

/// The measured state of the robot at the end of one tick's period, after the joints of that
/// tick were applied (simulator or robot driver → users and the gait, `keys::SIM_STATE`).
/// World frame; joint arrays in the order of `RobotInfo::joint_names`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct SimState {
    /// Stamp of the tick whose joints were applied.
    pub header: Header,
    /// Floating-base pose, measured.
    pub base: Pose,
    /// Base twist: linear velocity of the base origin \[m/s\], then angular velocity \[rad/s\],
    /// world axes.
    pub base_twist: [f64; 6],
    /// Joint positions \[rad\], velocities \[rad/s\] and applied torques \[N·m\].
    pub q: Vec<f64>,
    pub q_vel: Vec<f64>,
    pub torque: Vec<f64>,
    /// Whole-body CoM \[m\] and its velocity \[m/s\].
    pub com: [f64; 3],
    pub com_vel: [f64; 3],
    /// Left, then right foot.
    pub feet: [FootContact; 2],
    /// Centre of pressure of all floor contacts on the ground, world xy \[m\]; `None` when the
    /// robot is (nearly) unloaded.
    pub cop: Option<[f64; 2]>,
    /// `None` while upright; once fallen, why (sticky until the simulation is reset).
    pub fall: Option<String>,
}

/// One foot's contact with the floor, measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct FootContact {
    /// Pose of the sole frame.
    pub sole: Pose,
    /// Total force of the floor on the foot \[N\], world axes.
    pub force: [f64; 3],
    /// Total moment of the floor on the foot about the sole frame origin \[N·m\], world axes.
    pub torque: [f64; 3],
    /// The foot's centre of pressure on the ground, world xy \[m\]; `None` when it carries
    /// less than the configured share of the weight.
    pub cop: Option<[f64; 2]>,
}

/// Health of one service, published about once per second (`keys::status`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct ServiceStatus {
    pub header: Header,
    pub service: String,
    /// Measured input rate over the last report period \[Hz\].
    pub rate_hz: f64,
    pub last_tick: u64,
    /// Tick-continuity counters on this service's input since start-up.
    pub lost: u64,
    pub duplicated: u64,
    pub reordered: u64,
    /// Ticks issued later than one period after their deadline (tick sources only).
    pub late: u64,
    /// Latency from the tick's clock publication to this service's output, median and p99
    /// over the last report period \[µs\]; NaN until measured.
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    /// `None` when healthy, else why the service is degraded (e.g. a peer was lost).
    pub degraded: Option<String>,
}

/// A service's private state, published after every tick so that a restarted instance can
/// resume exactly where the previous one stopped (`keys::SNAPSHOT`). The bytes are the
/// service's own bincode encoding of its state, versioned by `format`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "json-schema", derive(schemars::JsonSchema))]
pub struct Snapshot {
    pub header: Header,
    pub service: String,
    /// Version of the encoding of `state`, owned by the service.
    pub format: u32,
    pub state: Vec<u8>,
}

/// A per-tick message: it carries the tick's [`Header`].
pub trait Stamped {
    fn header(&self) -> &Header;
}

macro_rules! stamped {
    ($($ty:ty),*) => {
        $(impl Stamped for $ty {
            fn header(&self) -> &Header {
                &self.header
            }
        })*
    };
}

stamped!(
    Tick,
    GaitState,
    LateralInput,
    CartesianRef,
    JointState,
    CommandAck,
    ServiceStatus,
    Snapshot,
    SimState
);

#[cfg(test)]
mod tests {
    use super::CommandIds;

    #[test]
    fn command_ids_carry_the_tag_high_and_count_low() {
        let mut ids = CommandIds::new(0xdead_beef);
        assert_eq!(ids.next_id(), 0xdead_beef_0000_0001);
        assert_eq!(ids.next_id(), 0xdead_beef_0000_0002);
        let mut script = CommandIds::new(0);
        assert_eq!((script.next_id(), script.next_id()), (1, 2));
        // The counter wraps to 1, never to 0, and never into the tag.
        let mut last = CommandIds { tag: 7, counter: u32::MAX - 1 };
        assert_eq!(last.next_id(), (7 << 32) | u64::from(u32::MAX));
        assert_eq!(last.next_id(), (7 << 32) | 1);
        // An interactive id is its random bits, never one of a script's (high half 0).
        assert_eq!(CommandIds::interactive(5), (1 << 32) | 5);
        assert_eq!(CommandIds::interactive(u64::MAX), u64::MAX);
        assert_eq!(CommandIds::interactive(7 << 32), 7 << 32);
    }
}
