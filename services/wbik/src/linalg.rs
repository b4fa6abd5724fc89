//! Small dense kernels on column-major buffers allocated once: Householder reflectors, QR with
//! column pivoting, damped least squares. Sizes here are at most 6 + n (≈ 35), where a
//! hand-written loop over a preallocated slice beats a general library call that allocates.
//!
//! A reflector H = I − τ·v·vᵀ is stored LAPACK-style: v = \[1; tail\], `tail` in place of the
//! entries it annihilated.

/// Turn `x` into a reflector: afterwards H·x_old = \[β; 0…\], `x[0]` = β, `x[1..]` = the tail
/// of v; returns τ (0 when x_old is already a multiple of e₀).
pub fn make_reflector(x: &mut [f64]) -> f64 {
    let alpha = x[0];
    let tail_norm = x[1..].iter().map(|v| v * v).sum::<f64>().sqrt();
    if tail_norm == 0.0 {
        return 0.0;
    }
    let beta = -alpha.signum() * alpha.hypot(tail_norm);
    let scale = 1.0 / (alpha - beta);
    for v in &mut x[1..] {
        *v *= scale;
    }
    x[0] = beta;
    (beta - alpha) / beta
}

/// y ← H·y for the reflector (`tail`, `tau`); `y.len()` = 1 + `tail.len()`.
pub fn reflect(tail: &[f64], tau: f64, y: &mut [f64]) {
    if tau == 0.0 {
        return;
    }
    let s = y[0] + tail.iter().zip(&y[1..]).map(|(v, y)| v * y).sum::<f64>();
    let ts = tau * s;
    y[0] -= ts;
    for (y, v) in y[1..].iter_mut().zip(tail) {
        *y -= ts * v;
    }
}

/// Columns `col0 .. col0 + 1 + tail.len()` of the `rows`-row matrix `z` (leading dimension
/// `rows`) multiplied on the right by the reflector: Z ← Z·H. `w` is scratch of ≥ `rows`.
pub fn reflect_columns(
    z: &mut [f64],
    rows: usize,
    col0: usize,
    tail: &[f64],
    tau: f64,
    w: &mut [f64],
) {
    if tau == 0.0 {
        return;
    }
    let w = &mut w[..rows];
    w.copy_from_slice(&z[col0 * rows..(col0 + 1) * rows]);
    for (c, v) in tail.iter().enumerate() {
        let col = &z[(col0 + 1 + c) * rows..(col0 + 2 + c) * rows];
        for (wi, zi) in w.iter_mut().zip(col) {
            *wi += v * zi;
        }
    }
    for wi in w.iter_mut() {
        *wi *= tau;
    }
    for (wi, zi) in w.iter().zip(&mut z[col0 * rows..(col0 + 1) * rows]) {
        *zi -= wi;
    }
    for (c, v) in tail.iter().enumerate() {
        let col = &mut z[(col0 + 1 + c) * rows..(col0 + 2 + c) * rows];
        for (wi, zi) in w.iter().zip(col) {
            *zi -= v * wi;
        }
    }
}

/// Householder QR with column pivoting, M·Π = Q·R, of an `rows` × `cols` matrix stored in
/// place (leading dimension `ld`). Buffers sized once for `max_cols` columns.
#[derive(Clone, Debug)]
pub struct PivotedQr {
    pub tau: Vec<f64>,
    /// `perm[k]`: the original column now in position k.
    pub perm: Vec<usize>,
    /// min(rows, cols) of the last factorisation.
    pub k: usize,
}

impl PivotedQr {
    pub fn new(max_cols: usize) -> Self {
        PivotedQr { tau: vec![0.0; max_cols], perm: vec![0; max_cols], k: 0 }
    }

    /// Factorise in place: afterwards the upper trapezoid of `m` holds R, the part below the
    /// diagonal the reflector tails.
    pub fn factor(&mut self, m: &mut [f64], ld: usize, rows: usize, cols: usize) {
        let k = rows.min(cols);
        self.k = k;
        for (c, p) in self.perm[..cols].iter_mut().enumerate() {
            *p = c;
        }
        for step in 0..k {
            // Pivot: the remaining column of largest norm below row `step` (recomputed: these
            // matrices are tiny, and downdated norms are a source of error).
            let norm2 =
                |c: usize| m[c * ld + step..c * ld + rows].iter().map(|v| v * v).sum::<f64>();
            let (best, _) = (step..cols)
                .map(|c| (c, norm2(c)))
                .fold((step, -1.0), |acc, x| if x.1 > acc.1 { x } else { acc });
            if best != step {
                for r in 0..rows {
                    m.swap(step * ld + r, best * ld + r);
                }
                self.perm.swap(step, best);
            }
            let (head, rest) = m.split_at_mut((step + 1) * ld);
            let col = &mut head[step * ld + step..step * ld + rows];
            let tau = make_reflector(col);
            self.tau[step] = tau;
            let tail = &col[1..];
            for c in 0..cols - step - 1 {
                let y = &mut rest[c * ld + step..c * ld + rows];
                reflect(tail, tau, y);
            }
        }
    }

    /// y ← Q·y (y of length `rows`) for the factorisation held in `m`.
    pub fn apply_q(&self, m: &[f64], ld: usize, rows: usize, y: &mut [f64]) {
        for step in (0..self.k).rev() {
            let tail = &m[step * ld + step + 1..step * ld + rows];
            reflect(tail, self.tau[step], &mut y[step..rows]);
        }
    }
}

/// Solve the damped least-squares problem min ‖Aᵀ·y − s‖² + μ²‖y‖² for a `k` × `m` upper
/// trapezoidal A (the first `k` rows of R from [`PivotedQr`], read from `r` with leading
/// dimension `ld`) through the QR factorisation of \[Aᵀ; μ·I\] (no normal equations, so the
/// conditioning is not squared). `work` holds ≥ (m + k)·k + (m + k) values. Writes y (k).
#[allow(clippy::too_many_arguments)]
pub fn damped_lsq(
    r: &[f64],
    ld: usize,
    k: usize,
    m: usize,
    s: &[f64],
    mu: f64,
    work: &mut [f64],
    y: &mut [f64],
) {
    let rows = m + k;
    let (kmat, rest) = work.split_at_mut(rows * k);
    let rhs = &mut rest[..rows];
    for c in 0..k {
        let col = &mut kmat[c * rows..(c + 1) * rows];
        col.fill(0.0);
        // Column c of Aᵀ is row c of A: entries A[c, j] for j ≥ c (upper trapezoid).
        for j in c..m {
            col[j] = r[j * ld + c];
        }
        col[m + c] = mu;
    }
    rhs[..m].copy_from_slice(&s[..m]);
    rhs[m..].fill(0.0);
    for c in 0..k {
        let (head, tail_cols) = kmat.split_at_mut((c + 1) * rows);
        let col = &mut head[c * rows + c..];
        let tau = make_reflector(col);
        let v = &col[1..];
        for cc in 0..k - c - 1 {
            reflect(v, tau, &mut tail_cols[cc * rows + c..(cc + 1) * rows]);
        }
        reflect(v, tau, &mut rhs[c..]);
    }
    // Back substitution with the k × k upper triangle.
    for i in (0..k).rev() {
        let mut acc = rhs[i];
        for j in i + 1..k {
            acc -= kmat[j * rows + i] * y[j];
        }
        let d = kmat[i * rows + i];
        y[i] = if d != 0.0 { acc / d } else { 0.0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(rows: usize, cols: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..rows * cols)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    #[test]
    fn pivoted_qr_reconstructs_the_matrix() {
        let (rows, cols) = (7, 4);
        let a = mat(rows, cols, 3);
        let mut m = a.clone();
        let mut qr = PivotedQr::new(cols);
        qr.factor(&mut m, rows, rows, cols);
        // Q·R column by column must give A·Π.
        for k in 0..cols {
            let mut y = vec![0.0; rows];
            for r in 0..=k.min(rows - 1) {
                y[r] = m[k * rows + r];
            }
            qr.apply_q(&m, rows, rows, &mut y);
            let orig = qr.perm[k];
            for r in 0..rows {
                assert!((y[r] - a[orig * rows + r]).abs() < 1e-14);
            }
        }
        // Pivoting sorts |R_kk| in decreasing order.
        for k in 1..cols {
            assert!(m[k * rows + k].abs() <= m[(k - 1) * rows + k - 1].abs() + 1e-15);
        }
    }

    #[test]
    fn damped_lsq_matches_the_normal_equations() {
        // A: 3 × 5 upper trapezoid (k = 3, m = 5), stored with ld = 4.
        let (k, m, ld) = (3, 5, 4);
        let full = mat(ld, m, 9);
        let mut r = full.clone();
        for j in 0..m {
            for i in 0..ld {
                if i > j || i >= k {
                    r[j * ld + i] = 0.0;
                }
            }
        }
        let s = [0.3, -0.2, 0.5, 0.1, -0.4];
        let mu = 0.05;
        let mut work = vec![0.0; (m + k) * k + m + k];
        let mut y = vec![0.0; k];
        damped_lsq(&r, ld, k, m, &s, mu, &mut work, &mut y);
        // (A·Aᵀ + μ²I)·y = A·s
        for i in 0..k {
            let mut lhs = mu * mu * y[i];
            for l in 0..k {
                let aa: f64 = (0..m).map(|j| r[j * ld + i] * r[j * ld + l]).sum();
                lhs += aa * y[l];
            }
            let rhs: f64 = (0..m).map(|j| r[j * ld + i] * s[j]).sum();
            assert!((lhs - rhs).abs() < 1e-13, "row {i}: {lhs} vs {rhs}");
        }
    }

    #[test]
    fn reflect_columns_applies_h_from_the_right() {
        let rows = 4;
        let mut x = vec![0.6, -0.3, 0.2];
        let tau = make_reflector(&mut x);
        let z0 = mat(rows, 3, 5);
        let mut z = z0.clone();
        let mut w = vec![0.0; rows];
        reflect_columns(&mut z, rows, 0, &x[1..], tau, &mut w);
        // Row r of Z·H is (H·row)ᵀ since H is symmetric.
        for r in 0..rows {
            let mut row: Vec<f64> = (0..3).map(|c| z0[c * rows + r]).collect();
            reflect(&x[1..], tau, &mut row);
            for c in 0..3 {
                assert!((row[c] - z[c * rows + r]).abs() < 1e-15);
            }
        }
    }
}
