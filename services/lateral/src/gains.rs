//! The finite-horizon preview problem of eq. 11 and its constant gains (eq. 12), by two
//! independent routes: the sparse KKT system (the paper's) and a backward Riccati recursion.
//!
//! Indexing (it reproduces the check values of docs/reference-code.md §12): at tick t, with x_t the
//! current state and Y the N-sample preview window,
//!
//! min Σ_{i=0}^{N−1} Q·(C·x_{t+1+i} − Y\[i\])² + R·u_{t+i}²   s.t. x_{k+1} = A·x_k + B·u_k,
//!
//! so window sample i is compared with the state reached i+1 ticks after the jerk u_t. The
//! paper writes the same sum as Σ_{k=t+1}^{t+N} with r = R/Q.

use faer::prelude::Solve;
use faer::sparse::linalg::solvers::Lu;
use faer::sparse::{SparseColMat, Triplet};
use faer::{ColMut, ColRef, Mat, MatMut};
use nalgebra::{Complex, Matrix3, RowVector3, Vector3};

use crate::error::LateralError;
use crate::lipm::Lipm;

/// Normwise backward error above which the KKT solves are refused (a numerically singular
/// or unstable LU); partial pivoting normally gives ≈ 1e-17.
pub const KKT_BACKWARD_ERROR_TOLERANCE: f64 = 1e-12;

/// Ruiz equilibration sweeps (each halves the log-distance of the row norms to 1).
const RUIZ_ITERATIONS: usize = 20;

/// Right-hand sides solved per batch when extracting the gains from the KKT factorisation:
/// bounds the dense workspace to 7N × 64 values whatever N is.
const RHS_BATCH: usize = 64;

/// The preview problem of eq. 11: the model, the weights and the horizon, checked by
/// [`PreviewProblem::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreviewProblem {
    /// The cart-table model (eq. 8-10).
    lipm: Lipm,
    /// Q, weight on the squared ZMP tracking error \[1/m²\].
    q_zmp: f64,
    /// R, weight on the squared jerk \[s⁶/m²\]; the paper's r = R/Q.
    r_jerk: f64,
    /// N, the preview horizon \[samples\].
    horizon: usize,
}

/// The constant gains of eq. 12: u_t = k_fb·x_t + k_ff·Y_ref.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewGains {
    /// K_fb (1×3), the state feedback \[1/s³, 1/s², 1/s\].
    pub k_fb: [f64; 3],
    /// K_ff (1×N), the preview (feed-forward) gains on Y_ref\[0..N\] \[1/s³\].
    pub k_ff: Vec<f64>,
}

/// The gains from the KKT route, with how well the factorisation solved.
#[derive(Clone, Debug, PartialEq)]
pub struct KktGains {
    pub gains: PreviewGains,
    /// Largest relative residual ‖K·z − b‖∞ / ‖b‖∞ over the N + 3 solves. It is the rounding
    /// of K·z itself: for a unit state right-hand side (‖b‖∞ = 1) the multipliers reach
    /// ‖z‖∞ ≈ 6e6 (N = 200, T = 0.01 s) and cancel, leaving ≈ ulp(6e6) ≈ 1e-9.
    pub residual: f64,
    /// Largest normwise backward error ‖K·z − b‖∞ / (‖K‖∞·‖z‖∞ + ‖b‖∞) over the N + 3 solves:
    /// the relative perturbation of K and b that z solves exactly.
    pub backward_error: f64,
}

/// Column offsets of the KKT unknowns z = \[x_{t+1} … x_{t+N} | u_t … u_{t+N−1} | ν_0 … ν_{N−1}\]
/// (3N states, N inputs, 3N multipliers: n = 7N, as in sec. 4). Row ν_k is the dynamics
/// constraint x_{k+1} − A·x_k − B·u_k = 0 of step k (for k = 0 its right-hand side is A·x_t).
#[derive(Clone, Copy, Debug)]
pub(crate) struct KktLayout {
    n: usize,
}

impl KktLayout {
    pub(crate) fn new(horizon: usize) -> Self {
        Self { n: horizon }
    }

    /// Number of unknowns, 7N.
    pub(crate) fn dim(&self) -> usize {
        7 * self.n
    }

    /// Component j of x_{t+1+i}.
    fn x(&self, i: usize, j: usize) -> usize {
        3 * i + j
    }

    /// u_{t+i}.
    pub(crate) fn u(&self, i: usize) -> usize {
        3 * self.n + i
    }

    /// Multiplier of component j of the dynamics constraint of step i.
    fn nu(&self, i: usize, j: usize) -> usize {
        4 * self.n + 3 * i + j
    }
}

impl PreviewProblem {
    /// Check the parameters: T, h_com, g, Q, R finite and > 0, N ≥ 1.
    pub fn new(lipm: Lipm, q_zmp: f64, r_jerk: f64, horizon: usize) -> Result<Self, LateralError> {
        for (name, value) in [
            ("dt", lipm.dt),
            ("h_com", lipm.h_com),
            ("gravity", lipm.gravity),
            ("q_zmp", q_zmp),
            ("r_jerk", r_jerk),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LateralError::InvalidParameter {
                    name,
                    value,
                    requirement: "finite and > 0",
                });
            }
        }
        if horizon == 0 {
            return Err(LateralError::InvalidParameter {
                name: "horizon",
                value: 0.0,
                requirement: "≥ 1 sample",
            });
        }
        Ok(Self { lipm, q_zmp, r_jerk, horizon })
    }

    /// The cart-table model (eq. 8-10).
    pub fn lipm(&self) -> &Lipm {
        &self.lipm
    }

    /// Q, weight on the squared ZMP tracking error \[1/m²\].
    pub fn q_zmp(&self) -> f64 {
        self.q_zmp
    }

    /// R, weight on the squared jerk \[s⁶/m²\].
    pub fn r_jerk(&self) -> f64 {
        self.r_jerk
    }

    /// N, the preview horizon \[samples\].
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The non-zero entries of the symmetric KKT matrix of eq. 11,
    ///
    /// ```text
    /// [ H  Gᵀ ] [ z_xu ]   [ Q·Cᵀ·Y (state rows), 0 (input rows) ]
    /// [ G  0  ] [  ν   ] = [ A·x_t (first constraint), 0          ]
    /// ```
    ///
    /// H = blockdiag(Q·CᵀC × N, R × N) is the Hessian of ½·cost, G the dynamics constraints.
    pub(crate) fn kkt_triplets(&self) -> Vec<Triplet<usize, usize, f64>> {
        let l = KktLayout::new(self.horizon);
        let (a, b, c) = (self.lipm.a(), self.lipm.b(), self.lipm.c());
        let qcc = c.transpose() * c * self.q_zmp;
        let mut t = Vec::with_capacity(29 * self.horizon);
        let mut push = |row: usize, col: usize, val: f64| {
            if val != 0.0 {
                t.push(Triplet::new(row, col, val));
            }
        };
        for i in 0..self.horizon {
            for r in 0..3 {
                for s in 0..3 {
                    push(l.x(i, r), l.x(i, s), qcc[(r, s)]);
                }
            }
            push(l.u(i), l.u(i), self.r_jerk);
            // Constraint i: x_{i+1} − A·x_i − B·u_i (x_0 = x_t is data, not an unknown), in G
            // and mirrored in Gᵀ.
            for r in 0..3 {
                let mut sym = |col: usize, val: f64| {
                    push(l.nu(i, r), col, val);
                    push(col, l.nu(i, r), val);
                };
                sym(l.x(i, r), 1.0);
                if i > 0 {
                    for s in 0..3 {
                        sym(l.x(i - 1, s), -a[(r, s)]);
                    }
                }
                sym(l.u(i), -b[r]);
            }
        }
        t
    }

    /// The KKT matrix of eq. 11 in compressed-column form (7N × 7N).
    pub fn kkt_matrix(&self) -> Result<SparseColMat<usize, f64>, LateralError> {
        let dim = KktLayout::new(self.horizon).dim();
        SparseColMat::try_new_from_triplets(dim, dim, &self.kkt_triplets()).map_err(|e| {
            LateralError::Factorisation { horizon: self.horizon, reason: format!("assembly: {e}") }
        })
    }

    /// Write the right-hand side of the state x_t into `rhs` (only the first constraint's rows).
    pub(crate) fn add_state_rhs(&self, x_t: &Vector3<f64>, mut rhs: ColMut<'_, f64>) {
        let l = KktLayout::new(self.horizon);
        let ax = self.lipm.a() * x_t;
        for j in 0..3 {
            rhs[l.nu(0, j)] += ax[j];
        }
    }

    /// Add the right-hand side of the reference sample Y\[i\] = `zmp_ref` \[m\] into `rhs`.
    pub(crate) fn add_reference_rhs(&self, i: usize, zmp_ref: f64, mut rhs: ColMut<'_, f64>) {
        let l = KktLayout::new(self.horizon);
        let qc = self.lipm.c().transpose() * self.q_zmp;
        for j in 0..3 {
            rhs[l.x(i, j)] += qc[j] * zmp_ref;
        }
    }

    /// Gains of eq. 12 by the paper's route: factor the sparse KKT system of eq. 11 once with
    /// faer's sparse LU, solve it for the right-hand sides of the unit state components
    /// (x_t = e_j → K_fb\[j\]) and of the unit reference samples (Y = e_i → K_ff\[i\]), and read
    /// off u_t.
    pub fn kkt_gains(&self) -> Result<KktGains, LateralError> {
        let n = self.horizon;
        let kkt = KktFactor::new(self)?;
        let layout = KktLayout::new(n);

        // Response k: 0..3 the state components, 3.. the reference samples.
        let total = 3 + n;
        let mut u_t = vec![0.0; total];
        let (mut residual, mut backward_error) = (0.0_f64, 0.0_f64);
        let mut start = 0;
        while start < total {
            let cols = RHS_BATCH.min(total - start);
            let mut rhs = Mat::<f64>::zeros(layout.dim(), cols);
            for c in 0..cols {
                let k = start + c;
                if k < 3 {
                    let mut e = Vector3::zeros();
                    e[k] = 1.0;
                    self.add_state_rhs(&e, rhs.col_mut(c));
                } else {
                    self.add_reference_rhs(k - 3, 1.0, rhs.col_mut(c));
                }
            }
            let mut z = rhs.clone();
            kkt.solve_in_place(z.as_mut())?;
            for c in 0..cols {
                let (r, be) = kkt.residuals(z.col(c), rhs.col(c));
                residual = residual.max(r);
                backward_error = backward_error.max(be);
                u_t[start + c] = z[(layout.u(0), c)];
            }
            start += cols;
        }
        if backward_error.is_nan() || backward_error > KKT_BACKWARD_ERROR_TOLERANCE {
            return Err(LateralError::Residual {
                horizon: n,
                backward_error,
                tolerance: KKT_BACKWARD_ERROR_TOLERANCE,
            });
        }
        let k_fb = [u_t[0], u_t[1], u_t[2]];
        u_t.drain(..3);
        Ok(KktGains { gains: PreviewGains { k_fb, k_ff: u_t }, residual, backward_error })
    }

    /// Gains of eq. 12 by the independent route: the backward Riccati recursion of the
    /// finite-horizon tracking LQR with its affine (reference) term.
    ///
    /// With V_k(x) = xᵀP_k x − 2 s_kᵀx + const the cost-to-go from x_{t+k} and P_N = 0,
    /// M = P_{k+1} + Q·CᵀC, step k gives u_{t+k} = K_k·x + (R + BᵀMB)⁻¹Bᵀ(s_{k+1} + Q·Cᵀ·Y\[k\])
    /// with K_k = −(R + BᵀMB)⁻¹BᵀMA, P_k = AᵀM(A + B·K_k), s_k = Φ_kᵀ(s_{k+1} + Q·Cᵀ·Y\[k\]),
    /// Φ_k = A + B·K_k. Hence K_fb = K_0 and K_ff\[i\] = (R + BᵀM_1B)⁻¹Bᵀ·Φ_1ᵀ⋯Φ_iᵀ·Q·Cᵀ.
    pub fn riccati_gains(&self) -> PreviewGains {
        let n = self.horizon;
        let (a, b, c) = (self.lipm.a(), self.lipm.b(), self.lipm.c());
        let qcc = c.transpose() * c * self.q_zmp;
        let qc: Vector3<f64> = c.transpose() * self.q_zmp;
        let mut p = Matrix3::zeros();
        let mut phi = vec![Matrix3::zeros(); n];
        let mut k_fb = RowVector3::zeros();
        let mut w = RowVector3::zeros();
        for k in (0..n).rev() {
            let m = p + qcc;
            let mb = m * b;
            let denom = self.r_jerk + b.dot(&mb);
            let k_k: RowVector3<f64> = -(mb.transpose() * a) / denom;
            phi[k] = a + b * k_k;
            let p_k = a.transpose() * m * phi[k];
            p = (p_k + p_k.transpose()) * 0.5;
            if k == 0 {
                k_fb = k_k;
                w = b.transpose() / denom;
            }
        }
        let mut k_ff = Vec::with_capacity(n);
        k_ff.push((w * qc)[0]);
        for phi_i in &phi[1..] {
            w *= phi_i.transpose();
            k_ff.push((w * qc)[0]);
        }
        PreviewGains { k_fb: [k_fb[0], k_fb[1], k_fb[2]], k_ff }
    }
}

/// The KKT matrix of eq. 11, equilibrated and LU-factored.
///
/// The raw matrix mixes Q·CᵀC ≈ 1e5 with B ≈ T³/6 ≈ 1e-7: it is first scaled symmetrically,
/// K̃ = D·K·D, with D from Ruiz's iteration (every row and column of K̃ with ∞-norm ≈ 1) rounded
/// to powers of two so the scaling itself is exact; K·z = b is then solved as K̃·(D⁻¹z) = D·b.
/// Without it the preview gains agree with the Riccati route to only ≈ 3e-10 (N = 200).
pub(crate) struct KktFactor {
    horizon: usize,
    /// The unscaled matrix, for the residuals.
    triplets: Vec<Triplet<usize, usize, f64>>,
    /// ‖K‖∞.
    norm_inf: f64,
    /// The diagonal of D.
    scale: Vec<f64>,
    lu: Lu<usize, f64>,
}

impl KktFactor {
    /// Assemble, equilibrate and factor the KKT matrix of `problem`.
    pub(crate) fn new(problem: &PreviewProblem) -> Result<Self, LateralError> {
        let horizon = problem.horizon;
        let dim = KktLayout::new(horizon).dim();
        let triplets = problem.kkt_triplets();
        let err = |reason: String| LateralError::Factorisation { horizon, reason };
        let scale = ruiz_scaling(dim, &triplets);
        let scaled: Vec<_> = triplets
            .iter()
            .map(|t| Triplet::new(t.row, t.col, scale[t.row] * t.val * scale[t.col]))
            .collect();
        let matrix = SparseColMat::try_new_from_triplets(dim, dim, &scaled)
            .map_err(|e| err(format!("assembly: {e}")))?;
        let lu = matrix.sp_lu().map_err(|e| err(format!("sparse LU: {e}")))?;
        let mut row_sums = vec![0.0; dim];
        for t in &triplets {
            row_sums[t.row] += t.val.abs();
        }
        let norm_inf = row_sums.into_iter().fold(0.0, f64::max);
        Ok(Self { horizon, triplets, norm_inf, scale, lu })
    }

    /// Overwrite every column b of `rhs` with the solution z of K·z = b; refuses a non-finite
    /// solution (a numerically singular factorisation).
    pub(crate) fn solve_in_place(&self, mut rhs: MatMut<'_, f64>) -> Result<(), LateralError> {
        for c in 0..rhs.ncols() {
            for (r, d) in self.scale.iter().enumerate() {
                rhs[(r, c)] *= d;
            }
        }
        self.lu.solve_in_place(rhs.as_mut());
        for c in 0..rhs.ncols() {
            for (r, d) in self.scale.iter().enumerate() {
                rhs[(r, c)] *= d;
                if !rhs[(r, c)].is_finite() {
                    return Err(LateralError::Factorisation {
                        horizon: self.horizon,
                        reason: "the LU solve is not finite (singular matrix)".into(),
                    });
                }
            }
        }
        Ok(())
    }

    /// For a solution z of K·z = b: the relative residual ‖K·z − b‖∞ / ‖b‖∞ and the normwise
    /// backward error ‖K·z − b‖∞ / (‖K‖∞·‖z‖∞ + ‖b‖∞).
    fn residuals(&self, z: ColRef<'_, f64>, b: ColRef<'_, f64>) -> (f64, f64) {
        let mut r: Vec<f64> = b.iter().map(|v| -v).collect();
        for t in &self.triplets {
            r[t.row] += t.val * z[t.col];
        }
        let inf = |it: &mut dyn Iterator<Item = f64>| it.map(f64::abs).fold(0.0, f64::max);
        let r_norm = inf(&mut r.iter().copied());
        let b_norm = inf(&mut b.iter().copied());
        let z_norm = inf(&mut z.iter().copied());
        (r_norm / b_norm, r_norm / (self.norm_inf * z_norm + b_norm))
    }
}

/// Symmetric Ruiz equilibration: D with max_j |d_i·K_ij·d_j| → 1 for every row i, each d_i a
/// power of two.
fn ruiz_scaling(dim: usize, k: &[Triplet<usize, usize, f64>]) -> Vec<f64> {
    let mut d = vec![1.0; dim];
    let mut row_max = vec![0.0_f64; dim];
    for _ in 0..RUIZ_ITERATIONS {
        row_max.fill(0.0);
        for t in k {
            let v = (d[t.row] * t.val * d[t.col]).abs();
            row_max[t.row] = row_max[t.row].max(v);
        }
        for (di, m) in d.iter_mut().zip(&row_max) {
            // Every row holds a non-zero (the identity of its constraint or R).
            *di /= m.sqrt();
        }
    }
    d.iter().map(|di| di.log2().round().exp2()).collect()
}

impl PreviewGains {
    /// Compare the KKT-route gains `self` with the Riccati-route gains `riccati`, gain by
    /// gain: |a − b| / max(|a|, |b|) ≤ `tolerance` for each of K_fb\[0..3\] and K_ff\[0..N\].
    /// Returns the largest relative difference found.
    pub fn check_agreement(
        &self,
        riccati: &PreviewGains,
        tolerance: f64,
    ) -> Result<f64, LateralError> {
        if self.k_ff.len() != riccati.k_ff.len() {
            return Err(LateralError::GainMismatch {
                gain: "len(K_ff)".into(),
                kkt: self.k_ff.len() as f64,
                riccati: riccati.k_ff.len() as f64,
                relative: f64::INFINITY,
                tolerance,
            });
        }
        let mut worst: f64 = 0.0;
        let fb = self.k_fb.iter().zip(&riccati.k_fb);
        let ff = self.k_ff.iter().zip(&riccati.k_ff);
        for (index, (&kkt, &ric)) in fb.chain(ff).enumerate() {
            let relative = relative_difference(kkt, ric);
            if relative.is_nan() || relative > tolerance {
                let gain = if index < 3 {
                    format!("K_fb[{index}]")
                } else {
                    format!("K_ff[{}]", index - 3)
                };
                return Err(LateralError::GainMismatch {
                    gain,
                    kkt,
                    riccati: ric,
                    relative,
                    tolerance,
                });
            }
            worst = worst.max(relative);
        }
        Ok(worst)
    }

    /// Σ K_ff \[1/s³\]. It equals −K_fb\[0\] for every N: standing still at y = c under the
    /// constant reference Y ≡ c costs exactly 0, so it is the unique optimum and u_t = 0,
    /// i.e. (K_fb\[0\] + Σ K_ff)·c = 0 for every c (zero steady-state ZMP offset).
    pub fn k_ff_sum(&self) -> f64 {
        self.k_ff.iter().sum()
    }
}

/// |a − b| / max(|a|, |b|), 0 when both are 0.
pub fn relative_difference(a: f64, b: f64) -> f64 {
    let scale = a.abs().max(b.abs());
    if scale == 0.0 { 0.0 } else { (a - b).abs() / scale }
}

/// Eigenvalues of the closed loop A + B·K_fb (eq. 13).
pub fn closed_loop_eigenvalues(lipm: &Lipm, k_fb: &[f64; 3]) -> [Complex<f64>; 3] {
    let k = RowVector3::new(k_fb[0], k_fb[1], k_fb[2]);
    let closed = lipm.a() + lipm.b() * k;
    let ev = closed.complex_eigenvalues();
    [ev[0], ev[1], ev[2]]
}

/// Closed-loop stability check, eq. 13: every |λ(A + B·K_fb)| < 1, else
/// [`LateralError::Unstable`] carrying the largest magnitude and N. Returns that spectral
/// radius.
pub fn check_stability(lipm: &Lipm, k_fb: &[f64; 3], horizon: usize) -> Result<f64, LateralError> {
    let magnitude =
        closed_loop_eigenvalues(lipm, k_fb).iter().map(|l| l.norm()).fold(0.0, f64::max);
    if magnitude < 1.0 { Ok(magnitude) } else { Err(LateralError::Unstable { magnitude, horizon }) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference code's weights: Q = 1e5, R = 1, g = 9.8.
    fn problem(h_com: f64, horizon: usize, dt: f64) -> PreviewProblem {
        PreviewProblem::new(Lipm { dt, h_com, gravity: 9.8 }, 1e5, 1.0, horizon).unwrap()
    }

    fn kkt_equals_riccati(p: &PreviewProblem) -> (KktGains, f64) {
        let kkt = p.kkt_gains().unwrap();
        let riccati = p.riccati_gains();
        let worst = kkt.gains.check_agreement(&riccati, 1e-9).unwrap();
        assert!(kkt.backward_error < 1e-15, "backward error {:e}", kkt.backward_error);
        (kkt, worst)
    }

    #[test]
    fn kkt_gains_equal_riccati_gains_n200_t10ms() {
        let (kkt, worst) = kkt_equals_riccati(&problem(0.887, 200, 0.01));
        // Measured: worst ≈ 6e-12, backward error ≈ 3e-21 (relative residual ≈ 9e-10).
        assert!(worst < 1e-10, "worst relative difference {worst:e}");
        assert!(kkt.residual < 1e-8, "relative residual {:e}", kkt.residual);
    }

    #[test]
    fn kkt_gains_equal_riccati_gains_n2000_t1ms() {
        let (kkt, worst) = kkt_equals_riccati(&problem(0.887, 2000, 0.001));
        // Measured: worst ≈ 3e-11, K_fb ≈ [−308.79, −196.53, −34.405].
        assert!(worst < 1e-9, "worst relative difference {worst:e}");
        assert!((kkt.gains.k_fb[0] + 308.79).abs() < 0.01, "{:?}", kkt.gains.k_fb);
    }

    #[test]
    fn agreement_check_names_the_first_disagreeing_gain() {
        let p = problem(0.887, 200, 0.01);
        let riccati = p.riccati_gains();
        let mut off = riccati.clone();
        off.k_ff[17] *= 1.0 + 1e-8;
        match off.check_agreement(&riccati, 1e-9) {
            Err(LateralError::GainMismatch { gain, relative, .. }) => {
                assert_eq!(gain, "K_ff[17]");
                assert!((relative - 1e-8).abs() < 1e-10, "{relative:e}");
            }
            other => panic!("expected a mismatch, got {other:?}"),
        }
        let mut off = riccati.clone();
        off.k_fb[2] = f64::NAN;
        assert!(matches!(
            off.check_agreement(&riccati, 1e-9),
            Err(LateralError::GainMismatch { gain, .. }) if gain == "K_fb[2]"
        ));
        assert_eq!(riccati.check_agreement(&riccati, 0.0), Ok(0.0));
    }

    /// ΣK_ff = −K_fb\[0\] holds for every horizon, stable or not, to rounding: it is the exact
    /// translation invariance of eq. 11 (see [`PreviewGains::k_ff_sum`]), not a limit N → ∞.
    #[test]
    fn zero_offset_holds_for_every_horizon() {
        for n in [1, 7, 50, 110, 200] {
            let g = problem(0.887, n, 0.01).riccati_gains();
            let rel = relative_difference(g.k_ff_sum(), -g.k_fb[0]);
            assert!(rel < 1e-12, "N = {n}: ΣK_ff = {}, K_fb[0] = {}", g.k_ff_sum(), g.k_fb[0]);
        }
    }

    #[test]
    fn kkt_matrix_has_7n_unknowns_and_is_symmetric() {
        let p = problem(0.887, 30, 0.01);
        let k = p.kkt_matrix().unwrap();
        assert_eq!((k.nrows(), k.ncols()), (210, 210));
        let dense = k.to_dense();
        for r in 0..210 {
            for c in 0..r {
                assert_eq!(dense[(r, c)], dense[(c, r)], "({r}, {c})");
            }
        }
    }

    #[test]
    fn invalid_parameters_are_refused() {
        let lipm = Lipm { dt: 0.01, h_com: 0.887, gravity: 9.8 };
        assert!(matches!(
            PreviewProblem::new(lipm, 1e5, 1.0, 0),
            Err(LateralError::InvalidParameter { name: "horizon", .. })
        ));
        assert!(matches!(
            PreviewProblem::new(lipm, 1e5, -1.0, 200),
            Err(LateralError::InvalidParameter { name: "r_jerk", .. })
        ));
        assert!(matches!(
            PreviewProblem::new(Lipm { h_com: f64::NAN, ..lipm }, 1e5, 1.0, 200),
            Err(LateralError::InvalidParameter { name: "h_com", .. })
        ));
    }
}
