//! `wpg robot check CONFIG`: load a robot config against its URDF and measure it, or name
//! its exact problems.
//!
//! - Problems: a frame, `home` or `joints` entry naming no link / joint of the URDF is
//!   reported with the closest names the URDF has (all such entries at once), then anything
//!   else the model refuses (limits, soles not level, …).
//! - Geometry at home: CoM height above the soles and above the ankles, CoM offset from the
//!   ankles' midpoint, feet distance, mass, joint count.
//! - The walk: a scenario (the paper walk by default) on this robot through the whole-body
//!   IK, offline: the worst feet and CoM tracking errors, ticks the IK did not meet, the
//!   joints the walk brings within a margin of a position limit, and apart from them those
//!   that are that near at home already and that the walk brings no closer (Talos's
//!   grippers, open at their limit 0, which the walk turns by at most 0.3 mrad, away from it).

use std::path::Path;

use anyhow::{Context, Result, bail};
use wpg_common::config::{RobotConfig, Scenario, load};
use wpg_common::msgs::IkStatus;
use wpg_common::robot::GaitGeometry;
use wpg_model::RobotModel;

use crate::robot::swap_robot;
use crate::robot_init::{fixed, home_geometry};
use crate::sim::simulate;

/// How many close names a problem lists.
const CLOSE_NAMES: usize = 4;

/// The walk brings a joint closer to a limit than it is at home when its closest approach
/// is nearer by more than this (rounding) \[rad or m\].
const CLOSER: f64 = 1e-9;

/// One joint's closest approach to a position limit during the walk.
#[derive(Clone, Debug, PartialEq)]
pub struct NearLimit {
    pub joint: String,
    /// Distance to the limit at the closest approach \[rad or m\].
    pub distance: f64,
    /// The joint's position then and the limit it approached \[rad or m\].
    pub value: f64,
    pub limit: f64,
    /// Distance to the nearer limit at home \[rad or m\].
    pub home_distance: f64,
    /// The largest change of the joint's position from home during the walk \[rad or m\].
    pub travel: f64,
}

impl NearLimit {
    /// Whether the walk brings the joint closer to a limit than it is at home.
    pub fn closer_than_home(&self) -> bool {
        self.distance < self.home_distance - CLOSER
    }
}

/// The walk through the IK.
#[derive(Clone, Debug, PartialEq)]
pub struct WalkCheck {
    pub ticks: usize,
    pub landings: usize,
    /// Worst sole position \[m\] and orientation \[rad\] errors and CoM error \[m\] over the walk.
    pub feet_position: f64,
    pub feet_orientation: f64,
    pub com: f64,
    /// Ticks whose IK status was not Ok, and the first one's tick and reason.
    pub not_ok: usize,
    pub first_not_ok: Option<(u64, String)>,
    /// Joints within the margin of a limit, closest first (brought there by the walk or
    /// there at home already).
    pub near_limits: Vec<NearLimit>,
}

/// What `check` measured.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// What the model loader did that is worth telling ([`RobotModel::notices`]).
    pub notices: Vec<String>,
    pub mass: f64,
    /// Joints in `q`, and how many of them are mimic joints.
    pub joint_count: usize,
    pub mimic_count: usize,
    pub geometry: GaitGeometry,
    pub walk: WalkCheck,
}

/// The `CLOSE_NAMES` names of `names` most like `wrong`.
pub fn close_names<'a>(wrong: &str, names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let wrong = wrong.to_lowercase();
    let mut scored: Vec<(f64, &str)> =
        names.map(|n| (strsim::jaro_winkler(&wrong, &n.to_lowercase()), n)).collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(b.1)));
    scored.into_iter().take(CLOSE_NAMES).map(|(_, n)| n).collect()
}

/// The entries of `config` that name no link or joint of `urdf`, each with close names.
fn naming_problems(config: &RobotConfig, urdf: &urdf_rs::Robot) -> Vec<String> {
    let links = || urdf.links.iter().map(|l| l.name.as_str());
    let joints = || {
        urdf.joints
            .iter()
            .filter(|j| j.joint_type != urdf_rs::JointType::Fixed)
            .map(|j| j.name.as_str())
    };
    let mut problems = Vec::new();
    for (role, frame) in config.frames.roles() {
        let name = &frame.link;
        if !links().any(|l| l == name) {
            // A frame at an offset names its link in the table's `link` key.
            let key = if frame.is_link() { role.to_owned() } else { format!("{role}.link") };
            problems.push(format!(
                "frames.{key} = `{name}` is not a link of the URDF; close link names: {:?}",
                close_names(name, links())
            ));
        }
    }
    for (section, keys) in [
        ("home", config.home.keys().collect::<Vec<_>>()),
        ("joints", config.joints.keys().collect()),
    ] {
        for k in keys {
            if !joints().any(|j| j == k) {
                problems.push(format!(
                    "{section}.{k} names no movable joint of the URDF; close joint names: {:?}",
                    close_names(k, joints())
                ));
            }
        }
    }
    problems
}

/// Load the robot config at `config_path` against its URDF and measure it, walking
/// `scenario_path`'s commands through the IK; joints closer than `margin` \[rad or m\] to a
/// limit are reported. An error lists the config's problems.
pub fn check(config_path: &Path, scenario_path: &Path, margin: f64) -> Result<CheckReport> {
    let config: RobotConfig = load(config_path)?;
    config.validate(config_path)?;
    let urdf_path = wpg_model::resources::urdf_file(&config, config_path)?;
    let urdf = urdf_rs::read_file(&urdf_path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the URDF: {e}", urdf_path.display()))?;
    let problems = naming_problems(&config, &urdf);
    if !problems.is_empty() {
        bail!(
            "{}: {} problem(s) against {}:\n  {}",
            config_path.display(),
            problems.len(),
            urdf_path.display(),
            problems.join("\n  ")
        );
    }
    let model = RobotModel::from_urdf(&urdf, &config)
        .with_context(|| format!("{}: the model refuses the config", config_path.display()))?;
    let mut scenario = Scenario::load(scenario_path)?;
    swap_robot(&mut scenario, config_path)?;
    let run = simulate(&scenario, true)
        .with_context(|| format!("walking {} on this robot", scenario_path.display()))?;
    let (lo, hi) = (model.position_lower(), model.position_upper());
    let home = model.home();
    let to_limit = |k: usize, q: f64| {
        if q - lo[k] < hi[k] - q { (q - lo[k], lo[k]) } else { (hi[k] - q, hi[k]) }
    };
    let mut closest: Vec<Option<NearLimit>> = vec![None; model.nq()];
    let mut travel = vec![0.0f64; model.nq()];
    let (mut feet_position, mut feet_orientation, mut com) = (0.0f64, 0.0f64, 0.0f64);
    let (mut not_ok, mut first_not_ok) = (0, None);
    for j in &run.joints {
        let e = &j.errors;
        feet_position = feet_position.max(e.feet_position);
        feet_orientation = feet_orientation.max(e.feet_orientation);
        com = com.max(e.com);
        if let IkStatus::Degraded { reason } | IkStatus::Holding { reason } = &j.status {
            not_ok += 1;
            first_not_ok.get_or_insert_with(|| (j.header.tick, reason.clone()));
        }
        for (k, &q) in j.q.iter().enumerate() {
            travel[k] = travel[k].max((q - home[k]).abs());
            let (distance, limit) = to_limit(k, q);
            if closest[k].as_ref().is_none_or(|c| distance < c.distance) {
                closest[k] = Some(NearLimit {
                    joint: model.joint_names()[k].clone(),
                    distance,
                    value: q,
                    limit,
                    home_distance: to_limit(k, home[k]).0,
                    travel: 0.0,
                });
            }
        }
    }
    let mut near_limits: Vec<NearLimit> = closest
        .into_iter()
        .flatten()
        .zip(travel)
        .map(|(c, travel)| NearLimit { travel, ..c })
        .filter(|c| c.distance < margin)
        .collect();
    near_limits.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    Ok(CheckReport {
        notices: model.notices().iter().map(|n| n.to_string()).collect(),
        mass: model.mass(),
        joint_count: model.nq(),
        mimic_count: model.mimics().len(),
        geometry: model.gait_geometry(),
        walk: WalkCheck {
            ticks: run.joints.len(),
            landings: run.landings.len(),
            feet_position,
            feet_orientation,
            com,
            not_ok,
            first_not_ok,
            near_limits,
        },
    })
}

impl CheckReport {
    /// The report as `wpg robot check` prints it; `margin` as passed to [`check`].
    pub fn describe(&self, scenario: &Path, margin: f64) -> String {
        let g = &self.geometry;
        let w = &self.walk;
        let mut s: String = self.notices.iter().map(|n| format!("note: {n}\n")).collect();
        s += &format!(
            "mass {:.2} kg, {} joints ({} mimic)\n\
             at home: {}\n\
             sole {:.4} x {:.4} m\n\
             {}: {} ticks through the IK, {} steps landed; worst errors: feet {:.1e} m / {:.1e} \
             rad, CoM {:.1e} m; {} tick(s) not Ok\n",
            self.mass,
            self.joint_count,
            self.mimic_count,
            home_geometry(g),
            g.sole_length,
            g.sole_width,
            scenario.display(),
            w.ticks,
            w.landings,
            w.feet_position,
            w.feet_orientation,
            w.com,
            w.not_ok
        );
        if let Some((tick, reason)) = &w.first_not_ok {
            s.push_str(&format!("first tick not Ok: {tick}: {reason}\n"));
        }
        let (walk, home): (Vec<&NearLimit>, Vec<&NearLimit>) =
            w.near_limits.iter().partition(|n| n.closer_than_home());
        let row = |n: &NearLimit, distance: f64, then: String| {
            format!(
                "  {}: {} from its limit {}{then}\n",
                n.joint,
                fixed(distance, 4),
                fixed(n.limit, 4)
            )
        };
        if walk.is_empty() {
            s += &format!("the walk brings no joint within {margin} of a position limit\n");
        } else {
            s += &format!("joints the walk brings within {margin} of a position limit:\n");
            for n in walk {
                s += &row(n, n.distance, format!(" (at {})", fixed(n.value, 4)));
            }
        }
        if !home.is_empty() {
            s += &format!(
                "within {margin} of a position limit at home already, the walk brings them no \
                 closer:\n"
            );
            for n in home {
                let then = format!(" at home; the walk moves it by at most {}", fixed(n.travel, 4));
                s += &row(n, n.home_distance, then);
            }
        }
        s
    }
}
