//! The whole gait in one process, no network: footstep → sync → lateral (→ wbik), one pass
//! per tick, calling exactly the library functions the services call. Used by `wpg sim`,
//! the tests, the benchmarks, and as the reference the networked run must reproduce.

use wpg_common::config::{GaitParams, LateralParams, MultibodyConfig};
use wpg_common::msgs::{CartesianRef, Command, GaitState, Header, LateralInput};
use wpg_common::robot::GaitGeometry;
use wpg_footstep::{Footstep, FootstepError, GaitModel, TickEvents};
use wpg_lateral::{LateralError, PreviewController, compose};
use wpg_sync::{SyncError, Synchronizer};

/// A tick that could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("footstep: {0}")]
    Footstep(#[from] FootstepError),
    #[error("sync: {0}")]
    Sync(#[from] SyncError),
    #[error("lateral: {0}")]
    Lateral(#[from] LateralError),
}

/// The gait core: the three plane libraries and their message buffers.
pub struct Pipeline {
    pub footstep: Footstep,
    pub sync: Synchronizer,
    pub lateral: PreviewController,
    gait: GaitState,
    input: LateralInput,
    reference: CartesianRef,
    events: TickEvents,
}

impl Pipeline {
    /// Build the gait core for `robot` standing at its home posture, compensating the swing
    /// leg's whole-body ZMP error with `multibody` if given. Computes the preview gains (KKT,
    /// checked against Riccati and eq. 13).
    pub fn new(
        robot: &str,
        gait: GaitParams,
        lateral: &LateralParams,
        geometry: GaitGeometry,
        multibody: Option<MultibodyConfig>,
    ) -> Result<Self, PipelineError> {
        let dt = gait.dt;
        let h_com = geometry.h_com();
        let home_com = [geometry.home_com[0], geometry.home_com[1]];
        let model = GaitModel::new(gait, geometry, lateral).with_multibody(multibody);
        let footstep = Footstep::new(robot, model)?;
        let lateral = PreviewController::new(lateral, dt, h_com, home_com)?;
        let sync = Synchronizer::new(lateral.model().horizon() as u32);
        let gait = footstep.empty_state();
        let header = Header::new(robot, 0, dt, 0);
        let input = LateralInput::empty(header.clone(), gait.sagittal.clone(), sync.horizon());
        let reference = CartesianRef::empty(header, gait.sagittal.clone());
        Ok(Pipeline {
            footstep,
            sync,
            lateral,
            gait,
            input,
            reference,
            events: TickEvents::default(),
        })
    }

    /// One tick with the commands received during it.
    pub fn tick(&mut self, commands: &[Command]) -> Result<&CartesianRef, PipelineError> {
        self.footstep.next_tick(commands, &mut self.gait, &mut self.events);
        self.sync.preview(&self.gait, &mut self.input)?;
        let cart_table = self.lateral.update(&self.input.window)?;
        compose(&self.input, &cart_table.pattern, &cart_table.compensation, &mut self.reference);
        Ok(&self.reference)
    }

    pub fn gait_state(&self) -> &GaitState {
        &self.gait
    }

    pub fn lateral_input(&self) -> &LateralInput {
        &self.input
    }

    pub fn reference(&self) -> &CartesianRef {
        &self.reference
    }

    /// Acknowledgements and landing of the last tick.
    pub fn events(&self) -> &TickEvents {
        &self.events
    }
}
