//! The per-tick preview controller of eq. 12 with its constant gains.

use nalgebra::{Complex, Matrix3, RowVector3, Vector3};
use wpg_common::config::LateralParams;
use wpg_common::msgs::{LateralState, PreviewWindow, ZmpSegment};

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
    /// k_ff_prefix[i] = Σ_{j<i} K_ff[j], i = 0..=N [1/s³].
    k_ff_prefix: Vec<f64>,
    eigenvalues: [Complex<f64>; 3],
    spectral_radius: f64,
    kkt_residual: f64,
    kkt_backward_error: f64,
    gain_agreement: f64,
}

impl PreviewModel {
    /// Build the model of eq. 8-11 from the lateral parameters, the tick period `dt` [s] and
    /// the sole → CoM height `h_com` [m]; compute the gains of eq. 12 by the KKT route, check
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
        k_ff_prefix.push(0.0);
        let mut sum = 0.0;
        for k in &gains.k_ff {
            sum += k;
            k_ff_prefix.push(sum);
        }
        Ok(Self {
            problem,
            a: lipm.a(),
            b: lipm.b(),
            c: lipm.c(),
            gains,
            k_ff_prefix,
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

    /// N, the preview horizon [samples].
    pub fn horizon(&self) -> usize {
        self.problem.horizon()
    }

    /// The gains K_fb, K_ff of eq. 12 (from the KKT route).
    pub fn gains(&self) -> &PreviewGains {
        &self.gains
    }

    /// Prefix sums of K_ff: element i is Σ_{j<i} K_ff[j], i = 0..=N [1/s³].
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

    /// K_ff·Y for a window already checked by [`check_window`]: Σ over segments of
    /// zmp·(prefix[end] − prefix[start]), O(number of segments) [m/s³].
    fn k_ff_dot_segments(&self, segments: &[ZmpSegment]) -> f64 {
        let mut start = 0;
        let mut sum = 0.0;
        for s in segments {
            let end = start + s.ticks as usize;
            sum += s.zmp * (self.k_ff_prefix[end] - self.k_ff_prefix[start]);
            start = end;
        }
        sum
    }

    /// Apply eq. 12 with the preview term `jerk_ff` [m/s³] and advance `x` by eq. 8.
    fn advance(&self, x: &mut Vector3<f64>, jerk_ff: f64, zmp_ref: f64) -> LateralState {
        let k = &self.gains.k_fb;
        let jerk_fb = k[0] * x[0] + k[1] * x[1] + k[2] * x[2];
        advance(&self.a, &self.b, &self.c, x, jerk_fb, jerk_ff, zmp_ref)
    }
}

/// x ← A·x + B·u with u = `jerk_fb` + `jerk_ff` [m/s³]; the state it reaches.
pub(crate) fn advance(
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    c: &RowVector3<f64>,
    x: &mut Vector3<f64>,
    jerk_fb: f64,
    jerk_ff: f64,
    zmp_ref: f64,
) -> LateralState {
    let jerk = jerk_fb + jerk_ff;
    *x = a * *x + b * jerk;
    LateralState {
        y: x[0],
        y_vel: x[1],
        y_acc: x[2],
        zmp: (c * *x)[0],
        zmp_ref,
        jerk,
        jerk_fb,
        jerk_ff,
    }
}

/// Check a preview window against the horizon N: declared horizon N, segment lengths summing
/// to exactly N, every value finite. Returns Y_ref[0], the value of the first non-empty
/// segment [m].
pub fn check_window(window: &PreviewWindow, horizon: usize) -> Result<f64, LateralError> {
    if window.horizon as usize != horizon {
        return Err(LateralError::WindowHorizon { declared: window.horizon, expected: horizon });
    }
    let covered: u64 = window.segments.iter().map(|s| u64::from(s.ticks)).sum();
    if covered != horizon as u64 {
        return Err(LateralError::WindowLength { covered, expected: horizon });
    }
    if let Some((index, s)) = window.segments.iter().enumerate().find(|(_, s)| !s.zmp.is_finite()) {
        return Err(LateralError::NonFiniteReference { index, value: s.zmp });
    }
    // `covered` = N ≥ 1, so a non-empty segment exists.
    Ok(window.segments.iter().find(|s| s.ticks > 0).map_or(0.0, |s| s.zmp))
}

/// The lateral preview controller (sec. 4): constant gains of eq. 12 (read-only model) and the
/// cart-table state x = [y, ẏ, ÿ] (mutable). The state is never sensed: it is integrated
/// from its own input (sec. 4, "the state vector x is not updated with the real state").
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewController {
    model: PreviewModel,
    /// x = [y [m], ẏ [m/s], ÿ [m/s²]].
    x: Vector3<f64>,
}

impl PreviewController {
    /// A controller at rest at lateral position `y0` [m]; see [`PreviewModel::new`] for the
    /// gain computation and checks (`dt` [s], `h_com` sole → CoM height [m]).
    pub fn new(params: &LateralParams, dt: f64, h_com: f64, y0: f64) -> Result<Self, LateralError> {
        if !y0.is_finite() {
            return Err(LateralError::InvalidParameter {
                name: "y0",
                value: y0,
                requirement: "finite",
            });
        }
        Ok(Self { model: PreviewModel::new(params, dt, h_com)?, x: Vector3::new(y0, 0.0, 0.0) })
    }

    /// The read-only model and gains.
    pub fn model(&self) -> &PreviewModel {
        &self.model
    }

    /// The current state [y [m], ẏ [m/s], ÿ [m/s²]].
    pub fn state(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    /// Resume from a state published earlier (a restarted service picks up its last output).
    /// A non-finite state is refused and the current one kept.
    pub fn set_state(&mut self, x: [f64; 3]) -> Result<(), LateralError> {
        if let Some(&value) = x.iter().find(|v| !v.is_finite()) {
            return Err(LateralError::InvalidParameter {
                name: "state",
                value,
                requirement: "finite",
            });
        }
        self.x = Vector3::from(x);
        Ok(())
    }

    /// One tick: u = K_fb·x + K_ff·Y_ref (eq. 12) with K_ff·Y_ref evaluated from the window's
    /// segments through the prefix sums of K_ff (O(segments)), then x ← A·x + B·u (eq. 8).
    /// A malformed window (see [`check_window`]) is refused and leaves the state untouched.
    /// Allocates nothing.
    pub fn update(&mut self, window: &PreviewWindow) -> Result<LateralState, LateralError> {
        let zmp_ref = check_window(window, self.model.horizon())?;
        let jerk_ff = self.model.k_ff_dot_segments(&window.segments);
        Ok(self.model.advance(&mut self.x, jerk_ff, zmp_ref))
    }

    /// The same tick from the N samples Y_ref[0..N] [m] by a plain dot product K_ff·Y_ref.
    /// A wrong length or a non-finite sample is refused and leaves the state untouched.
    pub fn update_dense(&mut self, y_ref: &[f64]) -> Result<LateralState, LateralError> {
        let horizon = self.model.horizon();
        if y_ref.len() != horizon {
            return Err(LateralError::WindowLength {
                covered: y_ref.len() as u64,
                expected: horizon,
            });
        }
        if let Some((index, &value)) = y_ref.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(LateralError::NonFiniteReference { index, value });
        }
        let jerk_ff = self.model.gains.k_ff.iter().zip(y_ref).map(|(k, y)| k * y).sum();
        Ok(self.model.advance(&mut self.x, jerk_ff, y_ref[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference code's parameters (REFERENCE-CODE.md 3.1): Q = 1e5, R = 1, N = 200.
    pub(crate) fn params(horizon: u32) -> LateralParams {
        LateralParams { horizon, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.8 }
    }

    fn controller(y0: f64) -> PreviewController {
        PreviewController::new(&params(200), 0.01, 0.887, y0).unwrap()
    }

    fn window(segments: &[(f64, u32)]) -> PreviewWindow {
        let segments = segments.iter().map(|&(zmp, ticks)| ZmpSegment { zmp, ticks }).collect();
        PreviewWindow { segments, horizon: 200 }
    }

    /// A deterministic pseudo-random sequence in [0, 1) (64-bit LCG, top 53 bits).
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
                segments.push(ZmpSegment { zmp: 0.2 * lcg(&mut seed) - 0.1, ticks });
                left -= ticks;
            }
            let w = PreviewWindow { segments, horizon: 200 };
            check_window(&w, 200).unwrap();
            let dense: f64 = model.gains.k_ff.iter().zip(w.samples()).map(|(k, y)| k * y).sum();
            let fast = model.k_ff_dot_segments(&w.segments);
            assert!((fast - dense).abs() < 1e-12, "{fast} vs {dense}");
        }
    }

    #[test]
    fn segment_and_dense_updates_give_the_same_trajectory() {
        let (mut a, mut b) = (controller(0.02), controller(0.02));
        for tick in 0..300u32 {
            // A window sliding over alternating 40-tick footholds ±0.1 m.
            let phase = tick % 40;
            let side = if (tick / 40) % 2 == 0 { 0.1 } else { -0.1 };
            let mut segs = vec![(side, 40 - phase)];
            let mut covered = 40 - phase;
            let mut v = -side;
            while covered < 200 {
                let len = 40.min(200 - covered);
                segs.push((v, len));
                covered += len;
                v = -v;
            }
            let w = window(&segs);
            let sa = a.update(&w).unwrap();
            let sb = b.update_dense(&w.samples()).unwrap();
            assert!((sa.jerk_ff - sb.jerk_ff).abs() < 1e-12, "tick {tick}");
            assert!((sa.y - sb.y).abs() < 1e-13, "tick {tick}");
            assert_eq!(sa.zmp_ref, side);
        }
    }

    #[test]
    fn malformed_windows_are_refused_and_leave_the_state_untouched() {
        let mut c = controller(0.01);
        c.update(&window(&[(0.1, 200)])).unwrap();
        let before = c.state();
        assert_eq!(
            c.update(&window(&[(0.1, 100), (-0.1, 99)])),
            Err(LateralError::WindowLength { covered: 199, expected: 200 })
        );
        assert_eq!(
            c.update(&window(&[(0.1, 100), (-0.1, 101)])),
            Err(LateralError::WindowLength { covered: 201, expected: 200 })
        );
        assert_eq!(
            c.update(&PreviewWindow { segments: vec![], horizon: 200 }),
            Err(LateralError::WindowLength { covered: 0, expected: 200 })
        );
        let overflow = window(&[(0.1, u32::MAX), (0.1, u32::MAX), (0.1, 202)]);
        assert!(matches!(c.update(&overflow), Err(LateralError::WindowLength { .. })));
        let nan = c.update(&window(&[(0.1, 100), (f64::NAN, 100)]));
        assert!(matches!(nan, Err(LateralError::NonFiniteReference { index: 1, .. })));
        let inf = c.update(&window(&[(f64::INFINITY, 0), (0.1, 200)]));
        assert!(matches!(inf, Err(LateralError::NonFiniteReference { index: 0, .. })));
        let declared = PreviewWindow { horizon: 150, ..window(&[(0.1, 200)]) };
        assert_eq!(
            c.update(&declared),
            Err(LateralError::WindowHorizon { declared: 150, expected: 200 })
        );
        assert_eq!(
            c.update_dense(&[0.1; 199]),
            Err(LateralError::WindowLength { covered: 199, expected: 200 })
        );
        let mut y = [0.1; 200];
        y[150] = f64::NAN;
        assert!(matches!(
            c.update_dense(&y),
            Err(LateralError::NonFiniteReference { index: 150, .. })
        ));
        assert_eq!(c.state(), before);
        // A zero-length first segment is legal; Y_ref[0] is the first sample's value.
        let s = c.update(&window(&[(0.3, 0), (0.1, 200)])).unwrap();
        assert_eq!(s.zmp_ref, 0.1);
        assert_ne!(c.state(), before);
    }

    #[test]
    fn constant_reference_is_tracked_without_offset() {
        let mut c = controller(0.0);
        let w = window(&[(0.05, 200)]);
        let mut last = None;
        for _ in 0..1000 {
            last = Some(c.update(&w).unwrap());
        }
        let s = last.unwrap();
        assert!((s.y - 0.05).abs() < 1e-9, "y = {}", s.y);
        assert!(s.y_vel.abs() < 1e-8 && s.y_acc.abs() < 1e-7, "{s:?}");
        assert!((s.zmp - 0.05).abs() < 1e-9 && s.jerk.abs() < 1e-6, "{s:?}");
        assert_eq!(s.zmp_ref, 0.05);
        assert!((s.jerk - (s.jerk_fb + s.jerk_ff)).abs() < 1e-12);
    }

    #[test]
    fn default_horizon_is_stable_and_short_ones_are_refused() {
        let c = controller(0.0);
        let rho = c.model().spectral_radius();
        assert!(rho < 1.0 && (rho - 0.969).abs() < 5e-4, "{rho}");
        // With Q = 1e5, R = 1, T = 0.01, h_com = 0.887 the loop is unstable for every
        // N ≤ 112 (eq. 11 has no terminal cost): N = 112 gives |λ| ≈ 1.00092, N = 113 0.99983.
        match PreviewController::new(&params(112), 0.01, 0.887, 0.0) {
            Err(e @ LateralError::Unstable { magnitude, horizon: 112 }) => {
                assert!((magnitude - 1.00092).abs() < 1e-5, "{magnitude}");
                assert!(e.to_string().contains("lengthen the horizon"), "{e}");
            }
            other => panic!("expected Unstable, got {other:?}"),
        }
        let rho_113 = PreviewController::new(&params(113), 0.01, 0.887, 0.0)
            .unwrap()
            .model()
            .spectral_radius();
        assert!((rho_113 - 0.99983).abs() < 1e-5, "{rho_113}");
        assert!(matches!(
            PreviewController::new(&params(1), 0.01, 0.887, 0.0),
            Err(LateralError::Unstable { horizon: 1, .. })
        ));
        assert!(matches!(
            PreviewController::new(&params(200), 0.01, 0.887, f64::NAN),
            Err(LateralError::InvalidParameter { name: "y0", .. })
        ));
    }
}
