//! The CPU GEMM library behind every host product: `c = alpha·a·b + beta·c`
//! on strided f32 views, single-threaded (the callers split C or K across
//! rayon's threads themselves). It is the `gemm` crate, whose micro-kernels
//! are chosen at run time (AVX-512 where the CPU has it, else AVX2 + FMA,
//! NEON, scalar); `matrixmultiply`'s sgemm, used before, stops at AVX2 and
//! ran the transformer's M = 100 products at 69–90 GFLOP/s per thread against
//! 105–111 on this project's AVX-512 machines (BENCHMARKS.md, "the host GEMM
//! library"). The argument order is sgemm's, so call sites read the same.

/// `c (m × n) = alpha · a (m × k) · b (k × n) + beta · c`; element (i, j) of
/// a matrix is at `ptr + i·rs + j·cs`. With `beta == 0` C is not read (it
/// may hold anything, NaN included).
///
/// # Safety
/// Every element the strides name lies inside its allocation, and C does not
/// overlap A or B.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn sgemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: *const f32,
    a_rs: isize,
    a_cs: isize,
    b: *const f32,
    b_rs: isize,
    b_cs: isize,
    beta: f32,
    c: *mut f32,
    c_rs: isize,
    c_cs: isize,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        // An empty sum: C = beta·C (gemm would leave C untouched).
        for i in 0..m as isize {
            for j in 0..n as isize {
                let at = c.offset(i * c_rs + j * c_cs);
                *at = if beta == 0.0 { 0.0 } else { beta * *at };
            }
        }
        return;
    }
    // gemm's convention: dst = alpha_g·dst + beta_g·lhs·rhs, dst read only
    // when asked; its strides come column stride first.
    gemm::gemm(
        m,
        n,
        k,
        c,
        c_cs,
        c_rs,
        beta != 0.0,
        a,
        a_cs,
        a_rs,
        b,
        b_cs,
        b_rs,
        beta,
        alpha,
        false,
        false,
        false,
        gemm::Parallelism::None,
    );
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::sgemm;

    /// Seeded values in [−1, 1) (gpu/ sits below `testing`, so its own).
    fn uniform(rng: &mut rand_chacha::ChaCha8Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// Against a plain triple loop in f64, over transposed, strided and
    /// accumulating views, K = 0 included.
    #[test]
    fn matches_a_triple_loop_on_strided_views() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for &(m, k, n, ta, tb, beta) in &[
            (1, 5, 3, false, false, 0.0),
            (7, 0, 4, false, true, 0.5),
            (13, 33, 17, true, false, 1.0),
            (100, 64, 70, true, true, 0.0),
            (3, 300, 129, false, false, -2.0),
        ] {
            let a = uniform(&mut rng, m * k);
            let b = uniform(&mut rng, k * n);
            let c0 = uniform(&mut rng, m * n * 2);
            // A stored transposed when ta (k × m), B when tb (n × k); C with
            // a row stride of 2n (every other row-block left alone).
            let (a_rs, a_cs) = if ta { (1, m) } else { (k, 1) };
            let (b_rs, b_cs) = if tb { (1, k) } else { (n, 1) };
            let mut c = c0.clone();
            let alpha = 0.75f32;
            unsafe {
                sgemm(
                    m,
                    k,
                    n,
                    alpha,
                    a.as_ptr(),
                    a_rs as isize,
                    a_cs as isize,
                    b.as_ptr(),
                    b_rs as isize,
                    b_cs as isize,
                    beta,
                    c.as_mut_ptr(),
                    2 * n as isize,
                    1,
                );
            }
            for i in 0..m {
                for j in 0..n {
                    let dot: f64 = (0..k)
                        .map(|l| a[i * a_rs + l * a_cs] as f64 * b[l * b_rs + j * b_cs] as f64)
                        .sum();
                    let old = c0[i * 2 * n + j] as f64;
                    let want =
                        alpha as f64 * dot + if beta == 0.0 { 0.0 } else { beta as f64 * old };
                    let got = c[i * 2 * n + j] as f64;
                    assert!(
                        (got - want).abs() <= 1e-5 * (1.0 + k as f64).sqrt(),
                        "{m}x{k}x{n} ta {ta} tb {tb} beta {beta}: ({i},{j}) {got} vs {want}"
                    );
                    // The rows between C's rows are untouched.
                    assert_eq!(c[i * 2 * n + n + j], c0[i * 2 * n + n + j]);
                }
            }
        }
    }
}
