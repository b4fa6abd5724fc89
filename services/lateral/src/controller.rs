//! The per-tick preview controller of eq. 12 with its constant gains, on both horizontal
//! axes of the world frame.

use nalgebra::{Complex, Matrix3, RowVector3, Vector3};
use wpg_common::config::LateralParams;
use wpg_common::msgs::{CartTableState, PreviewWindow, ZmpSegment};

use crate::error::LateralError;
use crate::gains::{self, PreviewGains, PreviewProblem};
use crate::lipm::Lipm;

/// Largest relative difference allowed between the KKT and the Riccati gains.
pub const GAIN_AGREEMENT_TOLERANCE: f64 = 1e-9;

/// The read-only part of the controller: model, gains and how they were checked.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewModel {
    problem: PreviewProblem,
    a: Matrix3<f64>,
    b: Vector3<f64>,
    c: RowVector3<f64>,
    gains: PreviewGains,
    /// k_ff_prefix\[i\] = Σ_{j<i} K_ff\[j\], i = 0..=N \[1/s³\].
    k_ff_prefix: Vec<f64>,
    /// k_ff_moment\[i\] = Σ_{j<i} j·K_ff\[j\], i = 0..=N \[1/s³\]: with `k_ff_prefix`, the dot
    /// product of K_ff with a linear ramp in O(1).
    k_ff_moment: Vec<f64>,
    eigenvalues: [Complex<f64>; 3],
    spectral_radius: f64,
    kkt_residual: f64,
    kkt_backward_error: f64,
    gain_agreement: f64,
}

impl PreviewModel {
    /// Build the model of eq. 8-11 from the lateral parameters, the tick period `dt` \[s\] and
    /// the sole → CoM height `h_com` \[m\]; compute the gains of eq. 12 by the KKT route, check
    /// them against the Riccati route (relative [`GAIN_AGREEMENT_TOLERANCE`] on every gain)
    /// and check eq. 13.
    pub fn new(params: &LateralParams, dt: f64, h_com: f64) -> Result<Self, LateralError> {
        let lipm = Lipm { dt, h_com, gravity: params.gravity };
        let horizon = params.horizon as usize;
        let problem = PreviewProblem::new(lipm, params.q_zmp, params.r_jerk, horizon)?;
        let kkt = problem.kkt_gains()?;
        let gain_agreement =
            kkt.gains.check_agreement(&problem.riccati_gains(), GAIN_AGREEMENT_TOLERANCE)?;
        let gains = kkt.gains;
        let spectral_radius = gains::check_stability(&lipm, &gains.k_fb, horizon)?;
        let eigenvalues = gains::closed_loop_eigenvalues(&lipm, &gains.k_fb);
        let mut k_ff_prefix = Vec::with_capacity(horizon + 1);
        let mut k_ff_moment = Vec::with_capacity(horizon + 1);
        k_ff_prefix.push(0.0);
        k_ff_moment.push(0.0);
        let (mut sum, mut moment) = (0.0, 0.0);
        for (j, k) in gains.k_ff.iter().enumerate() {
            sum += k;
            moment += j as f64 * k;
            k_ff_prefix.push(sum);
            k_ff_moment.push(moment);
        }
        Ok(Self {
            problem,
            a: lipm.a(),
            b: lipm.b(),
            c: lipm.c(),
            gains,
            k_ff_prefix,
            k_ff_moment,
            eigenvalues,
            spectral_radius,
            kkt_residual: kkt.residual,
            kkt_backward_error: kkt.backward_error,
            gain_agreement,
        })
    }

    /// The preview problem (model, weights, horizon) of eq. 11.
    pub fn problem(&self) -> &PreviewProblem {
        &self.problem
    }

    /// N, the preview horizon \[samples\].
    pub fn horizon(&self) -> usize {
        self.problem.horizon()
    }

    /// The gains K_fb, K_ff of eq. 12 (from the KKT route).
    pub fn gains(&self) -> &PreviewGains {
        &self.gains
    }

    /// Prefix sums of K_ff: element i is Σ_{j<i} K_ff\[j\], i = 0..=N \[1/s³\].
    pub fn k_ff_prefix(&self) -> &[f64] {
        &self.k_ff_prefix
    }

    /// Eigenvalues of A + B·K_fb (eq. 13).
    pub fn eigenvalues(&self) -> [Complex<f64>; 3] {
        self.eigenvalues
    }

    /// max |λ(A + B·K_fb)| < 1 (eq. 13).
    pub fn spectral_radius(&self) -> f64 {
        self.spectral_radius
    }

    /// Largest relative KKT residual ‖K·z − b‖∞ / ‖b‖∞ of the gain solves.
    pub fn kkt_residual(&self) -> f64 {
        self.kkt_residual
    }

    /// Largest normwise backward error of the gain solves.
    pub fn kkt_backward_error(&self) -> f64 {
        self.kkt_backward_error
    }

    /// Largest relative difference between the KKT and the Riccati gains.
    pub fn gain_agreement(&self) -> f64 {
        self.gain_agreement
    }

    /// K_ff·Y on each axis for a window already checked by [`check_window`], O(number of
    /// segments) \[m/s³\]. A piece over samples o..o+n of the window, from a to b, has samples
    /// a + (b − a)(j + 1)/n, so its share is
    /// a·Σ K\[m\] + (b − a)/n · Σ (m − o + 1)·K\[m\], both sums over m ∈ \[o, o + n), read off the
    /// prefix sums of K_ff and of m·K_ff.
    fn k_ff_dot_segments(&self, segments: &[ZmpSegment]) -> [f64; 2] {
        let (s0, s1) = (&self.k_ff_prefix, &self.k_ff_moment);
        let mut start = 0;
        let mut sum = [0.0; 2];
        for seg in segments {
            let end = start + seg.ticks as usize;
            let k = s0[end] - s0[start];
            let ramp = (s1[end] - s1[start]) - (start as f64 - 1.0) * k;
            let n = f64::from(seg.ticks.max(1));
            for (axis, total) in sum.iter_mut().enumerate() {
                let (a, b) = (seg.start[axis], seg.end[axis]);
                *total += a * k + (b - a) / n * ramp;
            }
            start = end;
        }
        sum
    }

    /// Apply eq. 12 on each axis with the preview terms `jerk_ff` \[m/s³\], advance `x` by
    /// eq. 8, and write the state reached into `out`.
    fn advance(
        &self,
        x: &mut [Vector3<f64>; 2],
        jerk_ff: [f64; 2],
        zmp_ref: [f64; 2],
    ) -> CartTableState {
        let k = &self.gains.k_fb;
        let jerk_fb = x.map(|x| k[0] * x[0] + k[1] * x[1] + k[2] * x[2]);
        advance(&self.a, &self.b, &self.c, x, jerk_fb, jerk_ff, zmp_ref)
    }
}

/// x ← A·x + B·u on each axis with u = `jerk_fb` + `jerk_ff` \[m/s³\]; the state it reaches.
pub(crate) fn advance(
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    c: &RowVector3<f64>,
    x: &mut [Vector3<f64>; 2],
    jerk_fb: [f64; 2],
    jerk_ff: [f64; 2],
    zmp_ref: [f64; 2],
) -> CartTableState {
    let mut out = CartTableState { zmp_ref, jerk_fb, jerk_ff, ..CartTableState::default() };
    for axis in 0..2 {
        let jerk = jerk_fb[axis] + jerk_ff[axis];
        let xa = &mut x[axis];
        *xa = a * *xa + b * jerk;
        out.com[axis] = xa[0];
        out.com_vel[axis] = xa[1];
        out.com_acc[axis] = xa[2];
        out.zmp[axis] = (c * *xa)[0];
        out.jerk[axis] = jerk;
    }
    out
}

/// Check a preview window against the horizon N: declared horizon N, segment lengths summing
/// to exactly N (the compensation's too, unless it is empty), every value finite. Returns
/// Y_ref\[0\], the first sample, world xy \[m\].
pub fn check_window(window: &PreviewWindow, horizon: usize) -> Result<[f64; 2], LateralError> {
    if window.horizon as usize != horizon {
        return Err(LateralError::WindowHorizon { declared: window.horizon, expected: horizon });
    }
    check_pieces(&window.segments, horizon)?;
    if !window.compensation.is_empty() {
        check_pieces(&window.compensation, horizon)?;
    }
    // `covered` = N ≥ 1, so a non-empty segment exists.
    Ok(window.segments.iter().find(|s| s.ticks > 0).map_or([0.0; 2], |s| s.sample(0)))
}

/// Pieces covering exactly `horizon` samples with finite values.
fn check_pieces(pieces: &[ZmpSegment], horizon: usize) -> Result<(), LateralError> {
    let covered: u64 = pieces.iter().map(|s| u64::from(s.ticks)).sum();
    if covered != horizon as u64 {
        return Err(LateralError::WindowLength { covered, expected: horizon });
    }
    for (index, s) in pieces.iter().enumerate() {
        if let Some(&value) = s.start.iter().chain(&s.end).find(|v| !v.is_finite()) {
            return Err(LateralError::NonFiniteReference { index, value });
        }
    }
    Ok(())
}

/// The two stages' states after one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreviewOutput {
    /// First stage: the cart-table CoM pattern tracking the ZMP plan.
    pub pattern: CartTableState,
    /// Second stage: the CoM offset whose cart-table ZMP tracks minus the predicted
    /// whole-body ZMP error (zero when the window has no compensation).
    pub compensation: CartTableState,
}

/// The preview controller (sec. 4) on both horizontal world axes: constant gains of eq. 12
/// (read-only model, shared by the axes: the LIPM is isotropic, so in a fixed frame the two
/// axes are exactly decoupled) and the cart-table state x = \[c, ċ, c̈\] of each axis
/// (mutable). The state is never sensed: it is integrated from its own input (sec. 4, "the
/// state vector x is not updated with the real state").
///
/// The paper runs this controller on the lateral axis of the walking direction only. Here the
/// lateral axis tracks the sole centres as in the paper, and the sagittal axis the template's
/// own ZMP; in a fixed world frame this stays exact while the robot turns, where the
/// walking-direction frame rotates and couples the axes.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewController {
    model: PreviewModel,
    /// x = \[c \[m\], ċ \[m/s\], c̈ \[m/s²\]\] for world x (index 0) and y (index 1).
    x: [Vector3<f64>; 2],
    /// The second stage's state (Kajita et al. 2003's ZMP compensation): the CoM offset δ,
    /// its rate and acceleration, per axis, driven by the same gains towards the cart-table
    /// ZMP −e that cancels the predicted whole-body ZMP error e.
    x_comp: [Vector3<f64>; 2],
}

impl PreviewController {
    /// A controller at rest with its CoM at world xy `com0` \[m\]; see [`PreviewModel::new`] for
    /// the gain computation and checks (`dt` \[s\], `h_com` sole → CoM height \[m\]).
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
        let x = com0.map(|c| Vector3::new(c, 0.0, 0.0));
        let x_comp = [Vector3::zeros(); 2];
        Ok(Self { model: PreviewModel::new(params, dt, h_com)?, x, x_comp })
    }

    /// The read-only model and gains.
    pub fn model(&self) -> &PreviewModel {
        &self.model
    }

    /// The current state of each axis \[c \[m\], ċ \[m/s\], c̈ \[m/s²\]\], of the first stage
    /// and of the compensation.
    pub fn state(&self) -> ([[f64; 3]; 2], [[f64; 3]; 2]) {
        let of = |x: &[Vector3<f64>; 2]| x.map(|x| [x[0], x[1], x[2]]);
        (of(&self.x), of(&self.x_comp))
    }

    /// Resume from a state published earlier (a restarted service picks up its last output):
    /// the first stage's and the compensation's. A non-finite state is refused and the
    /// current one kept.
    pub fn set_state(
        &mut self,
        pattern: [[f64; 3]; 2],
        compensation: [[f64; 3]; 2],
    ) -> Result<(), LateralError> {
        if let Some(&value) = pattern.iter().chain(&compensation).flatten().find(|v| !v.is_finite())
        {
            return Err(LateralError::InvalidParameter {
                name: "state",
                value,
                requirement: "finite",
            });
        }
        self.x = pattern.map(Vector3::from);
        self.x_comp = compensation.map(Vector3::from);
        Ok(())
    }

    /// One tick: u = K_fb·x + K_ff·Y_ref (eq. 12) on each axis, K_ff·Y_ref evaluated from the
    /// window's pieces through prefix sums of K_ff (O(segments)), then x ← A·x + B·u (eq. 8);
    /// the same for the compensation stage with Y_ref = −e. A malformed window (see
    /// [`check_window`]) is refused and leaves the state untouched. Allocates nothing.
    pub fn update(&mut self, window: &PreviewWindow) -> Result<PreviewOutput, LateralError> {
        let zmp_ref = check_window(window, self.model.horizon())?;
        let jerk_ff = self.model.k_ff_dot_segments(&window.segments);
        let pattern = self.model.advance(&mut self.x, jerk_ff, zmp_ref);
        let e_ff = self.model.k_ff_dot_segments(&window.compensation);
        let e0 = window.compensation.first().map_or([0.0; 2], |s| s.sample(0));
        let compensation = self.model.advance(&mut self.x_comp, e_ff.map(|v| -v), e0.map(|v| -v));
        Ok(PreviewOutput { pattern, compensation })
    }

    /// The same tick from the N samples Y_ref\[0..N\] (world xy) \[m\] by a plain dot product
    /// K_ff·Y_ref. A wrong length or a non-finite sample is refused and leaves the state
    /// untouched.
    pub fn update_dense(&mut self, y_ref: &[[f64; 2]]) -> Result<CartTableState, LateralError> {
        let horizon = self.model.horizon();
        if y_ref.len() != horizon {
            return Err(LateralError::WindowLength {
                covered: y_ref.len() as u64,
                expected: horizon,
            });
        }
        for (index, y) in y_ref.iter().enumerate() {
            if let Some(&value) = y.iter().find(|v| !v.is_finite()) {
                return Err(LateralError::NonFiniteReference { index, value });
            }
        }
        let k = &self.model.gains.k_ff;
        let jerk_ff = [0, 1].map(|axis| k.iter().zip(y_ref).map(|(k, y)| k * y[axis]).sum());
        Ok(self.model.advance(&mut self.x, jerk_ff, y_ref[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference code's parameters (docs/reference-code.md §2): Q = 1e5, R = 1, N = 200.
    pub(crate) fn params(horizon: u32) -> LateralParams {
        LateralParams { horizon, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.8 }
    }

    fn controller(y0: f64) -> PreviewController {
        PreviewController::new(&params(200), 0.01, 0.887, [0.0, y0]).unwrap()
    }

    /// A window of pieces (start, end, ticks) on the y axis, x = 0.
    fn window(segments: &[(f64, f64, u32)]) -> PreviewWindow {
        let segments = segments
            .iter()
            .map(|&(a, b, ticks)| ZmpSegment { start: [0.0, a], end: [0.0, b], ticks })
            .collect();
        PreviewWindow { segments, compensation: Vec::new(), horizon: 200 }
    }

    /// Constant pieces (value, ticks) on the y axis.
    fn steps(segments: &[(f64, u32)]) -> PreviewWindow {
        window(&segments.iter().map(|&(v, t)| (v, v, t)).collect::<Vec<_>>())
    }

    /// A deterministic pseudo-random sequence in \[0, 1) (64-bit LCG, top 53 bits).
    fn lcg(seed: &mut u64) -> f64 {
        *seed =
            seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn prefix_sum_evaluation_equals_the_dense_dot_product() {
        let model = controller(0.0).model;
        let mut seed = 7;
        for _ in 0..500 {
            let mut segments = Vec::new();
            let mut left = 200u32;
            while left > 0 {
                let ticks = ((lcg(&mut seed) * 60.0) as u32).min(left);
                let mut p = || 0.4 * lcg(&mut seed) - 0.2;
                segments.push(ZmpSegment { start: [p(), p()], end: [p(), p()], ticks });
                left -= ticks;
            }
            let w = PreviewWindow { segments, compensation: Vec::new(), horizon: 200 };
            check_window(&w, 200).unwrap();
            let samples = w.samples();
            let fast = model.k_ff_dot_segments(&w.segments);
            for (axis, fast) in fast.iter().enumerate() {
                let dense: f64 =
                    model.gains.k_ff.iter().zip(&samples).map(|(k, y)| k * y[axis]).sum();
                assert!((fast - dense).abs() < 1e-11, "{fast} vs {dense}");
            }
        }
    }

    #[test]
    fn segment_and_dense_updates_give_the_same_trajectory() {
        let (mut a, mut b) = (controller(0.02), controller(0.02));
        for tick in 0..300u32 {
            // A window sliding over alternating 40-tick footholds ±0.1 m, each entered by an
            // 8-tick ramp.
            let phase = tick % 40;
            let side = if (tick / 40) % 2 == 0 { 0.1 } else { -0.1 };
            let mut segs = vec![(side, side, 40 - phase)];
            let mut covered = 40 - phase;
            let mut v = -side;
            while covered < 200 {
                let ramp = 8.min(200 - covered);
                segs.push((-v, -v + 2.0 * v * f64::from(ramp) / 8.0, ramp));
                covered += ramp;
                let len = 32.min(200 - covered);
                if len > 0 {
                    segs.push((v, v, len));
                }
                covered += len;
                v = -v;
            }
            let w = window(&segs);
            let sa = a.update(&w).unwrap().pattern;
            let sb = b.update_dense(&w.samples()).unwrap();
            assert!((sa.jerk_ff[1] - sb.jerk_ff[1]).abs() < 1e-11, "tick {tick}");
            assert!((sa.com[1] - sb.com[1]).abs() < 1e-13, "tick {tick}");
            assert_eq!(sa.zmp_ref[1], side);
            assert_eq!(sa.com[0], 0.0);
        }
    }

    #[test]
    fn a_ramp_at_constant_speed_is_tracked_exactly_with_zero_jerk() {
        // The compass walker's steady sagittal motion: CoM = ZMP moving at 0.35 m/s. With the
        // state on that ramp, eq. 11's optimum is u = 0 (zero cost), so K_fb·x + K_ff·Y = 0.
        let v = 0.35;
        let dt = 0.01;
        let mut c = PreviewController::new(&params(200), dt, 0.887, [0.0; 2]).unwrap();
        c.set_state([[0.0, v, 0.0], [0.0; 3]], [[0.0; 3]; 2]).unwrap();
        let w = PreviewWindow {
            segments: vec![ZmpSegment {
                start: [0.0, 0.0],
                end: [v * 200.0 * dt, 0.0],
                ticks: 200,
            }],
            compensation: Vec::new(),
            horizon: 200,
        };
        let s = c.update(&w).unwrap().pattern;
        assert!(s.jerk[0].abs() < 1e-9, "{s:?}");
        assert!((s.com[0] - v * dt).abs() < 1e-12 && (s.zmp[0] - v * dt).abs() < 1e-12);
    }

    #[test]
    fn malformed_windows_are_refused_and_leave_the_state_untouched() {
        let mut c = controller(0.01);
        c.update(&steps(&[(0.1, 200)])).unwrap();
        let before = c.state();
        assert_eq!(
            c.update(&steps(&[(0.1, 100), (-0.1, 99)])),
            Err(LateralError::WindowLength { covered: 199, expected: 200 })
        );
        assert_eq!(
            c.update(&steps(&[(0.1, 100), (-0.1, 101)])),
            Err(LateralError::WindowLength { covered: 201, expected: 200 })
        );
        assert_eq!(
            c.update(&PreviewWindow { segments: vec![], compensation: vec![], horizon: 200 }),
            Err(LateralError::WindowLength { covered: 0, expected: 200 })
        );
        let overflow = steps(&[(0.1, u32::MAX), (0.1, u32::MAX), (0.1, 202)]);
        assert!(matches!(c.update(&overflow), Err(LateralError::WindowLength { .. })));
        let nan = c.update(&window(&[(0.1, 0.1, 100), (0.1, f64::NAN, 100)]));
        assert!(matches!(nan, Err(LateralError::NonFiniteReference { index: 1, .. })));
        let inf = c.update(&steps(&[(f64::INFINITY, 0), (0.1, 200)]));
        assert!(matches!(inf, Err(LateralError::NonFiniteReference { index: 0, .. })));
        let declared = PreviewWindow { horizon: 150, ..steps(&[(0.1, 200)]) };
        assert_eq!(
            c.update(&declared),
            Err(LateralError::WindowHorizon { declared: 150, expected: 200 })
        );
        assert_eq!(
            c.update_dense(&[[0.0, 0.1]; 199]),
            Err(LateralError::WindowLength { covered: 199, expected: 200 })
        );
        let mut y = [[0.0, 0.1]; 200];
        y[150][0] = f64::NAN;
        assert!(matches!(
            c.update_dense(&y),
            Err(LateralError::NonFiniteReference { index: 150, .. })
        ));
        assert_eq!(c.state(), before);
        // A zero-length first segment is legal; Y_ref[0] is the first sample's value.
        let s = c.update(&steps(&[(0.3, 0), (0.1, 200)])).unwrap().pattern;
        assert_eq!(s.zmp_ref, [0.0, 0.1]);
        assert_ne!(c.state(), before);
    }

    #[test]
    fn constant_reference_is_tracked_without_offset() {
        let mut c = controller(0.0);
        let w = steps(&[(0.05, 200)]);
        let mut last = None;
        for _ in 0..1000 {
            last = Some(c.update(&w).unwrap().pattern);
        }
        let s = last.unwrap();
        assert!((s.com[1] - 0.05).abs() < 1e-9, "y = {}", s.com[1]);
        assert!(s.com_vel[1].abs() < 1e-8 && s.com_acc[1].abs() < 1e-7, "{s:?}");
        assert!((s.zmp[1] - 0.05).abs() < 1e-9 && s.jerk[1].abs() < 1e-6, "{s:?}");
        assert_eq!(s.zmp_ref, [0.0, 0.05]);
        assert!((s.jerk[1] - (s.jerk_fb[1] + s.jerk_ff[1])).abs() < 1e-12);
        assert_eq!((s.com[0], s.jerk[0]), (0.0, 0.0));
    }

    #[test]
    fn default_horizon_is_stable_and_short_ones_are_refused() {
        let c = controller(0.0);
        let rho = c.model().spectral_radius();
        assert!(rho < 1.0 && (rho - 0.969).abs() < 5e-4, "{rho}");
        // With Q = 1e5, R = 1, T = 0.01, h_com = 0.887 the loop is unstable for every
        // N ≤ 112 (eq. 11 has no terminal cost): N = 112 gives |λ| ≈ 1.00092, N = 113 0.99983.
        match PreviewController::new(&params(112), 0.01, 0.887, [0.0; 2]) {
            Err(e @ LateralError::Unstable { magnitude, horizon: 112 }) => {
                assert!((magnitude - 1.00092).abs() < 1e-5, "{magnitude}");
                assert!(e.to_string().contains("lengthen the horizon"), "{e}");
            }
            other => panic!("expected Unstable, got {other:?}"),
        }
        let rho_113 = PreviewController::new(&params(113), 0.01, 0.887, [0.0; 2])
            .unwrap()
            .model()
            .spectral_radius();
        assert!((rho_113 - 0.99983).abs() < 1e-5, "{rho_113}");
        assert!(matches!(
            PreviewController::new(&params(1), 0.01, 0.887, [0.0; 2]),
            Err(LateralError::Unstable { horizon: 1, .. })
        ));
        assert!(matches!(
            PreviewController::new(&params(200), 0.01, 0.887, [0.0, f64::NAN]),
            Err(LateralError::InvalidParameter { name: "com0", .. })
        ));
    }
}
