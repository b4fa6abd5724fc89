//! The whole-body IK as a pipeline stage (`wpg_common::stage`): the Cartesian reference of a
//! tick in, one solve of the strict-priority stack (eq. 14) out as joint positions and the
//! floating-base pose. A restarted instance resumes from its last published joint state.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{CartesianRef, IkStatus, JointState, RobotInfo, Snapshot};
use wpg_common::stage::{Stage, StageError, StageIo};
use wpg_model::RobotModel;

use crate::WholeBodyIk;

/// The fastest a target of a plausible reference moves [m/s]: the shipped gaits' swing
/// foot peaks at 3.4 m/s (`turn30_max_stride`, the longest strides), the CoM below 1 m/s. A
/// reference whose CoM or a sole moves faster since the last one taken (a teleport: forged,
/// corrupt, or from a generator restarted without its state) is refused, the joints held.
pub const MAX_TARGET_SPEED: f64 = 6.0;

/// The wbik service's stage.
pub struct IkStage {
    model: RobotModel,
    ik: WholeBodyIk,
    robot: String,
    dt: f64,
    /// The tick and the targets (CoM, left sole, right sole, world [m]) of the last
    /// reference taken.
    last_targets: Option<(u64, [[f64; 3]; 3])>,
}

impl IkStage {
    pub fn new(robot: &str, dt: f64, model: RobotModel, ik: WholeBodyIk) -> Self {
        IkStage { model, ik, robot: robot.to_owned(), dt, last_targets: None }
    }

    /// Refuse a reference that is not finite or whose targets move faster than
    /// [`MAX_TARGET_SPEED`] since the last one taken.
    fn check_plausible(&self, r: &CartesianRef) -> Result<[[f64; 3]; 3], StageError> {
        let targets = [r.com, r.t_world_lsole.position, r.t_world_rsole.position];
        let tick = r.header.tick;
        let finite = targets.iter().flatten().all(|v| v.is_finite())
            && r.waist_orientation.iter().all(|v| v.is_finite())
            && [r.t_world_lsole.orientation, r.t_world_rsole.orientation]
                .iter()
                .flatten()
                .all(|v| v.is_finite());
        if !finite {
            return Err(StageError(format!("reference of tick {tick} is not finite: refused")));
        }
        if let Some((k, last)) = self.last_targets.filter(|(k, _)| tick > *k) {
            let elapsed = (tick - k) as f64 * self.dt;
            for (name, (a, b)) in
                ["CoM", "left sole", "right sole"].iter().zip(last.iter().zip(&targets))
            {
                let moved = a.iter().zip(b).map(|(x, y)| (y - x).powi(2)).sum::<f64>().sqrt();
                if moved > MAX_TARGET_SPEED * elapsed {
                    return Err(StageError(format!(
                        "reference of tick {tick}: the {name} moves {moved:.3} m in {elapsed} s \
                         since tick {k} (over {MAX_TARGET_SPEED} m/s): refused"
                    )));
                }
            }
        }
        Ok(targets)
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
        let targets = self.check_plausible(reference)?;
        self.last_targets = Some((reference.header.tick, targets));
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
        self.last_targets = None;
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
