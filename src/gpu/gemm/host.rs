//! The GEMM kernels on the host device: the same `GemmParams` and bindings
//! as `shaders/gemm_common.wgsl`, computed with the CPU GEMM library (`cpu_sgemm`) on
//! strided views (it takes any strides, so transposes, batches and slices
//! need no copies), the epilogue (bias, activation, accumulate) fused in one
//! pass over each block of C, and the rows split across rayon's threads.

use std::cell::RefCell;

use rayon::prelude::*;

use super::{cpu_sgemm, narrow, split_k, GemmParams, LEAKY_SLOPE};
use crate::gpu::host::lanes;
use crate::gpu::HostCall;

const ACT_MASK: u32 = 3;
const HAS_BIAS: u32 = 4;
const ACCUMULATE: u32 = 8;
const ROW_NORM: u32 = 16;

/// Rows of C per task at least (smaller blocks cost more in packing than they save).
const MIN_ROWS: usize = 16;
/// Columns of C per task at least when a short, wide product is split by columns.
const MIN_COLS: usize = 64;
/// Products with at most this many rows run as matrix-vector products: sgemm
/// would pack all of B for one or two rows of A (MπNets' fc layers, the
/// decoders, the last encoder layer's action token).
const GEMV_ROWS: usize = 4;
/// Blocks with at least this many rows and a narrow B take the narrow path
/// (`narrow.rs`); fewer rows do not repay packing B.
const NARROW_MIN_ROWS: usize = 64;

/// Per-thread scratch; each grows to the largest block seen, then stays.
struct Scratch {
    /// Normalised (or gathered) rows of A.
    norm: Vec<f32>,
    /// The product before an accumulating epilogue.
    product: Vec<f32>,
    /// B packed for the narrow path, and its tail block.
    panels: Vec<f32>,
    tail: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = const {
        RefCell::new(Scratch {
            norm: Vec::new(),
            product: Vec::new(),
            panels: Vec::new(),
            tail: Vec::new(),
        })
    };
}

/// One block of C: rows `row0..row0 + rows`, columns `col0..col0 + cols` of batch `batch`.
#[derive(Clone, Copy)]
struct Task {
    batch: usize,
    row0: usize,
    rows: usize,
    col0: usize,
    cols: usize,
}

/// How C is cut into tasks: every batch into row blocks × column blocks.
/// sgemm packs its block's rows of A and its columns of B, so each row
/// block packs B's columns again and each column block A's rows: the cut is
/// the one of the wanted task count that packs the fewest elements
/// (M · column blocks + N · row blocks). Tall products (the SA edges) split
/// by rows, short wide ones (the transformer at batch 1) by columns.
struct Plan {
    batch: usize,
    m: usize,
    n: usize,
    row_block: usize,
    col_block: usize,
}

/// How many tasks a product is worth: below ~1 MFLOP the threads cost more
/// than they give; above, twice the threads evens out a thread slowed by
/// another process.
fn wanted_tasks(m: usize, n: usize, k: usize, batch: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    if 2 * m * n * k * batch < 1 << 20 {
        1
    } else {
        2 * threads
    }
}

impl Plan {
    fn new(m: usize, n: usize, k: usize, batch: usize) -> Plan {
        let want = wanted_tasks(m, n, k, batch);
        let per_batch = want.div_ceil(batch).max(1);
        let (row_block, col_block) = if m <= GEMV_ROWS {
            (m, n.div_ceil(per_batch).max(MIN_COLS.min(n)))
        } else {
            (1..=per_batch)
                .filter(|row_tasks| per_batch.is_multiple_of(*row_tasks))
                .map(|row_tasks| {
                    let rows = m.div_ceil(row_tasks).max(MIN_ROWS.min(m));
                    let cols = n.div_ceil(per_batch / row_tasks).max(MIN_COLS.min(n));
                    (rows, cols)
                })
                // As many tasks as wanted (the minimum block sizes may allow
                // fewer), then the least packing.
                .min_by_key(|&(rows, cols)| {
                    let (rt, ct) = (m.div_ceil(rows), n.div_ceil(cols));
                    (per_batch - (rt * ct).min(per_batch), m * ct + n * rt)
                })
                .expect("per_batch ≥ 1")
        };
        Plan {
            batch,
            m,
            n,
            row_block,
            col_block,
        }
    }

    fn row_tasks(&self) -> usize {
        self.m.div_ceil(self.row_block)
    }
    fn col_tasks(&self) -> usize {
        self.n.div_ceil(self.col_block)
    }
    fn count(&self) -> usize {
        self.batch * self.row_tasks() * self.col_tasks()
    }
    fn task(&self, i: usize) -> Task {
        let (rt, ct) = (self.row_tasks(), self.col_tasks());
        let (batch, rest) = (i / (rt * ct), i % (rt * ct));
        let (r, c) = (rest / ct, rest % ct);
        let (row0, col0) = (r * self.row_block, c * self.col_block);
        Task {
            batch,
            row0,
            rows: self.row_block.min(self.m - row0),
            col0,
            cols: self.col_block.min(self.n - col0),
        }
    }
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
    if p.flags & ROW_NORM == 0 {
        if let Some(slices) = split_k::slices(
            m,
            n,
            p.k as usize,
            batch,
            wanted_tasks(m, n, p.k as usize, batch),
        ) {
            let c_addr = c.as_mut_ptr() as usize;
            let product = |bt: usize, k0: usize, kk: usize, out: &mut [f32]| {
                // SAFETY: the bindings are the host GEMM's checked ones.
                unsafe { slice_product(&p, a, b, bt, k0, kk, out) }
            };
            let finish = |bt: usize, r: usize, row: &mut [f32]| {
                // SAFETY: each (batch, row) of C is finished once, by one task.
                unsafe { finish_row(&p, bias, c_addr as *mut f32, bt, r, row) }
            };
            split_k::gemm(&p, batch, slices, product, finish);
            return;
        }
    }
    let plan = Plan::new(m, n, p.k as usize, batch);
    let run = |i: usize| {
        // SAFETY: tasks cover disjoint blocks of C (a GEMM's C blocks do not
        // overlap), so each element of C is written by one task only.
        unsafe { block(&p, a, b, bias, c.as_mut_ptr(), plan.task(i)) }
    };
    match plan.count() {
        1 => run(0),
        count => (0..count).into_par_iter().for_each(run),
    }
}

/// One task's block of C.
///
/// # Safety
/// `c` points at C's buffer; no other thread touches this block.
unsafe fn block(p: &GemmParams, a: &[f32], b: &[f32], bias: &[f32], c: *mut f32, t: Task) {
    let k = p.k as usize;
    let (rows, cols, bt) = (t.rows, t.cols, t.batch);
    let flags = p.flags;
    let a_base = p.a_off as usize + bt * p.a_bs as usize + t.row0 * p.a_rs as usize;
    let b_base = p.b_off as usize + bt * p.b_bs as usize + t.col0 * p.b_cs as usize;
    let c_base = p.c_off as usize + bt * p.c_bs as usize + t.row0 * p.c_rs as usize + t.col0;
    let c_rs = p.c_rs as usize;
    let act = flags & ACT_MASK;
    let accumulate = flags & ACCUMULATE != 0;
    let bias = (flags & HAS_BIAS != 0).then(|| {
        let at = p.bias_off as usize + t.col0;
        &bias[at..at + cols]
    });
    let (a_rs, a_cs) = (p.a_rs as usize, p.a_cs as usize);
    let (b_rs, b_cs) = (p.b_rs as isize, p.b_cs as isize);
    let b_ptr = b.as_ptr().add(b_base);
    let c_ptr = c.add(c_base);

    SCRATCH.with(|s| {
        let Scratch {
            norm,
            product,
            panels,
            tail,
        } = &mut *s.borrow_mut();
        let gemv = rows <= GEMV_ROWS && (b_cs == 1 || b_rs == 1);
        // A's rows, normalised first when the kernel does LayerNorm on the
        // fly; gathered contiguous for the matrix-vector path.
        let (a_ptr, a_rs, a_cs) = if flags & ROW_NORM != 0 {
            normalise_rows(a, a_base, a_rs, a_cs, rows, k, p.eps, norm);
            (norm.as_ptr(), k, 1)
        } else if gemv && a_cs != 1 {
            gather_rows(a, a_base, a_rs, a_cs, rows, k, norm);
            (norm.as_ptr(), k, 1)
        } else {
            (a.as_ptr().add(a_base), a_rs, a_cs)
        };
        // The product into C (plain, or accumulating without an activation,
        // where beta does it) or into scratch (an accumulating epilogue).
        let direct = act == 0 || !accumulate;
        let (out, out_rs) = if direct {
            (c_ptr, c_rs)
        } else {
            product.clear();
            product.resize(rows * cols, 0.0);
            (product.as_mut_ptr(), cols)
        };
        let beta = if direct && accumulate { 1.0 } else { 0.0 };
        let narrow = !gemv
            && a_cs == 1
            && rows >= NARROW_MIN_ROWS
            && cols <= narrow::MAX_N
            && k <= narrow::MAX_K
            && narrow::available();
        if narrow {
            narrow::pack_b(b_ptr, b_rs, b_cs, k, cols, panels);
            narrow::gemm(a_ptr, a_rs, k, panels, cols, out, out_rs, rows, beta, tail);
        } else if gemv {
            for r in 0..rows {
                let x = std::slice::from_raw_parts(a_ptr.add(r * a_rs), k);
                let y = std::slice::from_raw_parts_mut(out.add(r * out_rs), cols);
                if b_cs == 1 {
                    vec_times_rows(x, b_ptr, b_rs as usize, y, beta);
                } else {
                    vec_dot_columns(x, b_ptr, b_cs as usize, y, beta);
                }
            }
        } else {
            cpu_sgemm::sgemm(
                rows,
                k,
                cols,
                1.0,
                a_ptr,
                a_rs as isize,
                a_cs as isize,
                b_ptr,
                b_rs,
                b_cs,
                beta,
                out,
                out_rs as isize,
                1,
            );
        }
        for r in 0..rows {
            let row = std::slice::from_raw_parts_mut(c_ptr.add(r * c_rs), cols);
            if direct {
                if bias.is_some() || act != 0 {
                    epilogue_in_place(row, bias, act);
                }
            } else {
                let prod = &mut product[r * cols..(r + 1) * cols];
                epilogue_in_place(prod, bias, act);
                for (o, v) in row.iter_mut().zip(prod.iter()) {
                    *o += *v;
                }
            }
        }
    });
}

/// `out` (M × N, row-major) = A(·, k0..k0+kk) · B(k0..k0+kk, ·) of batch
/// `bt`: one slice of a split-K product, by matrix-vector products for a
/// few rows (as `block`) and sgemm otherwise.
///
/// # Safety
/// `a` and `b` hold the operands as `p` describes them.
unsafe fn slice_product(
    p: &GemmParams,
    a: &[f32],
    b: &[f32],
    bt: usize,
    k0: usize,
    kk: usize,
    out: &mut [f32],
) {
    let (m, n) = (p.m as usize, p.n as usize);
    let (a_rs, a_cs) = (p.a_rs as usize, p.a_cs as usize);
    let (b_rs, b_cs) = (p.b_rs as usize, p.b_cs as usize);
    let a_base = p.a_off as usize + bt * p.a_bs as usize + k0 * a_cs;
    let b_ptr = b
        .as_ptr()
        .add(p.b_off as usize + bt * p.b_bs as usize + k0 * b_rs);
    if m <= GEMV_ROWS && (b_cs == 1 || b_rs == 1) {
        SCRATCH.with(|s| {
            let norm = &mut s.borrow_mut().norm;
            gather_rows(a, a_base, a_rs, a_cs, m, kk, norm);
            for (x, y) in norm.chunks_exact(kk).zip(out.chunks_exact_mut(n)) {
                if b_cs == 1 {
                    vec_times_rows(x, b_ptr, b_rs, y, 0.0);
                } else {
                    vec_dot_columns(x, b_ptr, b_cs, y, 0.0);
                }
            }
        });
    } else {
        cpu_sgemm::sgemm(
            m,
            kk,
            n,
            1.0,
            a.as_ptr().add(a_base),
            a_rs as isize,
            a_cs as isize,
            b_ptr,
            b_rs as isize,
            b_cs as isize,
            0.0,
            out.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Row `r` of batch `bt`'s C from its finished product `row`: through the
/// epilogue, then written (or added, when accumulating) into C.
///
/// # Safety
/// `c` points at C's buffer; no other thread touches this row.
unsafe fn finish_row(
    p: &GemmParams,
    bias: &[f32],
    c: *mut f32,
    bt: usize,
    r: usize,
    row: &mut [f32],
) {
    let flags = p.flags;
    let bias = (flags & HAS_BIAS != 0).then(|| {
        let at = p.bias_off as usize;
        &bias[at..at + row.len()]
    });
    epilogue_in_place(row, bias, flags & ACT_MASK);
    let at = p.c_off as usize + bt * p.c_bs as usize + r * p.c_rs as usize;
    let out = std::slice::from_raw_parts_mut(c.add(at), row.len());
    if flags & ACCUMULATE != 0 {
        out.iter_mut().zip(row.iter()).for_each(|(o, v)| *o += v);
    } else {
        out.copy_from_slice(row);
    }
}

/// y = x·B (+ beta·y) for row-major B rows of `y.len()` columns, `rs` apart:
/// axpy over B's rows, contiguous and vectorised.
///
/// # Safety
/// B holds `x.len()` rows of `y.len()` floats at `b + k·rs`.
unsafe fn vec_times_rows(x: &[f32], b: *const f32, rs: usize, y: &mut [f32], beta: f32) {
    if beta == 0.0 {
        y.fill(0.0);
    }
    for (kk, &xv) in x.iter().enumerate() {
        let row = std::slice::from_raw_parts(b.add(kk * rs), y.len());
        for (o, &bv) in y.iter_mut().zip(row) {
            *o += xv * bv;
        }
    }
}

/// y_j = x · B(·, j) (+ beta·y_j) where column j of B is contiguous at
/// `b + j·cs` (B stored transposed, as a Linear weight): dot products with
/// eight accumulators so the compiler vectorises them.
///
/// # Safety
/// Column j of B holds `x.len()` floats at `b + j·cs` for every j < y.len().
unsafe fn vec_dot_columns(x: &[f32], b: *const f32, cs: usize, y: &mut [f32], beta: f32) {
    for (j, o) in y.iter_mut().enumerate() {
        let col = std::slice::from_raw_parts(b.add(j * cs), x.len());
        let mut acc = [0.0f32; 8];
        let (xc, cc) = (x.chunks_exact(8), col.chunks_exact(8));
        let (xr, cr) = (xc.remainder(), cc.remainder());
        for (xs, bs) in xc.zip(cc) {
            for l in 0..8 {
                acc[l] += xs[l] * bs[l];
            }
        }
        let mut dot: f32 = acc.iter().sum();
        for (xv, bv) in xr.iter().zip(cr) {
            dot += xv * bv;
        }
        *o = if beta == 0.0 { dot } else { *o + dot };
    }
}

/// `rows` rows of A (K long, strided) copied contiguous into `out`.
fn gather_rows(
    a: &[f32],
    base: usize,
    rs: usize,
    cs: usize,
    rows: usize,
    k: usize,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.extend((0..rows).flat_map(|r| (0..k).map(move |j| a[base + r * rs + j * cs])));
}

/// `rows` rows of A (K long, strided) normalised to mean 0, variance 1 with
/// `eps` (two passes, as the WGSL's statistics), into `out` row-major.
#[allow(clippy::too_many_arguments)]
fn normalise_rows(
    a: &[f32],
    base: usize,
    rs: usize,
    cs: usize,
    rows: usize,
    k: usize,
    eps: f32,
    out: &mut Vec<f32>,
) {
    out.clear();
    out.resize(rows * k, 0.0);
    for r in 0..rows {
        let dst = &mut out[r * k..(r + 1) * k];
        let start = base + r * rs;
        if cs == 1 {
            dst.copy_from_slice(&a[start..start + k]);
        } else {
            for (j, d) in dst.iter_mut().enumerate() {
                *d = a[start + j * cs];
            }
        }
        // Split sums (one f32 chain does not vectorise): a column-split
        // product normalises its rows once per task, so this runs often.
        let mean = lanes::sum(dst) / k as f32;
        let var = lanes::sum_sq_dev(dst, mean) / k as f32;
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
        2 => lanes::map_in_place(row, gelu),
        3 => row.iter_mut().for_each(|v| {
            if *v <= 0.0 {
                *v *= LEAKY_SLOPE
            }
        }),
        _ => {}
    }
}

/// The erf form, as PyTorch's `nn.GELU()`, with the WGSL epilogue's erf
/// (A&S 7.1.26, vectorisable: `lanes::erf`).
#[inline(always)]
pub(crate) fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + lanes::erf(x * std::f32::consts::FRAC_1_SQRT_2))
}
