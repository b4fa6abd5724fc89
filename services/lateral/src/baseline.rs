//! The paper's procedure taken literally, as a benchmark baseline: every tick, assemble the KKT
//! system of eq. 11 for the current state and window, factor it with the sparse LU, solve it
//! and apply u_t (sec. 4). Same output as [`crate::PreviewController`], far more work per tick.

use faer::Mat;
use nalgebra::Vector3;
use wpg_common::config::LateralParams;
use wpg_common::msgs::{CartTableState, PreviewWindow};

use crate::controller::{advance, check_window};
use crate::error::LateralError;
use crate::gains::{KktFactor, KktLayout, PreviewProblem};
use crate::lipm::Lipm;

/// Receding-horizon control by re-solving eq. 11 every tick (no precomputed gains, no eq. 13
/// check). Allocates and factors per tick: a baseline to time against, not for production.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvingController {
    problem: PreviewProblem,
    /// x = \[c \[m\], ċ \[m/s\], c̈ \[m/s²\]\] for world x (index 0) and y (index 1).
    x: [Vector3<f64>; 2],
}

impl ResolvingController {
    /// A controller at rest with its CoM at world xy `com0` \[m\] (`dt` \[s\], `h_com` sole →
    /// CoM height \[m\]).
    pub fn new(
        params: &LateralParams,
        dt: f64,
        h_com: f64,
        com0: [f64; 2],
    ) -> Result<Self, LateralError> {
        if let Some(&value) = com0.iter().find(|v| !v.is_finite()) {
            return Err(LateralError::InvalidParameter {
                name: "com0",
                value,
                requirement: "finite",
            });
        }
        let lipm = Lipm { dt, h_com, gravity: params.gravity };
        let problem =
            PreviewProblem::new(lipm, params.q_zmp, params.r_jerk, params.horizon as usize)?;
        Ok(Self { problem, x: com0.map(|c| Vector3::new(c, 0.0, 0.0)) })
    }

    /// The current state of each axis \[c \[m\], ċ \[m/s\], c̈ \[m/s²\]\].
    pub fn state(&self) -> [[f64; 3]; 2] {
        self.x.map(|x| [x[0], x[1], x[2]])
    }

    /// One tick: assemble and factor the KKT system, solve it for this tick's x_t and Y_ref
    /// of both axes (four right-hand sides, so the feedback and preview parts of u_t are
    /// reported apart as in [`CartTableState`]), apply u_t and integrate x (eq. 8). A
    /// malformed window is refused and leaves the state untouched.
    pub fn update(&mut self, window: &PreviewWindow) -> Result<CartTableState, LateralError> {
        let n = self.problem.horizon();
        let zmp_ref = check_window(window, n)?;
        let kkt = KktFactor::new(&self.problem)?;
        let layout = KktLayout::new(n);
        // Columns: state of x, state of y, reference of x, reference of y.
        let mut rhs = Mat::<f64>::zeros(layout.dim(), 4);
        for axis in 0..2 {
            self.problem.add_state_rhs(&self.x[axis], rhs.col_mut(axis));
        }
        let mut i = 0;
        for s in &window.segments {
            for j in 0..s.ticks {
                for (axis, p) in s.sample(j).into_iter().enumerate() {
                    self.problem.add_reference_rhs(i, p, rhs.col_mut(2 + axis));
                }
                i += 1;
            }
        }
        kkt.solve_in_place(rhs.as_mut())?;
        let lipm = self.problem.lipm();
        let u = |col: usize| rhs[(layout.u(0), col)];
        let (jerk_fb, jerk_ff) = ([u(0), u(1)], [u(2), u(3)]);
        Ok(advance(&lipm.a(), &lipm.b(), &lipm.c(), &mut self.x, jerk_fb, jerk_ff, zmp_ref))
    }
}
