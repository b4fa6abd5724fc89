//! The whole-body IK as a pipeline stage (`wpg_common::stage`): the Cartesian reference of a
//! tick in, one solve of the strict-priority stack (eq. 14) out as joint positions and the
//! floating-base pose. A restarted instance resumes from its last published joint state.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{CartesianRef, IkStatus, JointState, RobotInfo, Snapshot};
use wpg_common::stage::{Stage, StageError, StageIo};
use wpg_model::RobotModel;

use crate::WholeBodyIk;

/// The wbik service's stage.
pub struct IkStage {
    model: RobotModel,
    ik: WholeBodyIk,
    robot: String,
    dt: f64,
}

impl IkStage {
    pub fn new(robot: &str, dt: f64, model: RobotModel, ik: WholeBodyIk) -> Self {
        IkStage { model, ik, robot: robot.to_owned(), dt }
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }
}

impl Stage for IkStage {
    type Input = CartesianRef;
    type Output = JointState;
    const SERVICE: Service = Service::Wbik;
    const INPUT: Topic = keys::REFERENCE;
    const OUTPUT: Topic = keys::JOINTS;

    fn empty_output(&self) -> JointState {
        self.ik.empty_joint_state(&self.robot, self.dt)
    }

    fn step(
        &mut self,
        reference: &CartesianRef,
        io: &mut StageIo,
        out: &mut JointState,
    ) -> Result<(), StageError> {
        let result = self.ik.solve(&self.model, reference, self.dt);
        result.write_joint_state(&reference.header, out);
        match &out.status {
            IkStatus::Ok => {}
            IkStatus::Degraded { reason } | IkStatus::Holding { reason } => {
                io.degraded = Some(reason.clone())
            }
        }
        Ok(())
    }

    fn resume(&mut self, last: &JointState, _: Option<&Snapshot>) -> Result<u64, StageError> {
        self.ik
            .set_state(&self.model, &last.q, &last.base)
            .map_err(|e| StageError(e.to_string()))?;
        Ok(last.header.tick)
    }

    fn info(&self) -> Option<RobotInfo> {
        Some(RobotInfo {
            robot: self.robot.clone(),
            joint_names: self.model.joint_names().to_vec(),
            dt: self.dt,
        })
    }
}
