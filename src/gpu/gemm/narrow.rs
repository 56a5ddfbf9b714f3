//! Tall, narrow products on the host: C = A·B (+ beta·C) for many rows of
//! A (row-contiguous) against a small B (N ≤ 64 columns, K ≤ 1024): the
//! set-abstraction edge MLPs (100 352 × 64 × 64 in the paper's SA1). sgemm
//! packs every row of A once for a B that fits in L1, which makes these
//! products memory-bound at a quarter of the CPU's rate; here B is packed
//! once per task into zero-padded 16-column panels and A is read in place,
//! six rows at a time, by an AVX2 + FMA register block (6 × 16 floats in
//! 12 registers). Machines without AVX2 + FMA use sgemm (`available`).

/// Rows and columns of one register block.
const MR: usize = 6;
const NR: usize = 16;

/// The widest B this path takes (its packed panels stay in L1 / L2).
pub(super) const MAX_N: usize = 64;
pub(super) const MAX_K: usize = 1024;

/// Whether this CPU runs the AVX2 + FMA block (checked once).
pub(super) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static HAS: OnceLock<bool> = OnceLock::new();
        *HAS.get_or_init(|| {
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// B (K × N, any strides) into `panels`: panel p holds columns 16p..16p+16
/// as K rows of 16 floats, columns past N zero.
///
/// # Safety
/// B's element (k, j) is at `b + k·b_rs + j·b_cs` for k < K, j < N.
pub(super) unsafe fn pack_b(
    b: *const f32,
    b_rs: isize,
    b_cs: isize,
    k: usize,
    n: usize,
    panels: &mut Vec<f32>,
) {
    let np = n.div_ceil(NR);
    panels.clear();
    panels.resize(np * k * NR, 0.0);
    for p in 0..np {
        let panel = &mut panels[p * k * NR..(p + 1) * k * NR];
        for (kk, row) in panel.chunks_exact_mut(NR).enumerate() {
            for (l, v) in row.iter_mut().enumerate().take(n - (p * NR).min(n)) {
                *v = *b.offset(kk as isize * b_rs + (p * NR + l) as isize * b_cs);
            }
        }
    }
}

/// C (rows × N, rows `c_rs` apart) = A·B (+ beta·C), A's rows contiguous
/// and `a_rs` apart, B packed by [`pack_b`]; `tail` is scratch for the last
/// rows that do not fill a block.
///
/// # Safety
/// `available()` is true; A holds `rows` rows of K floats; C holds `rows`
/// rows of N floats that no other thread touches.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn gemm(
    a: *const f32,
    a_rs: usize,
    k: usize,
    panels: &[f32],
    n: usize,
    c: *mut f32,
    c_rs: usize,
    rows: usize,
    beta: f32,
    tail: &mut Vec<f32>,
) {
    #[cfg(target_arch = "x86_64")]
    {
        let full = rows / MR * MR;
        for r in (0..full).step_by(MR) {
            avx::rows(
                a.add(r * a_rs),
                a_rs,
                k,
                panels,
                n,
                c.add(r * c_rs),
                c_rs,
                beta,
            );
        }
        let left = rows - full;
        if left > 0 {
            // The last rows through a zero-padded block of MR rows, then back.
            tail.clear();
            tail.resize(MR * k + MR * n, 0.0);
            let (ta, tc) = tail.split_at_mut(MR * k);
            for r in 0..left {
                let src = std::slice::from_raw_parts(a.add((full + r) * a_rs), k);
                ta[r * k..(r + 1) * k].copy_from_slice(src);
                if beta != 0.0 {
                    let dst = std::slice::from_raw_parts(c.add((full + r) * c_rs), n);
                    tc[r * n..(r + 1) * n].copy_from_slice(dst);
                }
            }
            avx::rows(ta.as_ptr(), k, k, panels, n, tc.as_mut_ptr(), n, beta);
            for r in 0..left {
                let dst = std::slice::from_raw_parts_mut(c.add((full + r) * c_rs), n);
                dst.copy_from_slice(&tc[r * n..(r + 1) * n]);
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (a, a_rs, k, panels, n, c, c_rs, rows, beta, tail);
        unreachable!("the narrow path runs only where available() is true");
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::{MR, NR};
    use std::arch::x86_64::*;

    /// MR rows of C, every 16-column panel: 12 accumulators, two panel loads
    /// and one broadcast per k.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn rows(
        a: *const f32,
        a_rs: usize,
        k: usize,
        panels: &[f32],
        n: usize,
        c: *mut f32,
        c_rs: usize,
        beta: f32,
    ) {
        for p in 0..n.div_ceil(NR) {
            let bp = panels.as_ptr().add(p * k * NR);
            let mut acc = [[_mm256_setzero_ps(); 2]; MR];
            for kk in 0..k {
                let b0 = _mm256_loadu_ps(bp.add(kk * NR));
                let b1 = _mm256_loadu_ps(bp.add(kk * NR + 8));
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = _mm256_broadcast_ss(&*a.add(r * a_rs + kk));
                    acc_r[0] = _mm256_fmadd_ps(x, b0, acc_r[0]);
                    acc_r[1] = _mm256_fmadd_ps(x, b1, acc_r[1]);
                }
            }
            let col0 = p * NR;
            let width = (n - col0).min(NR);
            for (r, acc_r) in acc.iter().enumerate() {
                let out = c.add(r * c_rs + col0);
                if width == NR {
                    let (mut v0, mut v1) = (acc_r[0], acc_r[1]);
                    if beta != 0.0 {
                        let s = _mm256_set1_ps(beta);
                        v0 = _mm256_fmadd_ps(s, _mm256_loadu_ps(out), v0);
                        v1 = _mm256_fmadd_ps(s, _mm256_loadu_ps(out.add(8)), v1);
                    }
                    _mm256_storeu_ps(out, v0);
                    _mm256_storeu_ps(out.add(8), v1);
                } else {
                    let mut lanes = [0.0f32; NR];
                    _mm256_storeu_ps(lanes.as_mut_ptr(), acc_r[0]);
                    _mm256_storeu_ps(lanes.as_mut_ptr().add(8), acc_r[1]);
                    for (l, v) in lanes.iter().enumerate().take(width) {
                        let o = out.add(l);
                        *o = if beta != 0.0 { beta * *o + v } else { *v };
                    }
                }
            }
        }
    }
}
