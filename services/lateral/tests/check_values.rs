//! Check values of docs/reference-code.md §12 ("Preview LQR check"): Q = 1e5, R = 1, T = 0.01 s,
//! N = 200, g = 9.8 m/s², window sample i aligned with x_{t+1+i}. Tolerances are half a unit
//! of the last printed digit.

use wpg_common::config::LateralParams;
use wpg_lateral::{PreviewController, relative_difference};

const PARAMS: LateralParams = LateralParams { horizon: 200, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.8 };

fn controller(h_com: f64) -> PreviewController {
    PreviewController::new(&PARAMS, 0.01, h_com, [0.0; 2]).unwrap()
}

fn assert_near(what: &str, got: f64, expected: f64, half_unit: f64) {
    assert!(
        (got - expected).abs() <= half_unit,
        "{what}: got {got}, expected {expected} ± {half_unit}"
    );
}

fn assert_k_fb(h_com: f64, expected: [f64; 3], half_units: [f64; 3]) {
    let c = controller(h_com);
    let k = c.model().gains().k_fb;
    for j in 0..3 {
        assert_near(&format!("h_com = {h_com}: K_fb[{j}]"), k[j], expected[j], half_units[j]);
    }
}

#[test]
fn feedback_gains_at_h_0_887() {
    assert_k_fb(0.887, [-264.0, -169.3, -30.24], [0.05, 0.05, 0.005]);
}

#[test]
fn feedback_gains_at_h_0_867() {
    assert_k_fb(0.867, [-265.1, -168.3, -29.83], [0.05, 0.05, 0.005]);
}

#[test]
fn feedback_gains_at_h_0_913() {
    assert_k_fb(0.913, [-262.5, -170.6, -30.77], [0.05, 0.05, 0.005]);
}

/// ΣK_ff = −K_fb\[0\]: not a large-N approximation but exact for every N, so it holds to
/// rounding (measured ≈ 1e-13). With x_t = \[c, 0, 0\] and Y ≡ c, staying put (u ≡ 0) makes
/// every term of eq. 11 zero; the cost is strictly convex in U (R > 0), so that is the unique
/// optimum and u_t = K_fb\[0\]·c + ΣK_ff·c = 0 for every c.
#[test]
fn preview_gains_sum_to_minus_the_position_gain() {
    let c = controller(0.887);
    let g = c.model().gains();
    assert_near("ΣK_ff", g.k_ff_sum(), 264.0, 0.05);
    let rel = relative_difference(g.k_ff_sum(), -g.k_fb[0]);
    assert!(rel < 1e-9, "ΣK_ff = {}, −K_fb[0] = {} (relative {rel:e})", g.k_ff_sum(), -g.k_fb[0]);
}

#[test]
fn closed_loop_eigenvalue_magnitudes_at_h_0_887() {
    let c = controller(0.887);
    let mut mags: Vec<f64> = c.model().eigenvalues().iter().map(|l| l.norm()).collect();
    mags.sort_by(|a, b| b.total_cmp(a));
    for (got, expected) in mags.iter().zip([0.969, 0.965, 0.755]) {
        assert_near("|λ|", *got, expected, 5e-4);
    }
    assert_eq!(c.model().spectral_radius(), mags[0]);
}

/// The first preview gains are negative (jerk → ZMP is non-minimum-phase: C·B = T³/6 − h·T/g
/// < 0), then K_ff peaks at ≈ +10.9 at i = 14, i.e. i·T = 0.14 s (the sample compared with
/// x_{t+15}, 0.15 s ahead), and decays.
#[test]
fn preview_gains_shape_at_h_0_887() {
    let c = controller(0.887);
    let k_ff = &c.model().gains().k_ff;
    for (i, expected) in [-63.9, -44.0, -29.1].into_iter().enumerate() {
        assert_near(&format!("K_ff[{i}]"), k_ff[i], expected, 0.05);
    }
    let (peak_i, peak) =
        k_ff.iter().copied().enumerate().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    assert_near("peak K_ff", peak, 10.9, 0.05);
    assert_eq!(peak_i, 14, "peak at i = {peak_i}");
    // Decay after the peak, down to a minimum before the end of the horizon...
    assert!(k_ff[100] < 0.1 * peak && k_ff[100] > 0.0, "K_ff[100] = {}", k_ff[100]);
    // ... where the gains rise again: eq. 11 has no terminal cost, so the last samples are
    // weighted without any consequence beyond the horizon (not in docs/reference-code.md §12).
    assert!(k_ff[199] > k_ff[190] && k_ff[199] > 0.5, "K_ff[199] = {}", k_ff[199]);
}

/// The KKT route is what the controller uses; the residual of its solves and its agreement
/// with the Riccati route are reported on the model.
#[test]
fn kkt_route_report_at_h_0_887() {
    let c = controller(0.887);
    let m = c.model();
    assert!(m.gain_agreement() < 1e-10, "agreement {:e}", m.gain_agreement());
    assert!(m.kkt_backward_error() < 1e-15, "backward error {:e}", m.kkt_backward_error());
    assert!(m.kkt_residual() < 1e-8, "relative residual {:e}", m.kkt_residual());
    assert_eq!(m.k_ff_prefix().len(), 201);
    assert_eq!(m.k_ff_prefix()[0], 0.0);
    assert!((m.k_ff_prefix()[200] - m.gains().k_ff_sum()).abs() < 1e-12);
}
