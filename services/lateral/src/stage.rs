//! The lateral plane as a pipeline stage (`wpg_common::stage`): the preview window of a tick
//! in, one preview-control update (eq. 12) and the composed Cartesian reference out. A
//! restarted instance takes the cart-table states back from its last published reference.

use wpg_common::keys::{self, Service, Topic};
use wpg_common::msgs::{
    CartTableState, CartesianRef, Header, LateralInput, SagittalState, Snapshot,
};
use wpg_common::stage::{Stage, StageError, StageIo};

use crate::{PreviewController, compose};

/// The lateral service's stage.
pub struct LateralStage {
    controller: PreviewController,
    robot: String,
    dt: f64,
}

impl LateralStage {
    pub fn new(robot: &str, dt: f64, controller: PreviewController) -> Self {
        LateralStage { controller, robot: robot.to_owned(), dt }
    }

    pub fn controller(&self) -> &PreviewController {
        &self.controller
    }
}

/// A stage's cart-table state \[c, ċ, c̈\] per world axis.
fn cart_state(c: &CartTableState) -> [[f64; 3]; 2] {
    [0, 1].map(|a| [c.com[a], c.com_vel[a], c.com_acc[a]])
}

impl Stage for LateralStage {
    type Input = LateralInput;
    type Output = CartesianRef;
    const SERVICE: Service = Service::Lateral;
    const INPUT: Topic = keys::PREVIEW;
    const OUTPUT: Topic = keys::REFERENCE;

    fn empty_output(&self) -> CartesianRef {
        CartesianRef::empty(Header::new(&self.robot, 0, self.dt, 0), SagittalState::default())
    }

    fn step(
        &mut self,
        input: &LateralInput,
        _io: &mut StageIo,
        out: &mut CartesianRef,
    ) -> Result<(), StageError> {
        let update =
            self.controller.update(&input.window).map_err(|e| StageError(e.to_string()))?;
        compose(input, &update.pattern, &update.compensation, out);
        Ok(())
    }

    fn resume(&mut self, last: &CartesianRef, _: Option<&Snapshot>) -> Result<u64, StageError> {
        self.controller
            .set_state(cart_state(&last.cart_table), cart_state(&last.compensation))
            .map_err(|e| StageError(e.to_string()))?;
        Ok(last.header.tick)
    }
}
