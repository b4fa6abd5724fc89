//! SplitMix64: small, deterministic pseudo-random numbers for tests and probes (a failing
//! seed reproduces). Not for anything secret.

/// A SplitMix64 generator.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in \[0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in \[lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform in 0..n (0 for n = 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// `bytes` damaged as a faulty link or a hostile peer would: one to four of a bit flip,
    /// a random byte, a truncation, an inserted byte, or 8 bytes (a length field, say) set
    /// huge.
    pub fn mutate(&mut self, bytes: &[u8]) -> Vec<u8> {
        let mut b = bytes.to_vec();
        for _ in 0..1 + self.below(4) {
            match self.below(5) {
                0 if !b.is_empty() => {
                    let i = self.below(b.len());
                    b[i] ^= 1 << self.below(8);
                }
                1 if !b.is_empty() => {
                    let i = self.below(b.len());
                    b[i] = self.next_u64() as u8;
                }
                2 => b.truncate(self.below(b.len() + 1)),
                3 => {
                    let i = self.below(b.len() + 1);
                    b.insert(i, self.next_u64() as u8);
                }
                _ if b.len() >= 8 => {
                    let i = self.below(b.len() - 7);
                    let huge = u64::MAX - self.below(1000) as u64;
                    b[i..i + 8].copy_from_slice(&huge.to_le_bytes());
                }
                _ => {}
            }
        }
        b
    }
}
