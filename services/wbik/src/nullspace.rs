//! Exact strict-priority solver: hierarchical least squares in nested nullspace bases with
//! saturation of the joints that hit their box (the SNS idea of Flacco, Khatib, De Luca).
//!
//! Level k is solved over δ = δ_{k−1} + Z·z, where the orthonormal columns of Z span the
//! directions that change no higher level and move no saturated joint, so a lower level can
//! never disturb a higher one. Within a level, a primal active-set loop:
//!
//! 1. z = damped least-squares solution of (A·Z)·z = b − A·δ: damping μ = `IkConfig::damping`,
//!    raised for the Cartesian levels 1-2 near a singularity (smallest kept pivot of the QR of (A·Z)ᵀ below
//!    [`SINGULAR_ZONE`]) up to [`SINGULAR_DAMPING`], so that a straightening leg slows down
//!    instead of taking huge steps; directions with |R_ii| ≤ [`RANK_EPS`] are truncated;
//! 2. step along p = Z·z as far as the joint box allows (α ≤ 1);
//! 3. if a joint blocks (α < 1), pin it at its bound exactly, remove its coordinate from Z
//!    (one Householder reflection) and re-solve from the new point; else the level is done.
//!
//! Then Z ← Z·(nullspace of A·Z) for the levels below. Every iterate stays inside the box:
//! nothing is clamped after the fact. Buffers are sized once; `solve` does not allocate.

use crate::linalg::{PivotedQr, damped_lsq, make_reflector, reflect_columns};
use crate::stack::{Stack, dot};

/// |R_ii| below which a direction of a level counts as singular (dropped from the level and
/// left to the levels below) \[m or rad per unit δ\].
pub const RANK_EPS: f64 = 1e-9;

/// Below this smallest pivot |R_ii| a level counts as near-singular and its damping grows
/// (Nakamura / Maciejewski-Klein singularity-robust inverse) \[m or rad per unit δ\].
pub const SINGULAR_ZONE: f64 = 0.02;

/// Damping added at an exact singularity, fading out quadratically to 0 at [`SINGULAR_ZONE`].
pub const SINGULAR_DAMPING: f64 = 0.02;

/// A joint's step below this magnitude does not block the line search \[rad or m\].
const STEP_EPS: f64 = 1e-14;

#[derive(Clone, Debug)]
pub struct NullspaceSolver {
    nv: usize,
    damping: f64,
    /// Nullspace basis, nv × nv column-major; the first `r` columns are in use.
    z: Vec<f64>,
    r: usize,
    /// (A·Z)ᵀ, r × m with leading dimension nv; then its pivoted QR over its first `qr_rows`
    /// rows (the others are zero).
    bt: Vec<f64>,
    qr_rows: usize,
    /// Initial column order of Z: the `touched` coordinates level 1 uses, then the rest.
    coord: Vec<usize>,
    touched: usize,
    qr: PivotedQr,
    residual: Vec<f64>,
    permuted: Vec<f64>,
    y: Vec<f64>,
    step: Vec<f64>,
    scratch: Vec<f64>,
    row: Vec<f64>,
    lsq_work: Vec<f64>,
    fixed: Vec<bool>,
}

impl NullspaceSolver {
    /// Buffers for `stack`'s sizes; `damping` μ of the least-squares solves.
    pub fn new(stack: &Stack, damping: f64) -> Self {
        let nv = stack.nv;
        let m = stack.max_rows();
        NullspaceSolver {
            nv,
            damping,
            z: vec![0.0; nv * nv],
            r: nv,
            bt: vec![0.0; nv * m],
            qr_rows: 0,
            coord: vec![0; nv],
            touched: 0,
            qr: PivotedQr::new(m),
            residual: vec![0.0; m],
            permuted: vec![0.0; m],
            y: vec![0.0; nv],
            step: vec![0.0; nv],
            scratch: vec![0.0; nv],
            row: vec![0.0; nv],
            lsq_work: vec![0.0; (m + nv) * nv + m + nv],
            fixed: vec![false; nv],
        }
    }

    /// Solve the stack for δ (length nv), starting from δ = 0 (which must be inside the box).
    /// Returns the number of least-squares solves (one per level plus one per pinned joint).
    pub fn solve(&mut self, stack: &Stack, delta: &mut [f64]) -> u32 {
        let nv = self.nv;
        let mut solves = 0;
        delta.fill(0.0);
        self.fixed.fill(false);
        // Z starts as a permutation: the coordinates level 1 uses first (the base and the
        // legs), so that its factorisation and the first nullspace update work on those rows
        // only; the others (upper body) pass to level 2 untouched.
        let feet = &stack.levels[0];
        let used = |c: usize| (0..feet.m).any(|i| feet.row(i, nv)[c] != 0.0);
        let mut next = 0;
        for pass in [true, false] {
            for c in (0..nv).filter(|&c| used(c) == pass) {
                self.coord[next] = c;
                next += 1;
            }
        }
        self.touched = (0..nv).filter(|&c| used(c)).count();
        self.z.fill(0.0);
        for (col, &c) in self.coord.iter().enumerate() {
            self.z[col * nv + c] = 1.0;
        }
        self.r = nv;
        let last = stack.levels.len() - 1;
        for (k, level) in stack.levels.iter().enumerate() {
            if self.r == 0 {
                break;
            }
            let m = level.m;
            let mut rank = 0;
            // Each pass either finishes the level or pins one more joint.
            for _ in 0..=nv {
                let r = self.r;
                if level.joint_selection {
                    // Row i picks joint i: (A·Z)ᵀ is a block of rows of Z.
                    for i in 0..m {
                        self.residual[i] = level.b[i] - delta[6 + i];
                        for c in 0..r {
                            self.bt[i * nv + c] = self.z[c * nv + 6 + i];
                        }
                    }
                } else {
                    for i in 0..m {
                        let a = level.row(i, nv);
                        self.residual[i] = level.b[i] - dot(a, delta);
                        if k == 0 && solves == 0 {
                            // Z is still the permutation.
                            for (b, &c) in self.bt[i * nv..i * nv + r].iter_mut().zip(&self.coord) {
                                *b = a[c];
                            }
                        } else {
                            for c in 0..r {
                                self.bt[i * nv + c] = dot(&self.z[c * nv..(c + 1) * nv], a);
                            }
                        }
                    }
                }
                // Rows of (A·Z)ᵀ that are zero stay zero through the factorisation.
                self.qr_rows = if k == 0 && solves == 0 { self.touched } else { r };
                self.qr.factor(&mut self.bt, nv, self.qr_rows, m);
                solves += 1;
                let kk = self.qr.k;
                rank = (0..kk).take_while(|&i| self.bt[i * nv + i].abs() > RANK_EPS).count();
                for i in 0..m {
                    self.permuted[i] = self.residual[self.qr.perm[i]];
                }
                let mut mu2 = self.damping * self.damping;
                if k < 2 && rank > 0 {
                    let smallest = self.bt[(rank - 1) * nv + rank - 1].abs();
                    if smallest < SINGULAR_ZONE {
                        let fade = 1.0 - (smallest / SINGULAR_ZONE).powi(2);
                        mu2 += fade * SINGULAR_DAMPING * SINGULAR_DAMPING;
                    }
                }
                self.y[..r].fill(0.0);
                damped_lsq(
                    &self.bt,
                    nv,
                    rank,
                    m,
                    &self.permuted,
                    mu2.sqrt(),
                    &mut self.lsq_work,
                    &mut self.y,
                );
                self.qr.apply_q(&self.bt, nv, self.qr_rows, &mut self.y);
                self.step.fill(0.0);
                for c in 0..r {
                    let yc = self.y[c];
                    for (s, zc) in self.step.iter_mut().zip(&self.z[c * nv..(c + 1) * nv]) {
                        *s += yc * zc;
                    }
                }
                match self.line_search(stack, delta) {
                    None => break,
                    Some(coord) => {
                        self.pin(coord);
                        if self.r == 0 {
                            break;
                        }
                    }
                }
            }
            if k < last && self.r > 0 {
                self.shrink_to_nullspace(rank);
            }
        }
        solves
    }

    /// Move δ along `self.step` as far as the box allows (at most the full step). Returns the
    /// blocking joint coordinate, pinned exactly at its bound, if the step was cut short.
    fn line_search(&mut self, stack: &Stack, delta: &mut [f64]) -> Option<usize> {
        let mut alpha = 1.0;
        let mut block = None;
        let joints = self.fixed.iter().zip(&self.step).zip(delta.iter()).enumerate().skip(6);
        for (c, ((&fixed, &p), &d)) in joints {
            if fixed {
                continue;
            }
            let (room, bound) = if p > STEP_EPS {
                (stack.hi[c] - d, stack.hi[c])
            } else if p < -STEP_EPS {
                (stack.lo[c] - d, stack.lo[c])
            } else {
                continue;
            };
            let t = (room / p).max(0.0);
            if t < alpha {
                alpha = t;
                block = Some((c, bound));
            }
        }
        for (d, p) in delta.iter_mut().zip(&self.step) {
            *d += alpha * p;
        }
        // A full or cut step lands inside the box up to one rounding of δ + α·p.
        for ((d, lo), hi) in delta.iter_mut().zip(&stack.lo).zip(&stack.hi).skip(6) {
            *d = d.clamp(*lo, *hi);
        }
        block.map(|(c, bound)| {
            delta[c] = bound;
            c
        })
    }

    /// Remove coordinate `c` from the span of Z: Z ← Z·H with H·(row c of Z)ᵀ ∥ e₀, then drop
    /// the first column, so that no remaining column moves coordinate c.
    fn pin(&mut self, c: usize) {
        let (nv, r) = (self.nv, self.r);
        self.fixed[c] = true;
        for col in 0..r {
            self.row[col] = self.z[col * nv + c];
        }
        let tau = make_reflector(&mut self.row[..r]);
        reflect_columns(&mut self.z, nv, 0, &self.row[1..r], tau, &mut self.scratch);
        self.z.copy_within(nv..r * nv, 0);
        self.r = r - 1;
        for col in 0..self.r {
            self.z[col * nv + c] = 0.0;
        }
    }

    /// Z ← Z·Q\[:, rank..\]: the directions of the current basis that the last factorised level
    /// does not use.
    fn shrink_to_nullspace(&mut self, rank: usize) {
        let (nv, r) = (self.nv, self.r);
        for step in 0..self.qr.k {
            let tail = &self.bt[step * nv + step + 1..step * nv + self.qr_rows];
            reflect_columns(&mut self.z, nv, step, tail, self.qr.tau[step], &mut self.scratch);
        }
        self.z.copy_within(rank * nv..r * nv, 0);
        self.r = r - rank;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::ClarabelStack;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        }
    }

    /// A random stack for 16 joints: dense levels 1-3, posture level 4, box ±`bound`.
    fn random_stack(seed: u64, bound: f64) -> Stack {
        let mut rng = Lcg(seed);
        let mut stack = Stack::new(16, 1);
        for level in &mut stack.levels[..3] {
            level.at.iter_mut().for_each(|a| *a = rng.next());
            level.b.iter_mut().for_each(|b| *b = 0.2 * rng.next());
        }
        stack.levels[3].b.iter_mut().for_each(|b| *b = rng.next());
        stack.lo[6..].fill(-bound);
        stack.hi[6..].fill(bound);
        stack
    }

    fn achieved(stack: &Stack, delta: &[f64]) -> Vec<f64> {
        stack.levels[..2]
            .iter()
            .flat_map(|l| (0..l.m).map(|i| dot(l.row(i, stack.nv), delta)))
            .collect()
    }

    /// Changing the targets of levels 3-4 leaves A₁·δ and A₂·δ unchanged: exactly for the
    /// nullspace solver, to the interior point's tolerance for Clarabel. Also with a tight box
    /// (joints pinned), which must hold throughout.
    #[test]
    fn lower_targets_do_not_change_what_higher_levels_achieve() {
        for (seed, bound, exact) in
            [(1, 10.0, true), (2, 10.0, true), (3, 0.3, false), (4, 0.2, false)]
        {
            let mut stack = random_stack(seed, bound);
            let mut ns = NullspaceSolver::new(&stack, 1e-8);
            let mut qp = ClarabelStack::new(&stack, 1e-8).unwrap();
            let (mut d1, mut d2) = (vec![0.0; stack.nv], vec![0.0; stack.nv]);
            ns.solve(&stack, &mut d1);
            let (mut q1, mut q2) = (vec![0.0; stack.nv], vec![0.0; stack.nv]);
            qp.solve(&stack, &mut q1).unwrap();
            let mut rng = Lcg(seed + 100);
            stack.levels[2].b[0] = 5.0 * rng.next();
            stack.levels[3].b.iter_mut().for_each(|b| *b = 3.0 * rng.next());
            ns.solve(&stack, &mut d2);
            qp.solve(&stack, &mut q2).unwrap();
            let diff = |a: &[f64], b: &[f64]| {
                achieved(&stack, a)
                    .iter()
                    .zip(achieved(&stack, b))
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            };
            let (ns_diff, qp_diff) = (diff(&d1, &d2), diff(&q1, &q2));
            assert!(ns_diff < 1e-12, "seed {seed}: nullspace changed levels 1-2 by {ns_diff:e}");
            assert!(qp_diff < 1e-6, "seed {seed}: clarabel changed levels 1-2 by {qp_diff:e}");
            // The lower levels did change the solution.
            let moved = d1.iter().zip(&d2).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                moved > if exact { 1e-3 } else { 1e-6 },
                "seed {seed}: lower levels moved {moved:e}"
            );
            for d in [&d1, &d2] {
                let inside =
                    d.iter().zip(&stack.lo).zip(&stack.hi).all(|((d, lo), hi)| lo <= d && d <= hi);
                assert!(inside, "seed {seed}: box left");
            }
            let pinned =
                (6..stack.nv).filter(|&c| d2[c] == stack.lo[c] || d2[c] == stack.hi[c]).count();
            assert_eq!(pinned > 0, !exact, "seed {seed}: {pinned} joints at a bound");
            if exact {
                // 12 + 6 rows in 22 unknowns, no bound active: levels 1-2 met exactly.
                let residual = stack.linear_residual(0, &d2).max(stack.linear_residual(1, &d2));
                assert!(residual < 1e-10, "seed {seed}: residual {residual:e}");
            }
        }
    }
}
