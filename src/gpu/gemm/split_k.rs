//! Split-K on the host: products with a small C and a very long K (the
//! weight gradients of the SA MLPs, dW = Xᵀ·dY with K = the edge count, up
//! to 1.4 M) cut K across the tasks instead of C. Cutting C (`host.rs`'s
//! plan) makes every block of rows pack all of B again, five times B for a
//! 64 × 64 C on two threads; cut along K, each task packs its slice of A
//! and B once into a partial product, and the partials are summed once the
//! epilogue is due.

use std::sync::Mutex;

use rayon::prelude::*;

use super::GemmParams;

/// K at least this long, and at least this many times M and N, is cut.
const MIN_K: usize = 8192;
const K_OVER_MN: usize = 16;
/// Partial products held at once at most (floats): 4 tasks × 512 × 512.
const MAX_PARTIALS: usize = 1 << 20;
/// K slices are whole multiples of this (sgemm's own K block).
const K_STEP: usize = 256;

/// The partial products of the last split, kept so a step allocates nothing.
/// Taken while in use; a concurrent split (another device's) allocates its own.
static PARTIALS: Mutex<Vec<f32>> = Mutex::new(Vec::new());

/// How many K slices a product with these shapes gets, when it is cut by K
/// at all (`tasks` is how many tasks the plan wants).
pub(super) fn slices(m: usize, n: usize, k: usize, batch: usize, tasks: usize) -> Option<usize> {
    let per_batch = tasks.div_ceil(batch);
    let long = k >= MIN_K && k >= K_OVER_MN * m.max(n);
    let slices = per_batch.min(k.div_ceil(K_STEP));
    (long && slices >= 2 && batch * slices * m * n <= MAX_PARTIALS).then_some(slices)
}

/// The product's partials (one per batch and K slice, each by `product`:
/// batch, first k, slice length, out m × n), then per row of C: their sum,
/// through the epilogue into C (`finish`: batch, row, the summed row).
pub(super) fn gemm(
    p: &GemmParams,
    batch: usize,
    slices: usize,
    product: impl Fn(usize, usize, usize, &mut [f32]) + Sync,
    finish: impl Fn(usize, usize, &mut [f32]) + Sync,
) {
    let (m, n, k) = (p.m as usize, p.n as usize, p.k as usize);
    let slice_k = k.div_ceil(slices).div_ceil(K_STEP) * K_STEP;
    let mut partials = std::mem::take(&mut *PARTIALS.lock().unwrap_or_else(|e| e.into_inner()));
    partials.clear();
    partials.resize(batch * slices * m * n, 0.0);
    partials
        .par_chunks_mut(m * n)
        .enumerate()
        .for_each(|(i, out)| {
            let (bt, s) = (i / slices, i % slices);
            let k0 = (s * slice_k).min(k);
            let kk = slice_k.min(k - k0);
            if kk > 0 {
                product(bt, k0, kk, out); // a trailing slice past K stays zero
            }
        });
    // Sum the slices into the first partial of each batch, then finish its rows.
    partials
        .par_chunks_mut(slices * m * n)
        .enumerate()
        .for_each(|(bt, group)| {
            let (first, rest) = group.split_at_mut(m * n);
            for part in rest.chunks_exact(m * n) {
                for (s, v) in first.iter_mut().zip(part) {
                    *s += v;
                }
            }
            for (r, row) in first.chunks_exact_mut(n).enumerate() {
                finish(bt, r, row);
            }
        });
    *PARTIALS.lock().unwrap_or_else(|e| e.into_inner()) = partials;
}
