//! The paper's procedure taken literally, as a benchmark baseline: every tick, assemble the KKT
//! system of eq. 11 for the current state and window, factor it with the sparse LU, solve it
//! and apply u_t (sec. 4). Same output as [`crate::PreviewController`], far more work per tick.

use faer::Mat;
use nalgebra::Vector3;
use wpg_common::config::LateralParams;
use wpg_common::msgs::{LateralState, PreviewWindow};

use crate::controller::{advance, check_window};
use crate::error::LateralError;
use crate::gains::{KktFactor, KktLayout, PreviewProblem};
use crate::lipm::Lipm;

/// Receding-horizon control by re-solving eq. 11 every tick (no precomputed gains, no eq. 13
/// check). Allocates and factors per tick: a baseline to time against, not for production.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvingController {
    problem: PreviewProblem,
    /// x = [y [m], ẏ [m/s], ÿ [m/s²]].
    x: Vector3<f64>,
}

impl ResolvingController {
    /// A controller at rest at lateral position `y0` [m] (`dt` [s], `h_com` sole → CoM
    /// height [m]).
    pub fn new(params: &LateralParams, dt: f64, h_com: f64, y0: f64) -> Result<Self, LateralError> {
        if !y0.is_finite() {
            return Err(LateralError::InvalidParameter {
                name: "y0",
                value: y0,
                requirement: "finite",
            });
        }
        let lipm = Lipm { dt, h_com, gravity: params.gravity };
        let problem =
            PreviewProblem::new(lipm, params.q_zmp, params.r_jerk, params.horizon as usize)?;
        Ok(Self { problem, x: Vector3::new(y0, 0.0, 0.0) })
    }

    /// The current state [y [m], ẏ [m/s], ÿ [m/s²]].
    pub fn state(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    /// One tick: assemble and factor the KKT system, solve it for this tick's x_t and Y_ref
    /// (two right-hand sides, so the feedback and preview parts of u_t are reported apart as
    /// in [`LateralState`]), apply u_t and integrate x (eq. 8). A malformed window is refused
    /// and leaves the state untouched.
    pub fn update(&mut self, window: &PreviewWindow) -> Result<LateralState, LateralError> {
        let n = self.problem.horizon();
        let zmp_ref = check_window(window, n)?;
        let kkt = KktFactor::new(&self.problem)?;
        let layout = KktLayout::new(n);
        let mut rhs = Mat::<f64>::zeros(layout.dim(), 2);
        self.problem.add_state_rhs(&self.x, rhs.col_mut(0));
        let mut i = 0;
        for s in &window.segments {
            for _ in 0..s.ticks {
                self.problem.add_reference_rhs(i, s.zmp, rhs.col_mut(1));
                i += 1;
            }
        }
        kkt.solve_in_place(rhs.as_mut())?;
        let lipm = self.problem.lipm();
        let (jerk_fb, jerk_ff) = (rhs[(layout.u(0), 0)], rhs[(layout.u(0), 1)]);
        Ok(advance(&lipm.a(), &lipm.b(), &lipm.c(), &mut self.x, jerk_fb, jerk_ff, zmp_ref))
    }
}
