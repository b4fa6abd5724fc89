//! The controller against an independent solution of eq. 11: every tick, the finite-horizon
//! problem is solved as a DENSE condensed least-squares problem and its first input applied.

use nalgebra::{DMatrix, DVector, Matrix3, RowVector3, Vector3};
use wpg_common::config::LateralParams;
use wpg_common::msgs::{PreviewWindow, ZmpSegment};
use wpg_lateral::{Lipm, PreviewController, ResolvingController};

const N: usize = 200;
const DT: f64 = 0.01;
const H_COM: f64 = 0.887;
const PARAMS: LateralParams =
    LateralParams { horizon: N as u32, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.8 };

/// The ZMP reference at tick k \[m\]: 0 until 0.5 s, then +0.1, −0.1, … alternating every 0.4 s.
fn zmp_at(k: usize) -> f64 {
    if k < 50 {
        0.0
    } else if ((k - 50) / 40).is_multiple_of(2) {
        0.1
    } else {
        -0.1
    }
}

/// The sagittal ZMP reference at tick k \[m\]: at rest, then moving forward at 0.35 m/s.
fn zmp_x_at(k: usize) -> f64 {
    0.35 * DT * k.saturating_sub(50) as f64
}

/// The window at tick t: Y\[i\] = reference at tick t + 1 + i, on y run-length encoded into
/// constant pieces, on x a ramp per piece.
fn window_at(t: usize) -> PreviewWindow {
    let mut segments: Vec<ZmpSegment> = Vec::new();
    for i in 0..N {
        let k = t + 1 + i;
        let p = [zmp_x_at(k), zmp_at(k)];
        match segments.last_mut() {
            Some(s) if s.end[1] == p[1] && (k <= 50) == (k - s.ticks as usize <= 50) => {
                s.ticks += 1;
                s.end = p;
            }
            _ => segments.push(ZmpSegment { start: [zmp_x_at(k - 1), p[1]], end: p, ticks: 1 }),
        }
    }
    PreviewWindow { segments, compensation: Vec::new(), horizon: N as u32 }
}

/// Condensed form of eq. 11: X = Φ·x_t + Γ·U, minimise ‖√Q(C̄·X − Y)‖² + ‖√R·U‖², i.e. the
/// stacked least-squares problem \[√Q·C̄Γ; √R·I\]·U ≈ \[√Q(Y − C̄Φ·x_t); 0\], solved by a dense
/// Householder QR (nalgebra). The matrix does not depend on x_t or Y: it is factored once and
/// the least-squares problem is solved for each tick's right-hand side.
struct DenseLeastSquares {
    a: Matrix3<f64>,
    b: Vector3<f64>,
    /// C̄·Φ (N×3): row i = C·A^{i+1}.
    c_phi: DMatrix<f64>,
    /// Thin Q (2N×N) and R (N×N) of the stacked matrix.
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    sqrt_q: f64,
}

impl DenseLeastSquares {
    fn new() -> Self {
        let lipm = Lipm { dt: DT, h_com: H_COM, gravity: PARAMS.gravity };
        let (a, b, c): (Matrix3<f64>, Vector3<f64>, RowVector3<f64>) =
            (lipm.a(), lipm.b(), lipm.c());
        // C·A^k for k = 0..=N.
        let mut c_pow = vec![c];
        for k in 0..N {
            c_pow.push(c_pow[k] * a);
        }
        let mut c_phi = DMatrix::zeros(N, 3);
        for i in 0..N {
            for j in 0..3 {
                c_phi[(i, j)] = c_pow[i + 1][j];
            }
        }
        let sqrt_q = PARAMS.q_zmp.sqrt();
        let mut m = DMatrix::zeros(2 * N, N);
        for i in 0..N {
            // x_{t+1+i} = A^{i+1} x_t + Σ_{j≤i} A^{i−j} B u_{t+j}.
            for j in 0..=i {
                m[(i, j)] = sqrt_q * (c_pow[i - j] * b)[0];
            }
            m[(N + i, i)] = PARAMS.r_jerk.sqrt();
        }
        let qr = m.qr();
        Self { a, b, c_phi, q: qr.q(), r: qr.r(), sqrt_q }
    }

    /// u_t of the finite-horizon problem for state `x` and window samples `y` of one axis.
    fn first_input(&self, x: &Vector3<f64>, y: &[f64]) -> f64 {
        let x_t = DVector::from_column_slice(x.as_slice());
        let free = &self.c_phi * x_t;
        let mut rhs = DVector::zeros(2 * N);
        for i in 0..N {
            rhs[i] = self.sqrt_q * (y[i] - free[i]);
        }
        let qt_rhs = self.q.transpose() * rhs;
        let u = self.r.solve_upper_triangular(&qt_rhs).expect("R is non-singular (R > 0)");
        u[0]
    }
}

#[test]
fn controller_equals_receding_horizon_dense_least_squares() {
    let dense = DenseLeastSquares::new();
    let mut controller = PreviewController::new(&PARAMS, DT, H_COM, [0.0; 2]).unwrap();
    let mut x = [Vector3::zeros(); 2];
    let (mut worst, mut worst_u): (f64, f64) = (0.0, 0.0);
    let (mut y_min, mut y_max) = (f64::MAX, f64::MIN);
    for t in 0..400 {
        let window = window_at(t);
        let samples = window.samples();
        let s = controller.update(&window).unwrap().pattern;
        for axis in 0..2 {
            let y: Vec<f64> = samples.iter().map(|p| p[axis]).collect();
            let u = dense.first_input(&x[axis], &y);
            x[axis] = dense.a * x[axis] + dense.b * u;
            let (c, d) = (s.com[axis], x[axis][0]);
            worst = worst.max((c - d).abs());
            worst_u = worst_u.max((s.jerk[axis] - u).abs());
            assert!((c - d).abs() < 1e-9, "tick {t} axis {axis}: {c} vs dense {d}");
            assert!((s.jerk[axis] - u).abs() < 1e-8, "tick {t}: u {} vs {u}", s.jerk[axis]);
        }
        y_min = y_min.min(s.com[1]);
        y_max = y_max.max(s.com[1]);
    }
    // The CoM swings between the footholds, well inside ±0.1 m (a physical sanity check), and
    // follows the sagittal ramp: at steady speed it is the ZMP (zero acceleration).
    assert!(y_max > 0.01 && y_max < 0.1 && y_min < -0.01 && y_min > -0.1, "{y_min} … {y_max}");
    let (s, _) = controller.state();
    assert!((s[0][1] - 0.35).abs() < 1e-3, "sagittal speed {}", s[0][1]);
    println!("worst |Δc| = {worst:e} m, |Δu| = {worst_u:e} m/s³, swing {y_min:.4} … {y_max:.4} m");
}

#[test]
fn resolving_baseline_equals_the_controller() {
    let mut controller = PreviewController::new(&PARAMS, DT, H_COM, [0.0; 2]).unwrap();
    let mut baseline = ResolvingController::new(&PARAMS, DT, H_COM, [0.0; 2]).unwrap();
    let mut worst: f64 = 0.0;
    for t in 0..150 {
        let window = window_at(t);
        let a = controller.update(&window).unwrap().pattern;
        let b = baseline.update(&window).unwrap();
        for axis in 0..2 {
            assert!((a.com[axis] - b.com[axis]).abs() < 1e-12, "tick {t}: {a:?} vs {b:?}");
            let (dfb, dff) = (
                (a.jerk_fb[axis] - b.jerk_fb[axis]).abs(),
                (a.jerk_ff[axis] - b.jerk_ff[axis]).abs(),
            );
            worst = worst.max(dfb).max(dff);
            assert!(dfb < 1e-9 && dff < 1e-8, "tick {t}: {a:?} vs {b:?}");
        }
        assert_eq!(a.zmp_ref, b.zmp_ref);
    }
    println!("worst |Δu_fb|, |Δu_ff| = {worst:e} m/s³");
    let (pattern, _) = controller.state();
    for (a, b) in pattern.iter().flatten().zip(baseline.state().iter().flatten()) {
        assert!((a - b).abs() < 1e-11, "{pattern:?} vs {:?}", baseline.state());
    }
    let bad = PreviewWindow {
        segments: vec![ZmpSegment::hold([0.0; 2], 10)],
        compensation: Vec::new(),
        horizon: N as u32,
    };
    let before = baseline.state();
    assert!(baseline.update(&bad).is_err());
    assert_eq!(baseline.state(), before);
}
