//! Timing helpers shared by the benchmark binaries in `benches/benches/`: every benchmark
//! interleaves the variants it compares in one run and reports medians, because the machines
//! are shared and noisy.

use std::time::Instant;

/// Median of `xs` (sorted in place).
pub fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 { xs[n / 2] } else { 0.5 * (xs[n / 2 - 1] + xs[n / 2]) }
}

/// The `p`-quantile of sorted `xs` (nearest rank).
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Time `batches` rounds in which every variant runs one batch of its own number of calls,
/// interleaved (variant 0 batch 0, variant 1 batch 0, …), and return each variant's per-call
/// median over its batches \[ns\].
pub fn interleaved_medians(variants: &mut [(&mut dyn FnMut(), usize)], batches: usize) -> Vec<f64> {
    let mut samples = vec![Vec::with_capacity(batches); variants.len()];
    for _ in 0..batches {
        for ((v, per_batch), s) in variants.iter_mut().zip(samples.iter_mut()) {
            let start = Instant::now();
            for _ in 0..*per_batch {
                v();
            }
            s.push(start.elapsed().as_nanos() as f64 / *per_batch as f64);
        }
    }
    samples.iter_mut().map(|s| median(s)).collect()
}
