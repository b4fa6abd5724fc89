//! The whole-body IK as a pipeline stage (`wpg_common::stage`): the Cartesian reference of a
//! tick in, one solve of the strict-priority stack (eq. 14) out as joint positions and the
//! floating-base pose. A restarted instance resumes from its last published joint state.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{CartesianRef, IkStatus, JointState, RobotInfo, Snapshot};
use wpg_common::stage::{Stage, StageError, StageIo};
use wpg_model::RobotModel;

use crate::WholeBodyIk;

/// The fastest a target of a plausible reference moves \[m/s\]: the shipped gaits' swing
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
    /// The targets (CoM, left sole, right sole, world \[m\]) of the last reference taken, with
    /// its tick; or, before the first one after a start or a resume, where the posture the IK
    /// starts from puts them (forward kinematics; no tick).
    last_targets: (Option<u64>, [[f64; 3]; 3]),
}

impl IkStage {
    pub fn new(robot: &str, dt: f64, model: RobotModel, ik: WholeBodyIk) -> Self {
        let last_targets = (None, posture_targets(&model, &ik));
        IkStage { model, ik, robot: robot.to_owned(), dt, last_targets }
    }

    /// Refuse a reference that is not finite or whose targets move faster than
    /// [`MAX_TARGET_SPEED`] since the last one taken, or, for the first reference after a
    /// start or a resume, farther than one tick at that speed from where the IK's posture
    /// puts them: a stage restarted without its state (a refused cache) holds the joints
    /// rather than jump to a walk under way.
    ///
    /// The time the speed is taken over is the ticks between the two references, but never
    /// more than the time that passed here since the last one was taken (`since_last`, the
    /// runtime's clock) plus one tick: a reference stamped a few ticks ahead cannot stretch
    /// the bound (a sole 0.25 m up "in 4 ticks" arriving one tick after the last is a move of
    /// 0.25 m in two ticks: refused).
    fn check_plausible(
        &self,
        r: &CartesianRef,
        since_last: Option<f64>,
    ) -> Result<[[f64; 3]; 3], StageError> {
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
        let since = self.last_targets.0;
        // A tick at or before the last one taken (the runtime took the pipeline's ticks
        // again after a last tick ahead of them) is judged as the next one.
        let stamped = since.map_or(1, |k| tick.saturating_sub(k).max(1)) as f64 * self.dt;
        let elapsed = since_last.map_or(stamped, |s| stamped.min(s + self.dt));
        let last = &self.last_targets.1;
        for (name, (a, b)) in
            ["CoM", "left sole", "right sole"].iter().zip(last.iter().zip(&targets))
        {
            let moved = a.iter().zip(b).map(|(x, y)| (y - x).powi(2)).sum::<f64>().sqrt();
            if moved > MAX_TARGET_SPEED * elapsed {
                let from = match since {
                    Some(k) => format!("since tick {k}"),
                    None => "from the posture the IK starts from".to_owned(),
                };
                return Err(StageError(format!(
                    "reference of tick {tick}: the {name} moves {moved:.3} m in {elapsed:.3} s \
                     {from} (over {MAX_TARGET_SPEED} m/s): refused"
                )));
            }
        }
        Ok(targets)
    }

    pub fn model(&self) -> &RobotModel {
        &self.model
    }
}

/// CoM, left and right sole positions (world \[m\]) at the IK's current posture.
fn posture_targets(model: &RobotModel, ik: &WholeBodyIk) -> [[f64; 3]; 3] {
    let data = ik.kinematics();
    let frames = model.task_frames();
    let at = |v: nalgebra::Vector3<f64>| [v.x, v.y, v.z];
    [
        at(data.com()),
        at(data.t_world_frame(model, frames.left_sole).translation.vector),
        at(data.t_world_frame(model, frames.right_sole).translation.vector),
    ]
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
        let targets = self.check_plausible(reference, io.since_last)?;
        self.last_targets = (Some(reference.header.tick), targets);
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
        self.last_targets = (None, posture_targets(&self.model, &self.ik));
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
