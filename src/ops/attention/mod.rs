//! Multi-head scaled dot-product attention (`shaders/attention.wgsl`, its
//! parameters and dropout factor in `shaders/attention_common.wgsl`): the
//! forward, its host version and its CPU twin; the backward is
//! `backward.rs`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub mod backward;

const ATTN: &str = include_str!("../../../shaders/attention.wgsl");
/// The parameters and the dropout factor, shared by the forward and the
/// backward.
const COMMON: &str = include_str!("../../../shaders/attention_common.wgsl");
const HASH: &str = crate::gpu::hash::WGSL;

/// The attention kernels' parameters (forward and backward share them):
/// shape, 1/√d_k, and dropout on the attention probabilities (training
/// only; threshold 0 = off, the inference case).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub struct AttnParams {
    pub(crate) batch: u32,
    pub(crate) tokens: u32,
    pub(crate) heads: u32,
    pub(crate) head_dim: u32,
    pub(crate) q_begin: u32,
    pub(crate) scale: f32,
    pub(crate) dropout_seed: u32,
    pub(crate) dropout_threshold: u32,
}

impl AttnParams {
    pub fn new(shape: AttnShape) -> Self {
        AttnParams {
            batch: shape.batch as u32,
            tokens: shape.tokens as u32,
            heads: shape.heads as u32,
            head_dim: shape.head_dim as u32,
            q_begin: shape.q_begin as u32,
            scale: 1.0 / (shape.head_dim as f32).sqrt(),
            dropout_seed: 0,
            dropout_threshold: 0,
        }
    }

    /// With probability dropout at `rate` under `seed` (the mask of element
    /// ((b·H + h)·L + i)·L + j is `gpu::hash::keep(seed, ·, rate)`).
    pub fn with_dropout(mut self, seed: u32, rate: f64) -> Self {
        self.dropout_seed = seed;
        self.dropout_threshold = crate::gpu::hash::threshold(rate);
        self
    }
}

/// Attention shape: `batch` sequences of `tokens`, `heads` × `head_dim` features.
#[derive(Clone, Copy, Debug)]
pub struct AttnShape {
    pub batch: usize,
    pub tokens: usize,
    pub heads: usize,
    pub head_dim: usize,
    /// Only queries q_begin.. are computed (the last layer needs only the action token).
    pub q_begin: usize,
}

/// Binds attention over `qkv` [B, L, 3d] into `out` [B, L, d].
pub fn attention(
    gpu: &Gpu,
    qkv: &GpuTensor<f32>,
    shape: AttnShape,
    out: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let params = uniform(gpu, "attention params", &AttnParams::new(shape));
    attention_with(gpu, qkv, shape, out, params)
}

/// `attention` reading its parameters from `params` (an `AttnParams`
/// uniform the caller rewrites: training sets a dropout seed per step).
pub fn attention_with(
    gpu: &Gpu,
    qkv: &GpuTensor<f32>,
    shape: AttnShape,
    out: &GpuTensor<f32>,
    params: crate::gpu::Buffer,
) -> Result<Dispatch> {
    let d = shape.heads * shape.head_dim;
    let rows = shape.batch * shape.tokens;
    if qkv.len() < rows * 3 * d || out.len() < rows * d || shape.q_begin >= shape.tokens {
        return Err(Error::shape(
            "attention buffers",
            format!("{shape:?}"),
            format!("qkv {}, out {}", qkv.len(), out.len()),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "attention",
        &[HASH, COMMON, ATTN],
        &[Access::Read, Access::ReadWrite, Access::Uniform],
        host::attention,
    ))?;
    // QKᵀ and PV: 2 multiply-adds per (query, key, channel), per head and example.
    let flops = 4
        * shape.batch
        * shape.heads
        * (shape.tokens - shape.q_begin)
        * shape.tokens
        * shape.head_dim;
    Ok(kernel
        .dispatch(
            gpu,
            "attention",
            &[qkv.buffer(), out.buffer(), &params],
            [
                groups_for(shape.tokens - shape.q_begin, 32),
                shape.heads as u32,
                shape.batch as u32,
            ],
        )?
        .with_flops(flops as u64))
}

/// The host device's attention: the WGSL's formulas in f32, (example, head,
/// query block) tasks across rayon's threads, each block's scores and its
/// weighted sum of V as two small products (`cpu_sgemm`) on strided views
/// of the packed q/k/v rows.
mod host {
    use std::cell::RefCell;

    use rayon::prelude::*;

    use super::AttnParams;
    use crate::gpu::gemm::cpu_sgemm::sgemm;
    use crate::gpu::hash::hash;
    use crate::gpu::host::lanes::{exp_nonpositive, sum};
    use crate::gpu::HostCall;

    thread_local! {
        /// Per-thread scores of a query block (rows × L values), grown once, reused.
        static SCORES: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    /// Attention: queries i in q_begin.. (as far as the grid's x reaches),
    /// heads and examples as far as y and z reach. A task is one (example,
    /// head) and a block of its queries, so K and V of the head stay in cache.
    pub(super) fn attention(call: &HostCall<'_>) {
        let p: AttnParams = call.params(2);
        let [gx, gy, gz] = call.workgroups();
        let (l, heads, dk) = (p.tokens as usize, p.heads as usize, p.head_dim as usize);
        let q_begin = p.q_begin as usize;
        let nq = l.saturating_sub(q_begin).min(gx as usize * 32);
        let nh = heads.min(gy as usize);
        let nb = (p.batch as usize).min(gz as usize);
        if nq == 0 || nh == 0 || nb == 0 || dk == 0 {
            return;
        }
        let qkv = call.input::<f32>(0);
        let out = call.shared::<f32>(1);
        let d = heads * dk;
        // The products below address every row of the examples they run.
        if qkv.len() < nb * l * 3 * d || out.len() < nb * l * d {
            panic!(
                "host attention {}: {} q/k/v and {} output floats for {nb} × {l} tokens of width {d}",
                call.label(),
                qkv.len(),
                out.len()
            );
        }

        let pairs = nb * nh;
        let flops = 4 * pairs * nq * l * dk;
        let threads = rayon::current_num_threads().max(1);
        let want = if flops < 1 << 18 { 1 } else { 4 * threads };
        let qblock = nq.div_ceil(want.div_ceil(pairs)).max(1);
        let per_pair = nq.div_ceil(qblock);
        let tasks = pairs * per_pair;

        // The WGSL's dropout factor: rate and 1/(1 − rate) in f32.
        let threshold = p.dropout_threshold;
        let kept = 1.0 / (1.0 - threshold as f32 * 2.3283064e-10);
        let row = 3 * d as isize;

        let run = |task: usize| {
            let (pair, blk) = (task / per_pair, task % per_pair);
            let (b, h) = (pair / nh, pair % nh);
            let i0 = q_begin + blk * qblock;
            let i1 = (i0 + qblock).min(q_begin + nq);
            let rows = i1 - i0;
            let seq = b * l * 3 * d;
            SCORES.with(|cell| {
                let scores = &mut *cell.borrow_mut();
                scores.resize(rows * l, 0.0);
                // SAFETY: the views lie inside qkv (checked above: rows
                // i0..i1 and keys 0..l of example b, head h's dk columns).
                unsafe {
                    // scores = scale · Q_h · K_hᵀ ([rows, dk] · [dk, l]).
                    sgemm(
                        rows,
                        dk,
                        l,
                        p.scale,
                        qkv.as_ptr().add(seq + i0 * 3 * d + h * dk),
                        row,
                        1,
                        qkv.as_ptr().add(seq + d + h * dk),
                        1,
                        row,
                        0.0,
                        scores.as_mut_ptr(),
                        l as isize,
                        1,
                    );
                }
                // Each row's weights exp(s − max) over their sum (taken
                // before dropout, as the WGSL), then dropout.
                for (r, s) in scores.chunks_exact_mut(l).enumerate() {
                    let m = s.iter().fold(-3.4e38f32, |m, &v| m.max(v));
                    for v in s.iter_mut() {
                        *v = exp_nonpositive(*v - m);
                    }
                    let inv = 1.0 / sum(s);
                    let e0 = (((b * heads + h) * l + i0 + r) * l) as u32;
                    for (j, w) in s.iter_mut().enumerate() {
                        *w = if threshold == 0 {
                            *w * inv
                        } else if hash(p.dropout_seed, e0.wrapping_add(j as u32)) >= threshold {
                            *w * kept * inv
                        } else {
                            // Dropped weights still add 0·V, as the WGSL does.
                            *w * 0.0
                        };
                    }
                }
                let o0 = (b * l + i0) * d + h * dk;
                // SAFETY: rows i0..i1 of example b, head h's dk columns: only
                // this task writes them; the V view lies inside qkv.
                unsafe {
                    // out_h = weights · V_h ([rows, l] · [l, dk]).
                    sgemm(
                        rows,
                        l,
                        dk,
                        1.0,
                        scores.as_ptr(),
                        l as isize,
                        1,
                        qkv.as_ptr().add(seq + 2 * d + h * dk),
                        row,
                        1,
                        0.0,
                        out.as_mut_ptr().add(o0),
                        d as isize,
                        1,
                    );
                }
            });
        };
        if tasks == 1 {
            run(0);
        } else {
            (0..tasks).into_par_iter().for_each(run);
        }
    }
}

pub mod cpu {
    use super::AttnShape;

    /// Attention for queries q_begin..; other rows of the result are zero.
    pub fn attention(qkv: &[f32], s: AttnShape) -> Vec<f32> {
        let d = s.heads * s.head_dim;
        let mut out = vec![0.0f32; s.batch * s.tokens * d];
        let at = |b: usize, t: usize, part: usize, h: usize, c: usize| {
            qkv[(b * s.tokens + t) * 3 * d + part * d + h * s.head_dim + c] as f64
        };
        let scale = 1.0 / (s.head_dim as f64).sqrt();
        for b in 0..s.batch {
            for h in 0..s.heads {
                for i in s.q_begin..s.tokens {
                    let scores: Vec<f64> = (0..s.tokens)
                        .map(|j| {
                            (0..s.head_dim)
                                .map(|c| at(b, i, 0, h, c) * at(b, j, 1, h, c))
                                .sum::<f64>()
                                * scale
                        })
                        .collect();
                    let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let w: Vec<f64> = scores.iter().map(|v| (v - m).exp()).collect();
                    let total: f64 = w.iter().sum();
                    for c in 0..s.head_dim {
                        let v: f64 =
                            (0..s.tokens).map(|j| w[j] * at(b, j, 2, h, c)).sum::<f64>() / total;
                        out[(b * s.tokens + i) * d + h * s.head_dim + c] = v as f32;
                    }
                }
            }
        }
        out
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
            AttnParams,
            "AttnParams",
            &[HASH, COMMON, ATTN],
            [
                batch,
                tokens,
                heads,
                head_dim,
                q_begin,
                scale,
                dropout_seed,
                dropout_threshold
            ]
        );
        assert_mirrors_wgsl!(
            AttnParams,
            "AttnParams",
            &[
                HASH,
                COMMON,
                include_str!("../../../shaders/attention_backward.wgsl")
            ],
            [
                batch,
                tokens,
                heads,
                head_dim,
                q_begin,
                scale,
                dropout_seed,
                dropout_threshold
            ]
        );
    }
}
