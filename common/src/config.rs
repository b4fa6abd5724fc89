//! Configuration files: gait, lateral controller, robot, scenario (all TOML).
//!
//! Every shipped file under `config/` explains each key with its unit; unknown keys are
//! errors. Errors name the file, the key and the problem.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::msgs::{CommandKind, Side};

/// A configuration problem, naming the file and the key.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{}: {key}: {message}", path.display())]
pub struct ConfigError {
    pub path: PathBuf,
    /// Dotted key path, e.g. `step.duration_s`; `-` when the whole file is concerned.
    pub key: String,
    pub message: String,
}

impl ConfigError {
    pub fn new(path: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { path: path.to_owned(), key: key.into(), message: message.into() }
    }
}

fn read_table(path: &Path) -> Result<toml::Table, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new(path, "-", format!("cannot read: {e}")))?;
    text.parse::<toml::Table>().map_err(|e| ConfigError::new(path, "-", e.message().to_owned()))
}

/// Deserialize `table` (read from `path`) into `T`; an error names the offending key.
fn from_table<T: DeserializeOwned>(path: &Path, table: toml::Table) -> Result<T, ConfigError> {
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { "-".to_owned() } else { key };
        ConfigError::new(path, key, e.into_inner().message().to_owned())
    })
}

/// Read and deserialize a TOML file.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    from_table(path, read_table(path)?)
}

/// Overlay `over` onto `base`, key by key (tables merge, other values replace).
pub fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn check(
    path: &Path,
    key: &str,
    ok: bool,
    message: impl FnOnce() -> String,
) -> Result<(), ConfigError> {
    if ok { Ok(()) } else { Err(ConfigError::new(path, key, message())) }
}

fn finite_in(
    path: &Path,
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<(), ConfigError> {
    check(path, key, v.is_finite() && (lo..=hi).contains(&v), || {
        format!("{v} {unit} is outside [{lo}, {hi}] {unit}")
    })
}

/// Whole number of ticks in `seconds` at `rate_hz`, or an error if it is not one.
fn ticks_of(
    path: &Path,
    key: &str,
    seconds: f64,
    rate_hz: f64,
    min: u32,
) -> Result<u32, ConfigError> {
    let exact = seconds * rate_hz;
    let n = exact.round();
    check(path, key, (exact - n).abs() < 1e-6 && n >= f64::from(min) && n < 1e7, || {
        format!(
            "{seconds} s is not a whole number (≥ {min}) of {} s ticks: it is {exact} ticks",
            1.0 / rate_hz
        )
    })?;
    Ok(n as u32)
}

// ---------------------------------------------------------------------------------------------
// Gait

/// `config/gait.toml`: step timing, command ranges and limits of the sagittal plane.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GaitConfig {
    /// Tick rate of the generator \[Hz\]; every duration below is a whole number of ticks.
    pub tick_rate_hz: f64,
    pub step: StepConfig,
    pub stride: RangeConfig,
    pub feet_distance: RangeConfig,
    pub steering: SteeringConfig,
    pub start: StartConfig,
    pub limits: LimitsConfig,
}

#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct StepConfig {
    /// D, duration of one step, impact to impact \[s\].
    pub duration_s: f64,
    /// Double support at the start of every step, part of D: both feet on the ground while
    /// the ZMP moves to the new stance sole \[s\].
    pub double_support_s: f64,
    /// Swing-foot apex height above the ground \[m\].
    pub clearance_m: f64,
}

/// An online-commanded quantity: its value at start and its allowed range.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RangeConfig {
    pub initial_m: f64,
    pub min_m: f64,
    pub max_m: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SteeringConfig {
    /// Largest |φ| per step \[deg\] (the paper's stated 30°).
    pub max_per_step_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct StartConfig {
    /// Double-support weight shift before the first lift-off \[s\].
    pub weight_shift_s: f64,
    /// Foot that swings first.
    pub first_swing: Side,
}

#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Fraction of the eq. 19 bound g·l/(2h) used for sagittal CoM accelerations (0, 1\].
    pub accel_fraction: f64,
    /// Smallest clearance kept between the two soles' edges \[m\]: with the sole width it
    /// bounds the feet distance from below.
    pub sole_gap_m: f64,
    /// How far inside the heel and toe edges of the stance sole the ZMP reference stays \[m\].
    pub zmp_sole_margin_m: f64,
}

/// Gait parameters in ticks and SI units, validated.
#[derive(Clone, Debug, PartialEq, serde::Serialize, Deserialize)]
pub struct GaitParams {
    /// Tick period \[s\].
    pub dt: f64,
    /// Step duration \[ticks\].
    pub step_ticks: u32,
    /// Double support at the start of every step \[ticks\], < `step_ticks`.
    pub ds_ticks: u32,
    /// Weight-shift duration before the first step \[ticks\].
    pub shift_ticks: u32,
    /// Swing apex height \[m\].
    pub clearance: f64,
    /// Stride at start, and its range \[m\].
    pub stride_initial: f64,
    pub stride_min: f64,
    pub stride_max: f64,
    /// Feet distance at start, and its range \[m\] (lower bound raised by the soles later).
    pub feet_distance_initial: f64,
    pub feet_distance_min: f64,
    pub feet_distance_max: f64,
    /// Largest |φ| per step \[rad\].
    pub steer_max: f64,
    pub first_swing: Side,
    pub accel_fraction: f64,
    pub sole_gap: f64,
    /// Fore-aft margin of the ZMP reference inside the stance sole \[m\].
    pub zmp_sole_margin: f64,
}

impl GaitParams {
    /// Step duration D \[s\].
    pub fn step_duration(&self) -> f64 {
        f64::from(self.step_ticks) * self.dt
    }
}

impl GaitConfig {
    /// Check ranges and convert durations to ticks. `path` names the file in errors.
    pub fn params(&self, path: &Path) -> Result<GaitParams, ConfigError> {
        finite_in(path, "tick_rate_hz", self.tick_rate_hz, 1.0, 10_000.0, "Hz")?;
        let rate = self.tick_rate_hz;
        let step_ticks = ticks_of(path, "step.duration_s", self.step.duration_s, rate, 4)?;
        let ds_ticks =
            ticks_of(path, "step.double_support_s", self.step.double_support_s, rate, 0)?;
        check(path, "step.double_support_s", 2 * ds_ticks <= step_ticks, || {
            format!(
                "{} s is more than half of step.duration_s = {} s",
                self.step.double_support_s, self.step.duration_s
            )
        })?;
        let shift_ticks =
            ticks_of(path, "start.weight_shift_s", self.start.weight_shift_s, rate, 1)?;
        finite_in(path, "step.clearance_m", self.step.clearance_m, 0.0, 0.3, "m")?;
        for (name, r, hi) in
            [("stride", &self.stride, 1.0), ("feet_distance", &self.feet_distance, 1.0)]
        {
            finite_in(path, &format!("{name}.min_m"), r.min_m, 0.0, hi, "m")?;
            finite_in(path, &format!("{name}.max_m"), r.max_m, r.min_m, hi, "m")?;
            finite_in(path, &format!("{name}.initial_m"), r.initial_m, r.min_m, r.max_m, "m")?;
        }
        finite_in(
            path,
            "steering.max_per_step_deg",
            self.steering.max_per_step_deg,
            0.0,
            45.0,
            "deg",
        )?;
        check(
            path,
            "limits.accel_fraction",
            self.limits.accel_fraction > 0.0 && self.limits.accel_fraction <= 1.0,
            || format!("{} is outside (0, 1]", self.limits.accel_fraction),
        )?;
        finite_in(path, "limits.sole_gap_m", self.limits.sole_gap_m, 0.0, 0.2, "m")?;
        finite_in(path, "limits.zmp_sole_margin_m", self.limits.zmp_sole_margin_m, 0.0, 0.1, "m")?;
        Ok(GaitParams {
            dt: 1.0 / rate,
            step_ticks,
            ds_ticks,
            shift_ticks,
            clearance: self.step.clearance_m,
            stride_initial: self.stride.initial_m,
            stride_min: self.stride.min_m,
            stride_max: self.stride.max_m,
            feet_distance_initial: self.feet_distance.initial_m,
            feet_distance_min: self.feet_distance.min_m,
            feet_distance_max: self.feet_distance.max_m,
            steer_max: self.steering.max_per_step_deg.to_radians(),
            first_swing: self.start.first_swing,
            accel_fraction: self.limits.accel_fraction,
            sole_gap: self.limits.sole_gap_m,
            zmp_sole_margin: self.limits.zmp_sole_margin_m,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Lateral

/// `config/lateral.toml`: the preview controller of sec. 4.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LateralConfig {
    /// Preview horizon N·T \[s\]; N = horizon / tick period.
    pub horizon_s: f64,
    /// Q, weight on the squared ZMP tracking error in eq. 11 \[1/m²\].
    pub q_zmp: f64,
    /// R, weight on the squared jerk in eq. 11 (r = R/Q) \[s⁶/m²\].
    pub r_jerk: f64,
    /// Gravity g \[m/s²\].
    pub gravity: f64,
}

/// Lateral controller parameters, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct LateralParams {
    /// Preview horizon N \[samples\].
    pub horizon: u32,
    pub q_zmp: f64,
    pub r_jerk: f64,
    pub gravity: f64,
}

impl LateralConfig {
    /// Check the values; `dt` is the tick period \[s\].
    pub fn params(&self, path: &Path, dt: f64) -> Result<LateralParams, ConfigError> {
        let horizon = ticks_of(path, "horizon_s", self.horizon_s, 1.0 / dt, 2)?;
        finite_in(path, "q_zmp", self.q_zmp, 1e-12, 1e12, "")?;
        finite_in(path, "r_jerk", self.r_jerk, 1e-12, 1e12, "")?;
        finite_in(path, "gravity", self.gravity, 0.1, 100.0, "m/s²")?;
        Ok(LateralParams { horizon, q_zmp: self.q_zmp, r_jerk: self.r_jerk, gravity: self.gravity })
    }
}

// ---------------------------------------------------------------------------------------------
// Robot

/// `config/robots/*.toml`: which URDF, which frames, the home posture, IK settings.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot name: the `{robot}` key segment.
    pub name: String,
    /// URDF file: a path relative to the robot config file, a `file://` path or a
    /// `package://PKG/rest` URI found through the package search path (`package_path`, then
    /// the environment's `WPG_PACKAGE_PATH`, `ROS_PACKAGE_PATH` and `AMENT_PREFIX_PATH`; see
    /// `wpg_model::resources`).
    pub urdf: PathBuf,
    /// Directories that contain description packages (`D/PKG/…` for `package://PKG/…`),
    /// relative to the robot config file, searched before the environment's; resolves the
    /// `urdf` key and the URDF's mesh filenames. Empty when absent.
    #[serde(default)]
    pub package_path: Vec<PathBuf>,
    pub frames: RobotFrames,
    pub sole: SoleConfig,
    /// Home (walking) posture: joint name → position \[rad\]; joints not listed are at 0.
    /// Both soles must be flat and level in it.
    #[serde(default)]
    pub home: BTreeMap<String, f64>,
    pub ik: IkConfig,
    /// Per-joint overrides of the URDF limits.
    #[serde(default)]
    pub joints: BTreeMap<String, JointOverride>,
    /// Position servos of the joints as the physics simulator runs them (gains, damping,
    /// rotor inertia, per-joint overrides). Read and validated by the simulator
    /// (`services/sim`), which is its only user.
    #[serde(default)]
    pub servo: Option<toml::Table>,
    /// The whole-body ZMP error of the swing leg's motion as a linear map of its features,
    /// identified on this robot by `wpg robot calibrate`; without it the gait does not
    /// compensate the multibody dynamics.
    #[serde(default)]
    pub multibody: Option<MultibodyConfig>,
}

/// `[multibody]` of a robot config: the whole-body ZMP error e (whole-body ZMP minus the
/// cart-table ZMP of the same CoM motion, in the stance sole's frame) that the swing leg's
/// motion causes, e = W·φ with φ the eight swing features of `wpg_footstep::multibody`
/// (swing-foot acceleration and its products with the foot's offset from the CoM).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MultibodyConfig {
    /// Row of W giving e along the stance sole (x) \[m per feature unit\].
    pub zmp_error_x: [f64; 8],
    /// Row of W giving e across the stance sole (y, left) \[m per feature unit\].
    pub zmp_error_y: [f64; 8],
}

/// The frames the gait and the IK act on, each a URDF link or a fixed offset from one
/// ([`Frame`]).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFrames {
    /// Sole frames: origin at the centre of the sole's contact rectangle, z up, x forward.
    pub left_sole: Frame,
    pub right_sole: Frame,
    /// Ankle frames: the stance point of the virtual leg (eq. 15).
    pub left_ankle: Frame,
    pub right_ankle: Frame,
    /// Waist (pelvis) frame: level-2 orientation task.
    pub waist: Frame,
    /// Torso frame: level-3 roll task.
    pub torso: Frame,
}

impl RobotFrames {
    /// The keys of the six frames, in the order of the struct.
    pub const ROLES: [&'static str; 6] =
        ["left_sole", "right_sole", "left_ankle", "right_ankle", "waist", "torso"];

    /// The six frames with their keys ([`RobotFrames::ROLES`]).
    pub fn roles(&self) -> [(&'static str, &Frame); 6] {
        let frames = [
            &self.left_sole,
            &self.right_sole,
            &self.left_ankle,
            &self.right_ankle,
            &self.waist,
            &self.torso,
        ];
        std::array::from_fn(|i| (Self::ROLES[i], frames[i]))
    }
}

/// Largest |xyz| component of a [`Frame`] offset \[m\]: a frame farther from its link is a typo.
pub const FRAME_OFFSET_MAX_M: f64 = 2.0;

/// A robot-config frame: a URDF link's frame, or a frame fixed to a link at an offset.
///
/// In TOML, a link's name, `left_sole = "l_sole"`, or a table, `left_sole = { link =
/// "l_ankle_roll", xyz = [0.035, 0, -0.035], rpy = [0, 0, 0] }` (`xyz` and `rpy` default to
/// zero). The offset is a URDF `<origin>`: the frame is at `xyz` in the link frame, turned by
/// R = Rz(yaw)·Ry(pitch)·Rx(roll) from the link's axes. A frame with a zero offset is its link's
/// and is written as the link's name.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The URDF link the frame is fixed to.
    pub link: String,
    /// Origin of the frame in the link frame \[m\].
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw of the frame about the link's fixed x, y, z axes \[rad\].
    pub rpy: [f64; 3],
}

/// The table form of a [`Frame`].
#[derive(Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
struct FrameTable {
    link: String,
    #[serde(default)]
    xyz: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

impl Frame {
    /// The frame of URDF link `name` itself.
    pub fn link(name: impl Into<String>) -> Frame {
        Frame { link: name.into(), xyz: [0.0; 3], rpy: [0.0; 3] }
    }

    /// Whether the frame is its link's (a zero offset).
    pub fn is_link(&self) -> bool {
        self.xyz == [0.0; 3] && self.rpy == [0.0; 3]
    }

    /// Check the offset of the frame at key `key` (`frames.left_sole`) of the file `path`:
    /// finite, |xyz| ≤ [`FRAME_OFFSET_MAX_M`] per axis, |rpy| ≤ 2π per angle.
    pub fn validate(&self, path: &Path, key: &str) -> Result<(), ConfigError> {
        check(path, &format!("{key}.link"), !self.link.is_empty(), || "is empty".into())?;
        let m = FRAME_OFFSET_MAX_M;
        for (i, &v) in self.xyz.iter().enumerate() {
            finite_in(path, &format!("{key}.xyz[{i}]"), v, -m, m, "m")?;
        }
        let tau = std::f64::consts::TAU;
        for (i, &v) in self.rpy.iter().enumerate() {
            finite_in(path, &format!("{key}.rpy[{i}]"), v, -tau, tau, "rad")?;
        }
        Ok(())
    }
}

impl<'de> Deserialize<'de> for Frame {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Frame, D::Error> {
        serde_untagged::UntaggedEnumVisitor::new()
            .expecting("a URDF link name, or a table { link, xyz = [x, y, z] (m), rpy = [roll, pitch, yaw] (rad) }")
            .string(|name| Ok(Frame::link(name)))
            .map(|map| {
                let t: FrameTable = map.deserialize()?;
                Ok(Frame { link: t.link, xyz: t.xyz, rpy: t.rpy })
            })
            .deserialize(d)
    }
}

impl serde::Serialize for Frame {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        if self.is_link() {
            s.serialize_str(&self.link)
        } else {
            let t = FrameTable { link: self.link.clone(), xyz: self.xyz, rpy: self.rpy };
            serde::Serialize::serialize(&t, s)
        }
    }
}

/// The sole's contact rectangle \[m\].
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SoleConfig {
    /// Heel-to-toe length l (eq. 19) \[m\].
    pub length_m: f64,
    /// Width \[m\].
    pub width_m: f64,
}

/// Whole-body IK settings (sec. 6.2, eq. 14).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct IkConfig {
    /// Task gains λ per tick (1 = correct the whole error in one tick).
    pub gain_feet: f64,
    pub gain_com: f64,
    pub gain_waist: f64,
    pub gain_torso: f64,
    pub gain_posture: f64,
    /// Level 3 also holds the centroidal yaw momentum at that of the robot turning rigidly with
    /// the waist reference: the free joints (arms, torso yaw) swing so that the legs' yaw
    /// momentum does not become a yaw moment on the stance foot (default false).
    #[serde(default)]
    pub yaw_momentum: bool,
    /// Damping of the least-squares solves (singularity robustness) \[–\].
    pub damping: f64,
    /// Solver passes per tick (re-linearised Gauss-Newton iterations).
    pub iterations: u32,
    /// Which solver runs the constrained levels.
    #[serde(default = "IkConfig::default_solver")]
    pub solver: IkSolver,
}

impl IkConfig {
    fn default_solver() -> IkSolver {
        IkSolver::Nullspace
    }
}

/// The solver of the strict-priority stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IkSolver {
    /// Exact nullspace projections with active-set joint limits.
    Nullspace,
    /// One QP per level (Clarabel interior point), higher levels as equality constraints.
    Clarabel,
    /// One QP per level (OSQP ADMM).
    Osqp,
}

/// Override of one joint's URDF limits.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct JointOverride {
    /// Lower position limit \[rad\].
    pub lower: Option<f64>,
    /// Upper position limit \[rad\].
    pub upper: Option<f64>,
    /// Velocity limit \[rad/s\].
    pub velocity: Option<f64>,
}

impl RobotConfig {
    /// The `package_path` directories, resolved against the directory of the robot file
    /// `path`.
    pub fn package_dirs(&self, path: &Path) -> Vec<PathBuf> {
        let dir = path.parent().unwrap_or(Path::new("."));
        self.package_path.iter().map(|d| dir.join(d)).collect()
    }

    /// Check the values that do not need the URDF.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        crate::keys::check_robot(&self.name)
            .map_err(|e| ConfigError::new(path, "name", e.to_string()))?;
        for (role, frame) in self.frames.roles() {
            frame.validate(path, &format!("frames.{role}"))?;
        }
        finite_in(path, "sole.length_m", self.sole.length_m, 0.01, 1.0, "m")?;
        finite_in(path, "sole.width_m", self.sole.width_m, 0.01, 1.0, "m")?;
        for (k, v) in &self.home {
            check(path, &format!("home.{k}"), v.is_finite(), || format!("{v} is not finite"))?;
        }
        let ik = &self.ik;
        for (k, v) in [
            ("ik.gain_feet", ik.gain_feet),
            ("ik.gain_com", ik.gain_com),
            ("ik.gain_waist", ik.gain_waist),
            ("ik.gain_torso", ik.gain_torso),
            ("ik.gain_posture", ik.gain_posture),
        ] {
            finite_in(path, k, v, 0.0, 1.0, "")?;
        }
        finite_in(path, "ik.damping", ik.damping, 0.0, 1.0, "")?;
        check(path, "ik.iterations", (1..=20).contains(&ik.iterations), || {
            format!("{} is outside [1, 20]", ik.iterations)
        })?;
        if let Some(m) = &self.multibody {
            for (row, values) in [("zmp_error_x", &m.zmp_error_x), ("zmp_error_y", &m.zmp_error_y)]
            {
                for (i, v) in values.iter().enumerate() {
                    check(
                        path,
                        &format!("multibody.{row}[{i}]"),
                        v.is_finite() && v.abs() < 1.0,
                        || format!("{v} is not a plausible coefficient (finite, |w| < 1)"),
                    )?;
                }
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Scenario

/// A scenario (`config/scenarios/*.toml`): robot + gait + lateral files, overrides, and a
/// timed command script. Paths are relative to the scenario file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// One line saying what the scenario shows.
    pub description: String,
    pub robot: PathBuf,
    pub gait: PathBuf,
    pub lateral: PathBuf,
    /// Keys of the gait file to override, same layout as the gait file.
    #[serde(default)]
    pub gait_overrides: toml::Table,
    #[serde(default)]
    pub lateral_overrides: toml::Table,
    pub end: EndConfig,
    #[serde(default)]
    pub script: Vec<ScriptEntry>,
    /// Physics settings of the simulated robot (`config/sim.toml` when absent). Read by the
    /// simulator (`services/sim`).
    pub sim: Option<PathBuf>,
    /// Scripted external pushes on the simulated robot: `at_s`, `duration_s`, `force_n`,
    /// `body`. Read and validated by the simulator.
    #[serde(default)]
    pub disturbance: Vec<toml::Table>,
}

/// When the run ends.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndConfig {
    /// Keep running this long after the walk returns to Idle after its last command \[s\].
    pub idle_s: f64,
    /// Hard limit on the run \[s\].
    pub max_s: f64,
}

/// One scripted command: exactly one trigger and exactly one command key.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptEntry {
    /// Send at this generator time \[s\] …
    pub at_s: Option<f64>,
    /// … or at the first tick of this step (1 = first step).
    pub at_step: Option<u32>,
    pub start: Option<bool>,
    pub stop: Option<bool>,
    /// Heading change for the next step \[deg\], positive = left.
    pub steer_deg: Option<f64>,
    /// Stride \[m\].
    pub stride_m: Option<f64>,
    /// Feet distance \[m\].
    pub feet_distance_m: Option<f64>,
}

/// When a scripted command is sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trigger {
    /// At the first tick with t ≥ this time \[s\], as a tick number.
    Tick(u64),
    /// At the first tick of this step.
    Step(u32),
}

/// A validated script entry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptCommand {
    pub trigger: Trigger,
    pub kind: CommandKind,
}

/// The configuration every service of one robot shares: robot, gait and lateral files,
/// read and checked.
#[derive(Clone, Debug)]
pub struct Stack {
    pub robot_path: PathBuf,
    pub robot: RobotConfig,
    pub gait: GaitParams,
    pub lateral: LateralParams,
}

impl Stack {
    /// Read the three files, applying `gait_overrides` / `lateral_overrides` (same layout as
    /// the files) on top; `origin` names the file the overrides come from, for errors.
    pub fn load_with_overrides(
        robot_path: &Path,
        gait_path: &Path,
        lateral_path: &Path,
        gait_overrides: toml::Table,
        lateral_overrides: toml::Table,
        origin: Option<&Path>,
    ) -> Result<Stack, ConfigError> {
        let robot: RobotConfig = load(robot_path)?;
        robot.validate(robot_path)?;
        let after = |e: ConfigError| match origin {
            Some(o) => ConfigError {
                message: format!("{} (after the overrides of {})", e.message, o.display()),
                ..e
            },
            None => e,
        };
        let mut gait_table = read_table(gait_path)?;
        merge_tables(&mut gait_table, gait_overrides);
        let gait_config: GaitConfig = from_table(gait_path, gait_table).map_err(after)?;
        let gait = gait_config.params(gait_path).map_err(after)?;
        let mut lateral_table = read_table(lateral_path)?;
        merge_tables(&mut lateral_table, lateral_overrides);
        let lateral_config: LateralConfig =
            from_table(lateral_path, lateral_table).map_err(after)?;
        let lateral = lateral_config.params(lateral_path, gait.dt).map_err(after)?;
        Ok(Stack { robot_path: robot_path.to_owned(), robot, gait, lateral })
    }

    /// Read the three files as they are.
    pub fn load(
        robot_path: &Path,
        gait_path: &Path,
        lateral_path: &Path,
    ) -> Result<Stack, ConfigError> {
        Self::load_with_overrides(
            robot_path,
            gait_path,
            lateral_path,
            toml::Table::new(),
            toml::Table::new(),
            None,
        )
    }
}

/// A loaded scenario with its files read and checked.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub path: PathBuf,
    pub description: String,
    pub stack: Stack,
    pub script: Vec<ScriptCommand>,
    /// Idle time after the last command before the run ends \[ticks\].
    pub end_idle_ticks: u64,
    /// Hard limit \[ticks\].
    pub max_ticks: u64,
}

impl Scenario {
    /// Read a scenario and every file it names.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        let file: ScenarioFile = load(path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let stack = Stack::load_with_overrides(
            &dir.join(&file.robot),
            &dir.join(&file.gait),
            &dir.join(&file.lateral),
            file.gait_overrides,
            file.lateral_overrides,
            Some(path),
        )?;
        let dt = stack.gait.dt;
        finite_in(path, "end.idle_s", file.end.idle_s, 0.0, 3600.0, "s")?;
        finite_in(path, "end.max_s", file.end.max_s, 0.0, 86_400.0, "s")?;
        let script = file
            .script
            .iter()
            .enumerate()
            .map(|(i, e)| e.validate(path, i, dt))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Scenario {
            path: path.to_owned(),
            description: file.description,
            stack,
            script,
            end_idle_ticks: (file.end.idle_s / dt).round() as u64,
            max_ticks: (file.end.max_s / dt).round() as u64,
        })
    }

    /// Walk the scenario with the robot config at `robot_path` instead of its own (the gait,
    /// lateral and script stay): `wpg sim --robot`, `wpg up --walk S --robot`.
    pub fn swap_robot(&mut self, robot_path: &Path) -> Result<(), ConfigError> {
        let robot: RobotConfig = load(robot_path)?;
        robot.validate(robot_path)?;
        self.stack.robot = robot;
        self.stack.robot_path = robot_path.to_owned();
        Ok(())
    }
}

impl ScriptEntry {
    fn validate(&self, path: &Path, index: usize, dt: f64) -> Result<ScriptCommand, ConfigError> {
        let key = |k: &str| format!("script[{index}].{k}");
        let trigger = match (self.at_s, self.at_step) {
            (Some(t), None) => {
                finite_in(path, &key("at_s"), t, 0.0, 86_400.0, "s")?;
                Trigger::Tick((t / dt).round() as u64)
            }
            (None, Some(s)) => {
                check(path, &key("at_step"), s >= 1, || "steps are numbered from 1".into())?;
                Trigger::Step(s)
            }
            _ => {
                return Err(ConfigError::new(
                    path,
                    format!("script[{index}]"),
                    "set exactly one of at_s, at_step",
                ));
            }
        };
        let mut kinds = Vec::new();
        if self.start == Some(true) {
            kinds.push(CommandKind::Start);
        }
        if self.stop == Some(true) {
            kinds.push(CommandKind::Stop);
        }
        if let Some(deg) = self.steer_deg {
            check(path, &key("steer_deg"), deg.is_finite(), || format!("{deg} is not finite"))?;
            kinds.push(CommandKind::Steer { phi: deg.to_radians() });
        }
        if let Some(m) = self.stride_m {
            check(path, &key("stride_m"), m.is_finite(), || format!("{m} is not finite"))?;
            kinds.push(CommandKind::Stride { stride: m });
        }
        if let Some(m) = self.feet_distance_m {
            check(path, &key("feet_distance_m"), m.is_finite(), || format!("{m} is not finite"))?;
            kinds.push(CommandKind::FeetDistance { distance: m });
        }
        match kinds.as_slice() {
            [kind] => Ok(ScriptCommand { trigger, kind: *kind }),
            _ => Err(ConfigError::new(
                path,
                format!("script[{index}]"),
                "set exactly one of start = true, stop = true, steer_deg, stride_m, feet_distance_m",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_overlays_nested_keys() {
        let mut base: toml::Table = "a = 1\n[step]\nx = 1\ny = 2".parse().unwrap();
        merge_tables(&mut base, "[step]\ny = 3".parse().unwrap());
        assert_eq!(base["a"].as_integer(), Some(1));
        assert_eq!(base["step"]["x"].as_integer(), Some(1));
        assert_eq!(base["step"]["y"].as_integer(), Some(3));
    }

    #[test]
    fn script_entries_need_one_trigger_and_one_command() {
        let p = Path::new("s.toml");
        let e = ScriptEntry {
            at_s: Some(1.0),
            at_step: None,
            start: None,
            stop: None,
            steer_deg: Some(10.0),
            stride_m: None,
            feet_distance_m: None,
        };
        let c = e.validate(p, 0, 0.01).unwrap();
        assert_eq!(c.trigger, Trigger::Tick(100));
        assert_eq!(c.kind, CommandKind::Steer { phi: 10f64.to_radians() });
        let two = ScriptEntry { stride_m: Some(0.3), ..e.clone() };
        let err = two.validate(p, 3, 0.01).unwrap_err();
        assert_eq!(err.key, "script[3]");
        let none = ScriptEntry { at_s: None, ..e };
        assert!(none.validate(p, 0, 0.01).unwrap_err().message.contains("at_s, at_step"));
    }

    #[test]
    fn durations_must_be_whole_ticks() {
        let p = Path::new("g.toml");
        assert_eq!(ticks_of(p, "k", 0.4, 100.0, 1), Ok(40));
        assert_eq!(ticks_of(p, "k", 0.4, 1000.0, 1), Ok(400));
        let err = ticks_of(p, "step.duration_s", 0.405, 100.0, 1).unwrap_err();
        assert_eq!(err.key, "step.duration_s");
        assert!(
            err.to_string().starts_with("g.toml: step.duration_s: 0.405 s is not a whole number")
        );
    }

    /// A `[frames]` table with `left_sole` set to `sole` and links elsewhere.
    fn frames(sole: &str) -> Result<RobotFrames, ConfigError> {
        let text = format!(
            "left_sole = {sole}\nright_sole = \"r_sole\"\nleft_ankle = \"l_ankle\"\n\
             right_ankle = \"r_ankle\"\nwaist = \"pelvis\"\ntorso = \"torso\""
        );
        from_table(Path::new("r.toml"), text.parse().unwrap())
    }

    #[test]
    fn a_frame_is_a_link_name_or_a_link_with_an_offset() {
        let plain = frames("\"l_sole\"").unwrap();
        assert_eq!(plain.left_sole, Frame::link("l_sole"));
        assert!(plain.left_sole.is_link());
        let offset =
            frames("{ link = \"l_ankle_roll\", xyz = [0.035, 0, -0.035], rpy = [0, 0, 0.1] }")
                .unwrap();
        let f = &offset.left_sole;
        assert_eq!(
            (f.link.as_str(), f.xyz, f.rpy),
            ("l_ankle_roll", [0.035, 0.0, -0.035], [0.0, 0.0, 0.1])
        );
        assert!(!f.is_link());
        // xyz and rpy default to zero: the link's own frame.
        assert_eq!(frames("{ link = \"l_sole\" }").unwrap(), plain);
        // Written back: the link's name when the offset is zero, else the table.
        let text = toml::to_string(&offset).unwrap();
        assert!(text.contains("right_sole = \"r_sole\""), "{text}");
        let back: RobotFrames = toml::from_str(&text).unwrap();
        assert_eq!(back, offset);
    }

    #[test]
    fn bad_frames_are_refused_by_key() {
        let e = frames("{ link = \"l_foot\", xzy = [0, 0, -0.03] }").unwrap_err();
        assert_eq!(e.key, "left_sole.xzy");
        assert!(e.message.contains("unknown field `xzy`"), "{e}");
        let e = frames("{ xyz = [0, 0, -0.03] }").unwrap_err();
        assert!(e.message.contains("missing field `link`"), "{e}");
        let e = frames("{ link = \"l_foot\", xyz = [0, 0] }").unwrap_err();
        assert_eq!(e.key, "left_sole.xyz", "{e}");
        eprintln!("{e}");
        let e = frames("3").unwrap_err();
        assert!(e.message.contains("a URDF link name, or a table"), "{e}");
        let p = Path::new("r.toml");
        let nan = frames("{ link = \"l_foot\", xyz = [0, 0, nan] }").unwrap();
        let e = nan.left_sole.validate(p, "frames.left_sole").unwrap_err();
        assert_eq!(e.to_string(), "r.toml: frames.left_sole.xyz[2]: NaN m is outside [-2, 2] m");
        let degrees = frames("{ link = \"l_foot\", rpy = [0, 0, 90] }").unwrap();
        let e = degrees.left_sole.validate(p, "frames.left_sole").unwrap_err();
        assert_eq!(e.key, "frames.left_sole.rpy[2]");
        let empty = frames("\"\"").unwrap();
        assert_eq!(
            empty.left_sole.validate(p, "frames.left_sole").unwrap_err().key,
            "frames.left_sole.link"
        );
    }
}
