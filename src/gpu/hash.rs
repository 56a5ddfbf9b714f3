//! The counter-based hash of `shaders/hash.wgsl` and its CPU twin: a pure
//! function of (seed, index), so a random draw (a dropout mask, a surface
//! sample) is recomputed rather than stored. Below the models and training,
//! which both draw from it.

pub const WGSL: &str = include_str!("../../shaders/hash.wgsl");

/// The kernels' keep threshold for `rate`: element i survives when
/// hash(seed, i) ≥ it (0 keeps everything).
pub fn threshold(rate: f64) -> u32 {
    (rate * 4_294_967_296.0).round().min(u32::MAX as f64) as u32
}

/// The kernel's hash.
pub fn hash(seed: u32, i: u32) -> u32 {
    let state = (i ^ seed.wrapping_mul(0x9e37_79b9))
        .wrapping_mul(747_796_405)
        .wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// The kernels' `uniform01`: [0, 1) from the hash's top 24 bits.
pub fn uniform01(seed: u32, i: u32) -> f64 {
    (hash(seed, i) >> 8) as f64 / 16_777_216.0
}

/// Whether element i survives at `rate` with `seed`.
pub fn keep(seed: u32, i: u32, rate: f64) -> bool {
    hash(seed, i) >= threshold(rate)
}
