//! Split sums for host kernels: eight independent accumulators, which the
//! compiler vectorises (one f32 chain does not). Rounding is that of a tree
//! of eight lanes, not of the WGSL's single chain; the tests' tolerances
//! against the CPU twins cover it.

const LANES: usize = 8;

/// Σ f(v) over `x`.
#[inline(always)]
pub fn sum_of(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let chunks = x.chunks_exact(LANES);
    let tail = chunks.remainder();
    for ch in chunks {
        for (a, &v) in acc.iter_mut().zip(ch) {
            *a += f(v);
        }
    }
    acc.iter().sum::<f32>() + tail.iter().map(|&v| f(v)).sum::<f32>()
}

/// Σ x.
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    sum_of(x, |v| v)
}

/// Σ (x − mean)².
#[inline(always)]
pub fn sum_sq_dev(x: &[f32], mean: f32) -> f32 {
    sum_of(x, |v| (v - mean) * (v - mean))
}
