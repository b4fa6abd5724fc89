//! The linearised stack of tasks of one solver pass: four strict levels (eq. 14), each a set
//! of rows aᵢᵀ·δ = bᵢ in the generalised displacement δ = v·dt (base linear \[m\], base angular
//! \[rad\], joints \[rad or m\]), and the joint box lo ≤ δ_q ≤ hi that encodes the position and
//! velocity limits of this tick.

/// The four priority levels of eq. 14, highest first.
pub const LEVEL_NAMES: [&str; 4] = [
    "level 1 (feet)",
    "level 2 (CoM + waist)",
    "level 3 (torso roll, yaw momentum)",
    "level 4 (posture)",
];

/// One level: `m` rows; row i is `at[i·nv .. (i+1)·nv]` (so the buffer holds Aᵀ, column-major)
/// with target `b[i]`.
#[derive(Clone, Debug)]
pub struct Level {
    pub at: Vec<f64>,
    pub b: Vec<f64>,
    pub m: usize,
    /// Row i is the unit vector of joint i (coordinate 6 + i): solvers may skip the products.
    pub joint_selection: bool,
}

impl Level {
    fn new(nv: usize, m: usize) -> Self {
        Level { at: vec![0.0; nv * m], b: vec![0.0; m], m, joint_selection: false }
    }

    /// Row `i` of the task matrix (length nv).
    pub fn row(&self, i: usize, nv: usize) -> &[f64] {
        &self.at[i * nv..(i + 1) * nv]
    }
}

/// The stack of one pass: levels and box. Allocated once per robot.
#[derive(Clone, Debug)]
pub struct Stack {
    pub nv: usize,
    pub levels: [Level; 4],
    /// Lower / upper bound on δ per coordinate; ∓∞ for the six base coordinates.
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl Stack {
    /// Buffers for `nq` joints: 12 feet rows, 6 CoM + waist rows, `level3` rows at level 3
    /// (torso roll, and the yaw momentum if 2), `nq` posture rows.
    pub fn new(nq: usize, level3: usize) -> Self {
        let nv = 6 + nq;
        let mut lo = vec![f64::NEG_INFINITY; nv];
        let mut hi = vec![f64::INFINITY; nv];
        lo[6..].fill(0.0);
        hi[6..].fill(0.0);
        let mut posture = Level::new(nv, nq);
        for j in 0..nq {
            posture.at[j * nv + 6 + j] = 1.0;
        }
        posture.joint_selection = true;
        Stack {
            nv,
            levels: [Level::new(nv, 12), Level::new(nv, 6), Level::new(nv, level3), posture],
            lo,
            hi,
        }
    }

    /// Take joints `joints` (mimic joints, no DoF of their own) out of the posture level: their
    /// rows become zero (their targets are kept at zero by the caller).
    pub fn drop_posture_rows(&mut self, joints: impl IntoIterator<Item = usize>) {
        let (nv, posture) = (self.nv, &mut self.levels[3]);
        for j in joints {
            posture.at[j * nv..(j + 1) * nv].fill(0.0);
            posture.joint_selection = false;
        }
    }

    /// Largest number of rows of any level.
    pub fn max_rows(&self) -> usize {
        self.levels.iter().map(|l| l.m).max().unwrap_or(0)
    }

    /// max |b − A·x| over the rows of level `k` \[m or rad\].
    pub fn linear_residual(&self, k: usize, x: &[f64]) -> f64 {
        let l = &self.levels[k];
        (0..l.m).map(|i| (l.b[i] - dot(l.row(i, self.nv), x)).abs()).fold(0.0, f64::max)
    }

    /// Number of rows of all levels above `k`.
    pub fn rows_above(&self, k: usize) -> usize {
        self.levels[..k].iter().map(|l| l.m).sum()
    }
}

/// aᵀ·x.
pub fn dot(a: &[f64], x: &[f64]) -> f64 {
    a.iter().zip(x).map(|(a, x)| a * x).sum()
}
