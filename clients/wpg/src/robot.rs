//! The robot body of an offline run: its model (for the gait geometry and the joint names)
//! and the whole-body IK, the same library calls the `wbik` service makes.

use std::path::Path;

use anyhow::{Context, Result};
use wpg_common::config::{RobotConfig, Scenario};
use wpg_common::msgs::{CartesianRef, JointState};
use wpg_common::robot::GaitGeometry;
use wpg_model::RobotModel;
use wpg_wbik::WholeBodyIk;

/// A robot model loaded from its config and URDF.
pub struct RobotBody {
    pub model: RobotModel,
}

impl RobotBody {
    pub fn load(config: &RobotConfig, path: &Path) -> Result<Self> {
        let model = RobotModel::load(config, path)
            .with_context(|| format!("loading the robot of {}", path.display()))?;
        Ok(RobotBody { model })
    }

    /// The gait's geometry measured on the home posture.
    pub fn gait_geometry(&self) -> Result<GaitGeometry> {
        Ok(self.model.gait_geometry())
    }

    pub fn joint_names(&self) -> Vec<String> {
        self.model.joint_names().to_vec()
    }
}

/// Walk `scenario` with the robot config at `robot_path` instead of its own: the gait and
/// lateral settings, overrides and script stay the scenario's.
pub fn swap_robot(scenario: &mut Scenario, robot_path: &Path) -> Result<()> {
    Ok(scenario.swap_robot(robot_path)?)
}

/// The whole-body IK of an offline run.
pub struct Ik {
    ik: WholeBodyIk,
    dt: f64,
}

impl Ik {
    pub fn new(body: &RobotBody, config: &RobotConfig, dt: f64) -> Result<Self> {
        Ok(Ik { ik: WholeBodyIk::new(&body.model, &config.ik)?, dt })
    }

    /// One tick: the joint state for `reference`.
    pub fn solve(&mut self, body: &RobotBody, reference: &CartesianRef) -> JointState {
        self.ik.solve(&body.model, reference, self.dt).to_joint_state(reference.header.clone())
    }
}
