//! Typed errors of the lateral plane.

use thiserror::Error;

/// Everything that can go wrong building or running the preview controller.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum LateralError {
    /// A model or weight parameter, or the initial position, is out of its domain.
    #[error("lateral parameter {name} = {value} is invalid: it must be {requirement}")]
    InvalidParameter { name: &'static str, value: f64, requirement: &'static str },

    /// Eq. 13 fails: the closed loop A + B·K_fb has an eigenvalue on or outside the unit circle.
    #[error(
        "closed-loop eigenvalue |λ| = {magnitude:.6} ≥ 1 (eq. 13) with a preview horizon of \
         N = {horizon} samples: lengthen the horizon so more of the future ZMP reference is fed \
         to the controller"
    )]
    Unstable { magnitude: f64, horizon: usize },

    /// The sparse KKT system of eq. 11 could not be assembled or LU-factored.
    #[error("KKT system of eq. 11 (N = {horizon}): {reason}")]
    Factorisation { horizon: usize, reason: String },

    /// The KKT solves left a normwise backward error ‖K·z − b‖∞ / (‖K‖∞·‖z‖∞ + ‖b‖∞) above
    /// the tolerance (a numerically singular or unstable factorisation).
    #[error(
        "KKT system of eq. 11 (N = {horizon}): backward error {backward_error:e} > {tolerance:e}"
    )]
    Residual { horizon: usize, backward_error: f64, tolerance: f64 },

    /// The KKT route and the Riccati route gave different gains.
    #[error(
        "preview gain {gain}: KKT gives {kkt}, Riccati gives {riccati} (relative difference \
         {relative:e} > {tolerance:e})"
    )]
    GainMismatch { gain: String, kkt: f64, riccati: f64, relative: f64, tolerance: f64 },

    /// A preview window whose declared horizon is not the controller's N.
    #[error(
        "preview window declares a horizon of {declared} samples, the controller has N = {expected}"
    )]
    WindowHorizon { declared: u32, expected: usize },

    /// A preview window whose segment lengths do not add up to N samples.
    #[error("preview window segments cover {covered} samples, the controller needs N = {expected}")]
    WindowLength { covered: u64, expected: usize },

    /// A non-finite ZMP reference value \[m\].
    #[error("preview window sample or segment {index} has the non-finite ZMP reference {value}")]
    NonFiniteReference { index: usize, value: f64 },
}
