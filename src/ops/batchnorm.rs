//! BatchNorm1d in training mode over a set-abstraction layer's real edges,
//! forward and backward (`shaders/batchnorm_train.wgsl`). Inference folds the
//! BatchNorms into the Linears (`model::sa`); training cannot, because the
//! statistics are the mini-batch's: mean and biased variance over every real
//! edge (rows that are not real, such as the unused tail of the packed edges,
//! are neither read nor written), running statistics updated with momentum
//! 0.1 and the unbiased variance, as torch.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

const SRC: &str = include_str!("../../shaders/batchnorm_train.wgsl");

/// torch's BatchNorm1d defaults.
pub const BN_MOMENTUM: f32 = 0.1;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BnParams {
    rows: u32,
    slots: u32,
    width: u32,
    _pad: u32,
    eps: f32,
    momentum: f32,
    _pad1: [u32; 2],
}

/// The tensors of one BatchNorm over edges x [R·S, C] (R centres of S slots).
pub struct BatchNormTensors<'a> {
    pub x: &'a GpuTensor<f32>,
    /// [R] real neighbours per centre (the ball query's counts).
    pub count: &'a GpuTensor<u32>,
    pub gamma: &'a GpuTensor<f32>,
    pub beta: &'a GpuTensor<f32>,
    pub y: &'a GpuTensor<f32>,
    /// [2, C]: running mean, then running variance (updated by the forward).
    pub running: &'a GpuTensor<f32>,
    pub dy: &'a GpuTensor<f32>,
    pub dx: &'a GpuTensor<f32>,
    pub dgamma: &'a GpuTensor<f32>,
    pub dbeta: &'a GpuTensor<f32>,
}

pub struct BatchNormTrain {
    stats: Dispatch,
    apply: Dispatch,
    grad_stats: Dispatch,
    grad_input: Dispatch,
    _keep: (crate::gpu::Buffer, GpuTensor<f32>, GpuTensor<f32>),
}

impl BatchNormTrain {
    pub fn new(
        gpu: &Gpu,
        rows: usize,
        slots: usize,
        width: usize,
        eps: f32,
        t: BatchNormTensors,
    ) -> Result<Self> {
        let e = rows * slots * width;
        let ok = [t.x.len(), t.y.len(), t.dy.len(), t.dx.len()] == [e; 4]
            && [t.gamma.len(), t.beta.len(), t.dgamma.len(), t.dbeta.len()] == [width; 4]
            && t.running.len() == 2 * width
            && t.count.len() >= rows;
        if !ok || e == 0 {
            return Err(Error::shape(
                "training BatchNorm",
                format!("x, y, dy, dx of {rows}·{slots} × {width}; γ, β, dγ, dβ of {width}; running 2 × {width}; counts {rows}"),
                format!(
                    "x {}, y {}, dy {}, dx {}, γ {}, running {}, counts {}",
                    t.x.len(),
                    t.y.len(),
                    t.dy.len(),
                    t.dx.len(),
                    t.gamma.len(),
                    t.running.len(),
                    t.count.len()
                ),
            ));
        }
        let stats = gpu.zeros::<f32>("bn stats", &[width, 3]);
        let gstats = gpu.zeros::<f32>("bn gradient sums", &[width, 2]);
        let params = uniform(
            gpu,
            "bn params",
            &BnParams {
                rows: rows as u32,
                slots: slots as u32,
                width: width as u32,
                _pad: 0,
                eps,
                momentum: BN_MOMENTUM,
                _pad1: [0; 2],
            },
        );
        const ACCESS: [Access; 13] = [
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ];
        let buffers = [
            t.x.buffer(),
            t.count.buffer(),
            t.gamma.buffer(),
            t.beta.buffer(),
            t.y.buffer(),
            stats.buffer(),
            t.running.buffer(),
            t.dy.buffer(),
            t.dx.buffer(),
            t.dgamma.buffer(),
            t.dbeta.buffer(),
            gstats.buffer(),
            &params,
        ];
        let edges = rows * slots;
        let per_element = [
            crate::gpu::groups_for(width, 64),
            edges.min(65_535) as u32,
            edges.div_ceil(65_535) as u32,
        ];
        let per_channel = [width as u32, 1, 1];
        let entries = SharedBindings {
            sources: &[SRC],
            access: &ACCESS,
            host_for: host::host_for,
            buffers: &buffers,
        };
        let bind = |entry: &'static str, grid| entries.dispatch(gpu, entry, grid);
        Ok(BatchNormTrain {
            stats: bind("bn_stats", per_channel)?,
            apply: bind("bn_apply", per_element)?,
            grad_stats: bind("bn_grad_stats", per_channel)?,
            grad_input: bind("bn_grad_input", per_element)?,
            _keep: (params, stats, gstats),
        })
    }

    /// Batch statistics (and the running ones), then y.
    pub fn record_forward(&self, rec: &mut Recorder) {
        rec.dispatch(&self.stats);
        rec.dispatch(&self.apply);
    }

    /// After the forward of the same batch: dγ, dβ (accumulated) and dx.
    pub fn record_backward(&self, rec: &mut Recorder) {
        rec.dispatch(&self.grad_stats);
        rec.dispatch(&self.grad_input);
    }
}

/// The four entries on the host device. The reductions run over blocks of
/// centres (rows contiguous in the channels, so the inner loops vectorise),
/// each block's per-channel sums in a scratch row, combined in block order.
mod host {
    use std::cell::RefCell;

    use rayon::prelude::*;

    use super::BnParams;
    use crate::gpu::{HostCall, HostFn};

    /// Below this many elements an entry runs on the calling thread.
    const PAR_MIN: usize = 1 << 16;
    /// Elements per rayon task of the element-wise entries (at least).
    const TASK: usize = 1 << 15;
    /// Edge rows per partial sum of a reduction.
    const BLOCK_ROWS: usize = 256;

    thread_local! {
        /// Block partial sums and per-channel constants; grows, then stays.
        static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "bn_stats" => bn_stats,
            "bn_apply" => bn_apply,
            "bn_grad_stats" => bn_grad_stats,
            "bn_grad_input" => bn_grad_input,
            _ => crate::gpu::host::no_host_kernel,
        }
    }

    struct Shape {
        rows: usize,
        slots: usize,
        width: usize,
    }

    impl Shape {
        fn of(p: &BnParams) -> Self {
            Shape {
                rows: p.rows as usize,
                slots: p.slots as usize,
                width: p.width as usize,
            }
        }
        /// The edge rows a reduction visits: all R·S, or for one centre (the
        /// packed layout: E real rows among S) only up to its count.
        fn rows_to_reduce(&self, count: &[u32]) -> usize {
            if self.rows == 1 {
                (count[0] as usize).min(self.slots)
            } else {
                self.rows * self.slots
            }
        }
        /// Blocks of a reduction (`BLOCK_ROWS` edge rows each).
        fn blocks(&self, count: &[u32]) -> usize {
            self.rows_to_reduce(count).div_ceil(BLOCK_ROWS).max(1)
        }
        /// Edge rows per task of an element-wise entry.
        fn rows_per_task(&self) -> usize {
            TASK.div_ceil(self.width.max(1)).max(1)
        }
    }

    /// Real rows of centre r: slots s < count[r].
    fn real(count: &[u32], r: usize, slots: usize) -> usize {
        (count[r] as usize).min(slots)
    }

    /// Σ over the real rows of `f(acc, e)` into `total` (k·C): each block of
    /// `BLOCK_ROWS` edge rows into its own partial, then the partials in block
    /// order (a single running f32 sum over E rows would err by ~E·ε).
    fn reduce(
        sh: &Shape,
        count: &[u32],
        partial: &mut [f32],
        total: &mut [f32],
        f: impl Fn(&mut [f32], usize) + Sync,
    ) {
        let end = sh.rows_to_reduce(count);
        let blocks = sh.blocks(count);
        let k = total.len();
        let run = |blk: usize, acc: &mut [f32]| {
            acc.fill(0.0);
            for e in blk * BLOCK_ROWS..((blk + 1) * BLOCK_ROWS).min(end) {
                if e % sh.slots < real(count, e / sh.slots, sh.slots) {
                    f(acc, e);
                }
            }
        };
        let partial = &mut partial[..blocks * k];
        if blocks > 1 && end * sh.width >= PAR_MIN {
            partial
                .par_chunks_mut(k)
                .enumerate()
                .for_each(|(b, acc)| run(b, acc));
        } else {
            for (b, acc) in partial.chunks_mut(k).enumerate() {
                run(b, acc);
            }
        }
        total.copy_from_slice(&partial[..k]);
        for acc in partial.chunks(k).skip(1) {
            for (t, &a) in total.iter_mut().zip(acc) {
                *t += a;
            }
        }
    }

    /// Runs `body` with scratch of `blocks·k·C` partials, then `extra` floats.
    fn with_scratch<R>(len: usize, body: impl FnOnce(&mut [f32]) -> R) -> R {
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            if s.len() < len {
                s.resize(len, 0.0);
            }
            body(&mut s[..len])
        })
    }

    /// Channels the per-channel grid covers.
    fn channels(call: &HostCall<'_>, width: usize) -> usize {
        width.min(call.workgroups()[0] as usize)
    }

    /// Whether edge row e is real (slot e % S of centre e / S below its count).
    #[inline(always)]
    fn is_real(count: &[u32], e: usize, slots: usize) -> bool {
        e % slots < count[e / slots] as usize
    }

    /// Rows the per-element grid covers (e = y + 65535·z), ending at the last
    /// real one when there is one centre (the packed edges: E of S real),
    /// and its channels.
    fn element_extent(call: &HostCall<'_>, sh: &Shape, count: &[u32]) -> (usize, usize) {
        let [gx, gy, gz] = call.workgroups();
        let covered = if gz <= 1 {
            gy as usize * gz as usize
        } else {
            (gz as usize - 1) * 65_535 + gy as usize
        };
        let rows = if sh.rows == 1 {
            real(count, 0, sh.slots)
        } else {
            sh.rows * sh.slots
        };
        (covered.min(rows), sh.width.min(gx as usize * 64))
    }

    fn bn_stats(call: &HostCall<'_>) {
        let p: BnParams = call.params(12);
        let sh = Shape::of(&p);
        let (x, count) = (call.input::<f32>(0), call.input::<u32>(1));
        let stats = call.output::<f32>(5);
        let running = call.output::<f32>(6);
        let c_n = sh.width;
        let wc = channels(call, c_n);
        let n = (0..sh.rows)
            .map(|r| real(count, r, sh.slots))
            .sum::<usize>() as f32;
        let blocks = sh.blocks(count);
        with_scratch((blocks + 2) * c_n, |s| {
            let (partial, rest) = s.split_at_mut(blocks * c_n);
            let (mean, sq) = rest.split_at_mut(c_n);
            reduce(&sh, count, partial, mean, |acc, e| {
                for (a, &v) in acc.iter_mut().zip(&x[e * c_n..(e + 1) * c_n]) {
                    *a += v;
                }
            });
            for m in mean.iter_mut() {
                *m /= n;
            }
            let mean = &*mean;
            reduce(&sh, count, partial, sq, |acc, e| {
                for ((a, &v), &m) in acc.iter_mut().zip(&x[e * c_n..(e + 1) * c_n]).zip(mean) {
                    let d = v - m;
                    *a += d * d;
                }
            });
            let mom = p.momentum;
            for c in 0..wc {
                let var = sq[c] / n;
                stats[c * 3] = mean[c];
                stats[c * 3 + 1] = 1.0 / (var + p.eps).sqrt();
                stats[c * 3 + 2] = n;
                let unbiased = var * n / (n - 1.0).max(1.0);
                running[c] = (1.0 - mom) * running[c] + mom * mean[c];
                running[c_n + c] = (1.0 - mom) * running[c_n + c] + mom * unbiased;
            }
        });
    }

    /// Per channel (mean, istd) out of stats [C, 3], into two contiguous rows.
    fn unpack_stats(stats: &[f32], mean: &mut [f32], istd: &mut [f32]) {
        for (c, (m, i)) in mean.iter_mut().zip(istd.iter_mut()).enumerate() {
            *m = stats[c * 3];
            *i = stats[c * 3 + 1];
        }
    }

    fn bn_apply(call: &HostCall<'_>) {
        let p: BnParams = call.params(12);
        let sh = Shape::of(&p);
        let (x, count, gamma, beta) = (
            call.input::<f32>(0),
            call.input::<u32>(1),
            call.input::<f32>(2),
            call.input::<f32>(3),
        );
        let y = call.output::<f32>(4);
        let stats = &*call.output::<f32>(5);
        let c_n = sh.width;
        let (lim, wc) = element_extent(call, &sh, count);
        with_scratch(2 * c_n, |s| {
            let (mean, istd) = s.split_at_mut(c_n);
            unpack_stats(stats, mean, istd);
            let (mean, istd) = (&mean[..wc], &istd[..wc]);
            let (gamma, beta) = (&gamma[..wc], &beta[..wc]);
            let rows_per_task = sh.rows_per_task();
            let run = |t: usize, y: &mut [f32]| {
                let e0 = t * rows_per_task;
                for (j, yr) in y.chunks_mut(c_n).enumerate() {
                    if !is_real(count, e0 + j, sh.slots) {
                        continue;
                    }
                    let xr = &x[(e0 + j) * c_n..(e0 + j) * c_n + wc];
                    for ((((o, &v), &m), &i), (&g, &b)) in yr[..wc]
                        .iter_mut()
                        .zip(xr)
                        .zip(mean)
                        .zip(istd)
                        .zip(gamma.iter().zip(beta))
                    {
                        *o = (v - m) * i * g + b;
                    }
                }
            };
            let y = &mut y[..lim * c_n];
            if lim * c_n >= PAR_MIN {
                y.par_chunks_mut(rows_per_task * c_n)
                    .enumerate()
                    .for_each(|(t, y)| run(t, y));
            } else {
                run(0, y);
            }
        });
    }

    fn bn_grad_stats(call: &HostCall<'_>) {
        let p: BnParams = call.params(12);
        let sh = Shape::of(&p);
        let (x, count, dy) = (
            call.input::<f32>(0),
            call.input::<u32>(1),
            call.input::<f32>(7),
        );
        let stats = &*call.output::<f32>(5);
        let dgamma = call.output::<f32>(9);
        let dbeta = call.output::<f32>(10);
        let gstats = call.output::<f32>(11);
        let c_n = sh.width;
        let wc = channels(call, c_n);
        let blocks = sh.blocks(count);
        with_scratch((2 * blocks + 4) * c_n, |s| {
            let (partial, rest) = s.split_at_mut(2 * blocks * c_n);
            let (consts, total) = rest.split_at_mut(2 * c_n);
            let (mean, istd) = consts.split_at_mut(c_n);
            unpack_stats(stats, mean, istd);
            let (mean, istd) = (&*mean, &*istd);
            // Accumulators [Σ dy (C), Σ dy·x̂ (C)] per block.
            reduce(&sh, count, partial, total, |acc, e| {
                let (a, b) = acc.split_at_mut(c_n);
                let row = e * c_n..(e + 1) * c_n;
                for ((((a, b), &g), &v), (&m, &i)) in a
                    .iter_mut()
                    .zip(b.iter_mut())
                    .zip(&dy[row.clone()])
                    .zip(&x[row])
                    .zip(mean.iter().zip(istd))
                {
                    *a += g;
                    *b += g * (v - m) * i;
                }
            });
            for c in 0..wc {
                let (a, b) = (total[c], total[c_n + c]);
                gstats[c * 2] = a;
                gstats[c * 2 + 1] = b;
                dbeta[c] += a;
                dgamma[c] += b;
            }
        });
    }

    fn bn_grad_input(call: &HostCall<'_>) {
        let p: BnParams = call.params(12);
        let sh = Shape::of(&p);
        let (x, count, gamma, dy) = (
            call.input::<f32>(0),
            call.input::<u32>(1),
            call.input::<f32>(2),
            call.input::<f32>(7),
        );
        let stats = &*call.output::<f32>(5);
        let dx = call.output::<f32>(8);
        let gstats = &*call.output::<f32>(11);
        let c_n = sh.width;
        let (lim, wc) = element_extent(call, &sh, count);
        with_scratch(6 * c_n, |s| {
            let (mean, rest) = s.split_at_mut(c_n);
            let (istd, rest) = rest.split_at_mut(c_n);
            let (coef, rest) = rest.split_at_mut(c_n);
            let (nn, rest) = rest.split_at_mut(c_n);
            let (sa, sb) = rest.split_at_mut(c_n);
            unpack_stats(stats, mean, istd);
            for c in 0..c_n {
                // γ·istd/N, the WGSL's left-to-right product.
                nn[c] = stats[c * 3 + 2];
                coef[c] = gamma[c] * istd[c] / nn[c];
                sa[c] = gstats[c * 2];
                sb[c] = gstats[c * 2 + 1];
            }
            let (mean, istd, coef) = (&mean[..wc], &istd[..wc], &coef[..wc]);
            let (nn, sa, sb) = (&nn[..wc], &sa[..wc], &sb[..wc]);
            let rows_per_task = sh.rows_per_task();
            let run = |t: usize, out: &mut [f32]| {
                let e0 = t * rows_per_task;
                for (j, o) in out.chunks_mut(c_n).enumerate() {
                    let e = e0 + j;
                    if !is_real(count, e, sh.slots) {
                        continue;
                    }
                    let o = &mut o[..wc];
                    let row = e * c_n..e * c_n + wc;
                    for (c, ((o, &v), &g)) in
                        o.iter_mut().zip(&x[row.clone()]).zip(&dy[row]).enumerate()
                    {
                        let xh = (v - mean[c]) * istd[c];
                        *o = coef[c] * (nn[c] * g - sa[c] - xh * sb[c]);
                    }
                }
            };
            let dx = &mut dx[..lim * c_n];
            if lim * c_n >= PAR_MIN {
                dx.par_chunks_mut(rows_per_task * c_n)
                    .enumerate()
                    .for_each(|(t, o)| run(t, o));
            } else {
                run(0, dx);
            }
        });
    }
}

pub mod cpu {
    /// Forward and backward over real rows in f64: (y, dx, dγ, dβ, batch
    /// mean, biased batch variance); y and dx are 0 at the other rows.
    #[allow(clippy::type_complexity)]
    pub fn batchnorm_train(
        x: &[f64],
        real: &[bool],
        gamma: &[f64],
        beta: &[f64],
        dy: &[f64],
        eps: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let c = gamma.len();
        let rows = x.len() / c;
        let n = real.iter().filter(|&&r| r).count() as f64;
        let (mut mean, mut var) = (vec![0.0; c], vec![0.0; c]);
        for ch in 0..c {
            mean[ch] = (0..rows)
                .filter(|&r| real[r])
                .map(|r| x[r * c + ch])
                .sum::<f64>()
                / n;
            var[ch] = (0..rows)
                .filter(|&r| real[r])
                .map(|r| (x[r * c + ch] - mean[ch]).powi(2))
                .sum::<f64>()
                / n;
        }
        let istd: Vec<f64> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
        let xh = |r: usize, ch: usize| (x[r * c + ch] - mean[ch]) * istd[ch];
        let mut y = vec![0.0; x.len()];
        let (mut dg, mut db) = (vec![0.0; c], vec![0.0; c]);
        for r in 0..rows {
            for ch in 0..c {
                if real[r] {
                    y[r * c + ch] = xh(r, ch) * gamma[ch] + beta[ch];
                    dg[ch] += dy[r * c + ch] * xh(r, ch);
                    db[ch] += dy[r * c + ch];
                }
            }
        }
        let mut dx = vec![0.0; x.len()];
        for r in (0..rows).filter(|&r| real[r]) {
            for ch in 0..c {
                dx[r * c + ch] =
                    gamma[ch] * istd[ch] / n * (n * dy[r * c + ch] - db[ch] - xh(r, ch) * dg[ch]);
            }
        }
        (y, dx, dg, db, mean, var)
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            BnParams,
            "BnParams",
            &[SRC],
            [rows, slots, width, eps, momentum]
        );
    }
}
