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

/// e^x for x ≤ 0 (softmax weights after the row maximum is subtracted),
/// written so that a loop over a slice vectorises (libm's expf does not):
/// x = n·ln 2 + r with |r| ≤ ln 2 / 2, e^r by its Taylor series to r⁶
/// (relative error < 2e-7, about 2 ulp), 2ⁿ built in the exponent bits.
/// Below −87 (e^x < 1.7e-38, where f32 turns subnormal) it returns e^−87.
#[inline(always)]
pub fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n·LN2_HI is exact for |n| < 2¹⁰.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 0.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // t = ROUND + n exactly, so its bits are ROUND's plus n: 2ⁿ by integer
    // operations alone (a float → int cast, saturating in Rust, vectorises
    // poorly: GELU over a slice ran at 2.1 ns an element with it, 1.3 without).
    let biased = t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127);
    p * f32::from_bits(biased << 23)
}

/// erf(x) by Abramowitz & Stegun 7.1.26, the formula of `shaders/erf.wgsl`
/// (|error| ≤ 1.5e-7 in exact arithmetic; 5.3e-7 measured in f32), with e^(−x²) by
/// `exp_nonpositive`, so a loop over a slice vectorises: libm's erff does
/// not, and it made the GELU epilogue of MπFormer's feed-forward products
/// cost more than the products themselves (5.3 ms against ~1.4 ms for the
/// 100 × 2048 outputs of one FF-up, BENCHMARKS.md).
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_8 + t * (-1.453_152 + t * 1.061_405_4))));
    (1.0 - poly * exp_nonpositive(-z * z)).copysign(x)
}

/// `x[i] = f(x[i])`, compiled for AVX2 where the CPU has it (the build's
/// baseline is SSE2; an inlined `erf` runs ~1.3× faster eight lanes wide).
#[inline(always)]
pub fn map_in_place(x: &mut [f32], f: impl Fn(f32) -> f32) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above; std caches the answer).
        unsafe { map_in_place_avx2(x, f) };
        return;
    }
    x.iter_mut().for_each(|v| *v = f(*v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn map_in_place_avx2(x: &mut [f32], f: impl Fn(f32) -> f32) {
    x.iter_mut().for_each(|v| *v = f(*v));
}

#[cfg(test)]
mod tests {
    use super::{erf, exp_nonpositive};

    #[test]
    fn erf_is_within_6e7_of_the_exact_one() {
        let mut worst = 0.0f64;
        let mut x = -9.0f32;
        while x < 9.0 {
            worst = worst.max((erf(x) as f64 - libm::erf(x as f64)).abs());
            x += 0.000_71;
        }
        assert!(worst < 6e-7, "worst absolute error {worst:e}");
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(20.0), 1.0);
        assert_eq!(erf(-20.0), -1.0);
    }

    #[test]
    fn exp_nonpositive_is_within_a_few_ulp_of_exp_over_its_range() {
        let mut worst = 0.0f64;
        let mut x = 0.0f32;
        while x > -87.0 {
            let want = (x as f64).exp();
            let got = exp_nonpositive(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x -= 0.001_37;
        }
        assert!(worst < 3e-7, "worst relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-1000.0) > 0.0 && exp_nonpositive(-1000.0) < 2e-38);
        assert!(exp_nonpositive(f32::NEG_INFINITY) < 2e-38);
    }
}
