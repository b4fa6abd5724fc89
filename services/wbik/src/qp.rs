//! One QP per level (the formulation of OpenSoT / CartesI/O): level k minimises
//! ‖A_k·δ − b_k‖² + ε‖δ‖² (ε = μ², μ = `IkConfig::damping`) subject to the joint box and to
//! A_j·δ = A_j·δ_{k−1} for every row of every level j < k, i.e. equality with the task values
//! the higher levels achieved. The right-hand sides are evaluated at the previous level's
//! solution, so δ_{k−1} is always feasible for level k.
//!
//! Solver objects are created once per level (dense sparsity patterns, data updated in place
//! each pass). The QP crates allocate inside their own setup; the per-pass data updates here
//! do not.
//!
//! A QP solver meets its constraints to its tolerance only (≈1e-8 for Clarabel's interior
//! point); its δ is projected onto the box before use and the largest projection is reported
//! ([`QpOutcome::projection`]), so nothing is clamped silently.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};

use crate::stack::{Stack, dot};

/// Why a level's QP gave no usable solution.
#[derive(Clone, Debug, PartialEq)]
pub struct QpFailure {
    /// Level index 0..4.
    pub level: usize,
    pub status: String,
}

/// Result of solving the stack with one of the QP backends.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct QpOutcome {
    /// Solver iterations summed over the levels.
    pub iterations: u32,
    /// Largest distance by which a level's solution had to be moved back into the box
    /// \[rad or m\] (the solver's constraint tolerance at work).
    pub projection: f64,
}

/// Dense QP data of one level in the CSC orders used by both backends.
#[derive(Clone, Debug)]
struct LevelData {
    /// Rows of all higher levels (equalities).
    m_eq: usize,
    /// Upper triangle of P = AᵀA + εI, column by column (rows 0..=c of column c).
    p_upper: Vec<f64>,
    /// q = −Aᵀb.
    q: Vec<f64>,
    /// Right-hand sides of the equalities (A_j·δ_{k−1}).
    d: Vec<f64>,
}

impl LevelData {
    fn new(stack: &Stack, k: usize) -> Self {
        let nv = stack.nv;
        let m_eq = stack.rows_above(k);
        LevelData {
            m_eq,
            p_upper: vec![0.0; nv * (nv + 1) / 2],
            q: vec![0.0; nv],
            d: vec![0.0; m_eq],
        }
    }

    /// Fill P, q from level k and d from `delta_prev`.
    fn fill(&mut self, stack: &Stack, k: usize, eps: f64, delta_prev: &[f64]) {
        let nv = stack.nv;
        let level = &stack.levels[k];
        self.p_upper.fill(0.0);
        self.q.fill(0.0);
        for i in 0..level.m {
            let a = level.row(i, nv);
            let b = level.b[i];
            let mut idx = 0;
            for c in 0..nv {
                let ac = a[c];
                self.q[c] -= b * ac;
                if ac != 0.0 {
                    for (p, ar) in self.p_upper[idx..idx + c + 1].iter_mut().zip(&a[..=c]) {
                        *p += ar * ac;
                    }
                }
                idx += c + 1;
            }
        }
        for c in 0..nv {
            self.p_upper[c * (c + 1) / 2 + c] += eps;
        }
        let mut r = 0;
        for level in &stack.levels[..k] {
            for i in 0..level.m {
                self.d[r] = dot(level.row(i, nv), delta_prev);
                r += 1;
            }
        }
    }

    /// CSC column pointers and row indices of the upper triangle of a dense nv × nv matrix.
    fn p_pattern(nv: usize) -> (Vec<usize>, Vec<usize>) {
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        for c in 0..nv {
            rowval.extend(0..=c);
            colptr.push(rowval.len());
        }
        (colptr, rowval)
    }
}

/// Equality rows of the levels above `k`, column `c`, in row order.
fn equality_column(stack: &Stack, k: usize, c: usize) -> impl Iterator<Item = f64> + '_ {
    stack.levels[..k].iter().flat_map(move |l| (0..l.m).map(move |i| l.row(i, stack.nv)[c]))
}

/// Move δ's joint part into the box; returns the largest move.
fn project_to_box(stack: &Stack, x: &[f64], delta: &mut [f64]) -> f64 {
    let mut worst: f64 = 0.0;
    for c in 0..stack.nv {
        let v = x[c].clamp(stack.lo[c], stack.hi[c]);
        worst = worst.max((v - x[c]).abs());
        delta[c] = v;
    }
    worst
}

// ---------------------------------------------------------------------------------------------
// Clarabel

struct ClarabelLevel {
    data: LevelData,
    solver: DefaultSolver<f64>,
    /// nzval of A: per column the equality rows, then (joint columns) +1 and −1 box entries.
    a_val: Vec<f64>,
    b: Vec<f64>,
}

/// Clarabel (interior point) on every level.
pub struct ClarabelStack {
    levels: Vec<ClarabelLevel>,
    eps: f64,
    x: Vec<f64>,
}

impl ClarabelStack {
    /// Set up one solver per level from `stack` (a representative linearisation, e.g. home;
    /// Clarabel equilibrates once on it).
    pub fn new(stack: &Stack, damping: f64) -> Result<Self, String> {
        let eps = damping * damping;
        let nv = stack.nv;
        let nq = nv - 6;
        let zero = vec![0.0; nv];
        let mut levels = Vec::new();
        for k in 0..stack.levels.len() {
            let mut data = LevelData::new(stack, k);
            data.fill(stack, k, eps, &zero);
            let (p_colptr, p_rowval) = LevelData::p_pattern(nv);
            let p = CscMatrix::new(nv, nv, p_colptr, p_rowval, data.p_upper.clone());
            let (a_colptr, a_rowval, a_val) = Self::a_pattern(stack, k, data.m_eq);
            let m = data.m_eq + 2 * nq;
            let a = CscMatrix::new(m, nv, a_colptr, a_rowval, a_val.clone());
            let mut b = vec![0.0; m];
            Self::fill_b(stack, &data, &mut b);
            let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
            if data.m_eq > 0 {
                cones.push(ZeroConeT(data.m_eq));
            }
            cones.push(NonnegativeConeT(2 * nq));
            let settings = DefaultSettings::<f64> {
                verbose: false,
                presolve_enable: false,
                input_sparse_dropzeros: false,
                ..DefaultSettings::default()
            };
            let solver = DefaultSolver::new(&p, &data.q, &a, &b, &cones, settings)
                .map_err(|e| format!("level {}: {e}", k + 1))?;
            levels.push(ClarabelLevel { data, solver, a_val, b });
        }
        Ok(ClarabelStack { levels, eps, x: vec![0.0; nv] })
    }

    fn a_pattern(stack: &Stack, k: usize, m_eq: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let nq = stack.nv - 6;
        let mut colptr = vec![0];
        let mut rowval = Vec::new();
        let mut val = Vec::new();
        for c in 0..stack.nv {
            for (r, v) in equality_column(stack, k, c).enumerate() {
                rowval.push(r);
                val.push(v);
            }
            if c >= 6 {
                rowval.push(m_eq + c - 6);
                val.push(1.0);
                rowval.push(m_eq + nq + c - 6);
                val.push(-1.0);
            }
            colptr.push(rowval.len());
        }
        (colptr, rowval, val)
    }

    fn fill_a(stack: &Stack, k: usize, a_val: &mut [f64]) {
        let mut idx = 0;
        for c in 0..stack.nv {
            for v in equality_column(stack, k, c) {
                a_val[idx] = v;
                idx += 1;
            }
            if c >= 6 {
                idx += 2;
            }
        }
    }

    /// b = \[d; hi; −lo\] for A·δ + s = b, s ∈ {0}^m_eq × ℝ₊^2n.
    fn fill_b(stack: &Stack, data: &LevelData, b: &mut [f64]) {
        let nq = stack.nv - 6;
        b[..data.m_eq].copy_from_slice(&data.d);
        for j in 0..nq {
            b[data.m_eq + j] = stack.hi[6 + j];
            b[data.m_eq + nq + j] = -stack.lo[6 + j];
        }
    }

    /// Solve the stack level by level; on failure δ holds the last level's solution.
    pub fn solve(&mut self, stack: &Stack, delta: &mut [f64]) -> Result<QpOutcome, QpFailure> {
        let mut outcome = QpOutcome::default();
        delta.fill(0.0);
        for (k, level) in self.levels.iter_mut().enumerate() {
            level.data.fill(stack, k, self.eps, delta);
            Self::fill_a(stack, k, &mut level.a_val);
            Self::fill_b(stack, &level.data, &mut level.b);
            let fail = |e: clarabel::solver::DataUpdateError| QpFailure {
                level: k,
                status: e.to_string(),
            };
            level.solver.update_P(&level.data.p_upper).map_err(fail)?;
            level.solver.update_q(&level.data.q).map_err(fail)?;
            level.solver.update_A(&level.a_val).map_err(fail)?;
            level.solver.update_b(&level.b).map_err(fail)?;
            level.solver.solve();
            let solution = &level.solver.solution;
            outcome.iterations += solution.iterations;
            match solution.status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => {}
                status => {
                    return Err(QpFailure { level: k, status: format!("clarabel: {status:?}") });
                }
            }
            self.x.copy_from_slice(&solution.x);
            outcome.projection = outcome.projection.max(project_to_box(stack, &self.x, delta));
        }
        Ok(outcome)
    }
}

// ---------------------------------------------------------------------------------------------
// OSQP

#[cfg(feature = "osqp")]
pub use self::osqp_backend::OsqpStack;

#[cfg(feature = "osqp")]
mod osqp_backend {
    use std::borrow::Cow;

    use osqp::{CscMatrix, Problem, Settings, Status};

    use super::{LevelData, QpFailure, QpOutcome, equality_column, project_to_box};
    use crate::stack::Stack;

    /// Absolute and relative ADMM tolerances. Polishing stays off: the C library prints to
    /// stdout when it finds nothing to polish, whatever `verbose` says.
    const OSQP_EPS: f64 = 1e-7;

    struct OsqpLevel {
        data: LevelData,
        problem: Problem,
        p_colptr: Vec<usize>,
        p_rowval: Vec<usize>,
        a_colptr: Vec<usize>,
        a_rowval: Vec<usize>,
        a_val: Vec<f64>,
        l: Vec<f64>,
        u: Vec<f64>,
    }

    /// OSQP (ADMM) on every level, warm-started from the previous pass.
    pub struct OsqpStack {
        levels: Vec<OsqpLevel>,
        eps: f64,
        x: Vec<f64>,
    }

    fn csc<'a>(
        rows: usize,
        cols: usize,
        colptr: &'a [usize],
        rowval: &'a [usize],
        val: &'a [f64],
    ) -> CscMatrix<'a> {
        CscMatrix {
            nrows: rows,
            ncols: cols,
            indptr: Cow::Borrowed(colptr),
            indices: Cow::Borrowed(rowval),
            data: Cow::Borrowed(val),
        }
    }

    impl OsqpStack {
        /// Set up one OSQP problem per level from `stack`.
        pub fn new(stack: &Stack, damping: f64) -> Result<Self, String> {
            let eps = damping * damping;
            let nv = stack.nv;
            let zero = vec![0.0; nv];
            let settings = Settings::default()
                .verbose(false)
                .eps_abs(OSQP_EPS)
                .eps_rel(OSQP_EPS)
                .polishing(false)
                .max_iter(20_000);
            let mut levels = Vec::new();
            for k in 0..stack.levels.len() {
                let mut data = LevelData::new(stack, k);
                data.fill(stack, k, eps, &zero);
                let (p_colptr, p_rowval) = LevelData::p_pattern(nv);
                let (a_colptr, a_rowval, a_val) = Self::a_pattern(stack, k);
                let m = data.m_eq + nv - 6;
                let mut l = vec![0.0; m];
                let mut u = vec![0.0; m];
                Self::fill_bounds(stack, &data, &mut l, &mut u);
                let problem = Problem::new(
                    csc(nv, nv, &p_colptr, &p_rowval, &data.p_upper),
                    &data.q,
                    csc(m, nv, &a_colptr, &a_rowval, &a_val),
                    &l,
                    &u,
                    &settings,
                )
                .map_err(|e| format!("level {}: {e}", k + 1))?;
                levels.push(OsqpLevel {
                    data,
                    problem,
                    p_colptr,
                    p_rowval,
                    a_colptr,
                    a_rowval,
                    a_val,
                    l,
                    u,
                });
            }
            Ok(OsqpStack { levels, eps, x: vec![0.0; nv] })
        }

        fn a_pattern(stack: &Stack, k: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
            let m_eq = stack.rows_above(k);
            let mut colptr = vec![0];
            let mut rowval = Vec::new();
            let mut val = Vec::new();
            for c in 0..stack.nv {
                for (r, v) in equality_column(stack, k, c).enumerate() {
                    rowval.push(r);
                    val.push(v);
                }
                if c >= 6 {
                    rowval.push(m_eq + c - 6);
                    val.push(1.0);
                }
                colptr.push(rowval.len());
            }
            (colptr, rowval, val)
        }

        fn fill_bounds(stack: &Stack, data: &LevelData, l: &mut [f64], u: &mut [f64]) {
            l[..data.m_eq].copy_from_slice(&data.d);
            u[..data.m_eq].copy_from_slice(&data.d);
            l[data.m_eq..].copy_from_slice(&stack.lo[6..]);
            u[data.m_eq..].copy_from_slice(&stack.hi[6..]);
        }

        /// Solve the stack level by level; on failure δ holds the last level's solution.
        pub fn solve(&mut self, stack: &Stack, delta: &mut [f64]) -> Result<QpOutcome, QpFailure> {
            let nv = stack.nv;
            let mut outcome = QpOutcome::default();
            delta.fill(0.0);
            for (k, level) in self.levels.iter_mut().enumerate() {
                level.data.fill(stack, k, self.eps, delta);
                let mut idx = 0;
                for c in 0..nv {
                    for v in equality_column(stack, k, c) {
                        level.a_val[idx] = v;
                        idx += 1;
                    }
                    if c >= 6 {
                        idx += 1;
                    }
                }
                Self::fill_bounds(stack, &level.data, &mut level.l, &mut level.u);
                let m = level.l.len();
                level.problem.update_P(csc(
                    nv,
                    nv,
                    &level.p_colptr,
                    &level.p_rowval,
                    &level.data.p_upper,
                ));
                level.problem.update_A(csc(m, nv, &level.a_colptr, &level.a_rowval, &level.a_val));
                level.problem.update_lin_cost(&level.data.q);
                level.problem.update_bounds(&level.l, &level.u);
                let status = level.problem.solve();
                outcome.iterations += status.iter();
                let x = match &status {
                    Status::Solved(s) | Status::SolvedInaccurate(s) => s.x(),
                    other => {
                        return Err(QpFailure { level: k, status: format!("osqp: {other:?}") });
                    }
                };
                self.x.copy_from_slice(x);
                outcome.projection = outcome.projection.max(project_to_box(stack, &self.x, delta));
            }
            Ok(outcome)
        }
    }
}
