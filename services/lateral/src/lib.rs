//! Lateral plane of the hybrid walking pattern generator (Ruscelli et al. 2021, sec. 4): ZMP
//! preview control on the cart-table / LIPM model, and the composition of its CoM with the
//! sagittal reference into the tick's Cartesian reference.
//!
//! - [`Lipm`]: the model of eq. 6-10, state x = \[y, ẏ, ÿ\], input the jerk u, ZOH period T.
//! - [`PreviewProblem`]: the finite-horizon problem of eq. 11 and its constant gains K_fb,
//!   K_ff of eq. 12, by the paper's sparse KKT route ([`PreviewProblem::kkt_gains`], faer's
//!   sparse LU) and by a backward Riccati recursion ([`PreviewProblem::riccati_gains`]).
//! - [`PreviewController`]: the per-tick law u = K_fb·x + K_ff·Y_ref on a piecewise-constant
//!   [`PreviewWindow`](wpg_common::msgs::PreviewWindow), O(segments), allocation-free; refuses
//!   to start when the gains of the two routes disagree or eq. 13 fails.
//! - [`ResolvingController`]: the paper's procedure taken literally (assemble, factor and solve
//!   the KKT system every tick), the benchmark baseline.
//! - [`compose()`]: the lateral stage's output, the controller's CoM (cart-table pattern plus
//!   compensation) with the sagittal feet and waist yaw as a `CartesianRef` for the IK.
//!
//! Indexing of eq. 11 (it reproduces docs/reference-code.md §12): window sample Y\[i\] is compared
//! with C·x_{t+1+i}, the ZMP of the state i+1 ticks after this tick's jerk u_t, so sample 0 is
//! the reference for the state this tick produces.
//!
//! Where we differ from the paper: Q and R are weighted separately (the paper writes r = R/Q,
//! which gives the same minimiser); the KKT matrix is equilibrated before its LU (see
//! `KktFactor`), which the paper does not mention.

mod baseline;
mod compose;
mod controller;
mod error;
mod gains;
mod lipm;
mod stage;

pub use baseline::ResolvingController;
pub use compose::compose;
pub use controller::{
    GAIN_AGREEMENT_TOLERANCE, PreviewController, PreviewModel, PreviewOutput, check_window,
};
pub use error::LateralError;
pub use gains::{
    KKT_BACKWARD_ERROR_TOLERANCE, KktGains, PreviewGains, PreviewProblem, check_stability,
    closed_loop_eigenvalues, relative_difference,
};
pub use lipm::Lipm;
pub use stage::LateralStage;
