//! The GEMM kernels on the host device: the same `GemmParams` and bindings
//! as `shaders/gemm_common.wgsl`, computed with `matrixmultiply`'s sgemm on
//! strided views (it takes any strides, so transposes, batches and slices
//! need no copies), the epilogue (bias, activation, accumulate) fused in one
//! pass over each block of C, and the rows split across rayon's threads.

use std::cell::RefCell;

use rayon::prelude::*;

use super::{GemmParams, LEAKY_SLOPE};
use crate::gpu::HostCall;

const ACT_MASK: u32 = 3;
const HAS_BIAS: u32 = 4;
const ACCUMULATE: u32 = 8;
const ROW_NORM: u32 = 16;

/// Rows of C per task at least (smaller blocks cost more in packing than they save).
const MIN_ROWS: usize = 16;

thread_local! {
    /// Per-thread scratch: normalised rows of A, and the product before an
    /// accumulating epilogue. Grows to the largest block seen, then stays.
    static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// One block of work: rows `rows` of batch `batch`.
struct Task {
    batch: usize,
    row0: usize,
    rows: usize,
}

pub(super) fn gemm(call: &HostCall<'_>) {
    let p: GemmParams = call.params(4);
    let a = call.input::<f32>(0);
    let b = call.input::<f32>(1);
    let bias = call.input::<f32>(2);
    let c = call.shared::<f32>(3);
    let (m, n) = (p.m as usize, p.n as usize);
    let batch = call.workgroups()[2] as usize;
    if m == 0 || n == 0 || batch == 0 {
        return;
    }
    let tasks = split(m, n, p.k as usize, batch);
    let run = |t: &Task| {
        // SAFETY: tasks cover disjoint rows of C (a GEMM's C blocks do not
        // overlap), so each element of C is written by one task only.
        unsafe { block(&p, a, b, bias, c.as_mut_ptr(), t) }
    };
    if tasks.len() == 1 {
        run(&tasks[0]);
    } else {
        tasks.par_iter().for_each(run);
    }
}

/// Splits batch × M rows into about four tasks per thread.
fn split(m: usize, n: usize, k: usize, batch: usize) -> Vec<Task> {
    let threads = rayon::current_num_threads().max(1);
    let flops = 2 * m * n * k * batch;
    // Below ~1 MFLOP the threads cost more than they give.
    let want = if flops < 1 << 20 { 1 } else { 4 * threads };
    let per_batch = want.div_ceil(batch).max(1);
    let rows = m.div_ceil(per_batch).max(MIN_ROWS.min(m));
    let mut tasks = Vec::new();
    for batch in 0..batch {
        let mut row0 = 0;
        while row0 < m {
            let r = rows.min(m - row0);
            tasks.push(Task { batch, row0, rows: r });
            row0 += r;
        }
    }
    tasks
}

/// C rows `t.row0 .. t.row0 + t.rows` of batch `t.batch`.
///
/// # Safety
/// `c` points at C's buffer; no other thread touches these rows.
unsafe fn block(p: &GemmParams, a: &[f32], b: &[f32], bias: &[f32], c: *mut f32, t: &Task) {
    let (n, k) = (p.n as usize, p.k as usize);
    let (rows, bt) = (t.rows, t.batch);
    let flags = p.flags;
    let a_base = p.a_off as usize + bt * p.a_bs as usize + t.row0 * p.a_rs as usize;
    let b_base = p.b_off as usize + bt * p.b_bs as usize;
    let c_base = p.c_off as usize + bt * p.c_bs as usize + t.row0 * p.c_rs as usize;
    let c_rs = p.c_rs as usize;
    let act = flags & ACT_MASK;
    let accumulate = flags & ACCUMULATE != 0;
    let bias = (flags & HAS_BIAS != 0).then(|| &bias[p.bias_off as usize..p.bias_off as usize + n]);

    SCRATCH.with(|s| {
        let (norm, product) = &mut *s.borrow_mut();
        // A's rows, normalised first when the kernel does LayerNorm on the fly.
        let (a_ptr, a_rs, a_cs) = if flags & ROW_NORM != 0 {
            normalise_rows(a, a_base, p.a_rs as usize, p.a_cs as usize, rows, k, p.eps, norm);
            (norm.as_ptr(), k as isize, 1isize)
        } else {
            (a.as_ptr().add(a_base), p.a_rs as isize, p.a_cs as isize)
        };
        let b_ptr = b.as_ptr().add(b_base);
        let (b_rs, b_cs) = (p.b_rs as isize, p.b_cs as isize);
        let c_ptr = c.add(c_base);
        // Plain or accumulating without an activation: sgemm's beta does it.
        if act == 0 || !accumulate {
            let beta = if accumulate { 1.0 } else { 0.0 };
            matrixmultiply::sgemm(
                rows, k, n, 1.0, a_ptr, a_rs, a_cs, b_ptr, b_rs, b_cs, beta, c_ptr, c_rs as isize, 1,
            );
            if bias.is_some() || act != 0 {
                for r in 0..rows {
                    let row = std::slice::from_raw_parts_mut(c_ptr.add(r * c_rs), n);
                    epilogue_in_place(row, bias, act);
                }
            }
        } else {
            // C += act(A·B + bias): the product goes to scratch first.
            product.clear();
            product.resize(rows * n, 0.0);
            matrixmultiply::sgemm(
                rows, k, n, 1.0, a_ptr, a_rs, a_cs, b_ptr, b_rs, b_cs, 0.0,
                product.as_mut_ptr(), n as isize, 1,
            );
            for r in 0..rows {
                let row = std::slice::from_raw_parts_mut(c_ptr.add(r * c_rs), n);
                let prod = &mut product[r * n..(r + 1) * n];
                epilogue_in_place(prod, bias, act);
                for (o, v) in row.iter_mut().zip(prod.iter()) {
                    *o += *v;
                }
            }
        }
    });
}

/// `rows` rows of A (K long, strided) normalised to mean 0, variance 1 with
/// `eps` (two passes, as the WGSL's statistics), into `out` row-major.
#[allow(clippy::too_many_arguments)]
fn normalise_rows(a: &[f32], base: usize, rs: usize, cs: usize, rows: usize, k: usize, eps: f32, out: &mut Vec<f32>) {
    out.clear();
    out.resize(rows * k, 0.0);
    for r in 0..rows {
        let dst = &mut out[r * k..(r + 1) * k];
        for (j, d) in dst.iter_mut().enumerate() {
            *d = a[base + r * rs + j * cs];
        }
        let mean = dst.iter().sum::<f32>() / k as f32;
        let var = dst.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / k as f32;
        let inv = 1.0 / (var + eps).sqrt();
        for d in dst.iter_mut() {
            *d = (*d - mean) * inv;
        }
    }
}

/// v ← act(v + bias) over one row.
fn epilogue_in_place(row: &mut [f32], bias: Option<&[f32]>, act: u32) {
    if let Some(bias) = bias {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
    match act {
        1 => row.iter_mut().for_each(|v| *v = v.max(0.0)),
        2 => row.iter_mut().for_each(|v| *v = gelu(*v)),
        3 => row.iter_mut().for_each(|v| {
            if *v <= 0.0 {
                *v *= LEAKY_SLOPE
            }
        }),
        _ => {}
    }
}

/// The exact erf form, as PyTorch's `nn.GELU()` and the WGSL epilogue.
pub(crate) fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2))
}
