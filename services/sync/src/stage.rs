//! Synchronisation as a pipeline stage (`wpg_common::stage`): the gait state of a tick in, its
//! preview window and sagittal reference out. Stateless: a restarted instance just goes on.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{GaitState, Header, LateralInput, SagittalState, Snapshot};
use wpg_common::stage::{Stage, StageError, StageIo};

use crate::Synchronizer;

/// The sync service's stage.
pub struct SyncStage {
    sync: Synchronizer,
    robot: String,
    dt: f64,
}

impl SyncStage {
    /// For `robot` at tick period `dt` \[s\], with the lateral controller's horizon N \[samples\].
    pub fn new(robot: &str, dt: f64, horizon: u32) -> Self {
        SyncStage { sync: Synchronizer::new(horizon), robot: robot.to_owned(), dt }
    }
}

impl Stage for SyncStage {
    type Input = GaitState;
    type Output = LateralInput;
    const SERVICE: Service = Service::Sync;
    const INPUT: Topic = keys::GAIT_STATE;
    const OUTPUT: Topic = keys::PREVIEW;
    const RESUMES: bool = false;

    fn empty_output(&self) -> LateralInput {
        LateralInput::empty(
            Header::new(&self.robot, 0, self.dt, 0),
            SagittalState::default(),
            self.sync.horizon(),
        )
    }

    fn step(
        &mut self,
        gait: &GaitState,
        _io: &mut StageIo,
        out: &mut LateralInput,
    ) -> Result<(), StageError> {
        self.sync.preview(gait, out).map_err(|e| {
            StageError(format!("gait state of tick {} refused: {e}", gait.header.tick))
        })
    }

    fn resume(&mut self, last: &LateralInput, _: Option<&Snapshot>) -> Result<u64, StageError> {
        Ok(last.header.tick)
    }
}
