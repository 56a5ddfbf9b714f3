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
/// query block) tasks across rayon's threads.
mod host {
    use std::cell::RefCell;

    use rayon::prelude::*;

    use super::AttnParams;
    use crate::gpu::hash::hash;
    use crate::gpu::host::lanes::{exp_nonpositive, sum};
    use crate::gpu::HostCall;

    /// Lanes of the split sums (8 independent accumulators vectorise; a
    /// single f32 chain does not).
    const LANES: usize = 8;

    thread_local! {
        /// Per-thread score row of attention (L values), grown once, reused.
        static SCORES: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    #[inline(always)]
    fn dot(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0.0f32; LANES];
        let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
        let tail: f32 = ca
            .remainder()
            .iter()
            .zip(cb.remainder())
            .map(|(x, y)| x * y)
            .sum();
        for (x, y) in ca.zip(cb) {
            for (a, (&x, &y)) in acc.iter_mut().zip(x.iter().zip(y)) {
                *a += x * y;
            }
        }
        acc.iter().sum::<f32>() + tail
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

        let run = |task: usize| {
            let (pair, blk) = (task / per_pair, task % per_pair);
            let (b, h) = (pair / nh, pair % nh);
            let i0 = q_begin + blk * qblock;
            let i1 = (i0 + qblock).min(q_begin + nq);
            let seq = b * l * 3 * d;
            let key = |j: usize| &qkv[seq + j * 3 * d + d + h * dk..][..dk];
            let value = |j: usize| &qkv[seq + j * 3 * d + 2 * d + h * dk..][..dk];
            SCORES.with(|cell| {
                let scores = &mut *cell.borrow_mut();
                scores.resize(l, 0.0);
                for i in i0..i1 {
                    let q = &qkv[seq + i * 3 * d + h * dk..][..dk];
                    let mut m = -3.4e38f32;
                    for (j, s) in scores.iter_mut().enumerate() {
                        *s = dot(q, key(j)) * p.scale;
                        m = m.max(*s);
                    }
                    // SAFETY: the slice is head h of query i of example b,
                    // which only this task writes.
                    let o = unsafe { out.slice((b * l + i) * d + h * dk, dk) };
                    o.fill(0.0);
                    // The weights first, in one pass that vectorises.
                    for s in scores.iter_mut() {
                        *s = exp_nonpositive(*s - m);
                    }
                    let total = sum(scores);
                    let e0 = (((b * heads + h) * l + i) * l) as u32;
                    for (j, &w) in scores.iter().enumerate() {
                        // Dropped weights still add 0·V, as the WGSL does.
                        let wk = if threshold == 0 {
                            w
                        } else if hash(p.dropout_seed, e0.wrapping_add(j as u32)) >= threshold {
                            w * kept
                        } else {
                            w * 0.0
                        };
                        for (o, &v) in o.iter_mut().zip(value(j)) {
                            *o += wk * v;
                        }
                    }
                    for o in o.iter_mut() {
                        *o /= total;
                    }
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
