//! Multi-head attention backward (`shaders/attention_backward.wgsl`): from
//! qkv [B, L, 3d] and the output's gradient [B, L, d] to dqkv [B, L, 3d], in
//! two passes (queries, then keys and values) that recompute the scores
//! instead of storing the L × L attention (L is ~100 tokens).

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};
use crate::model::transformer::{AttnParams, AttnShape};
use crate::train::dropout::HASH;

const SRC: &str = include_str!("../../../shaders/attention_backward.wgsl");

pub struct AttentionBackward {
    queries: Dispatch,
    keys: Dispatch,
    shape: AttnShape,
    params: crate::gpu::Buffer,
    _stats: GpuTensor<f32>,
}

impl AttentionBackward {
    pub fn new(
        gpu: &Gpu,
        qkv: &GpuTensor<f32>,
        dout: &GpuTensor<f32>,
        dqkv: &GpuTensor<f32>,
        s: AttnShape,
    ) -> Result<Self> {
        let d = s.heads * s.head_dim;
        let rows = s.batch * s.tokens;
        if qkv.len() != rows * 3 * d
            || dqkv.len() != rows * 3 * d
            || dout.len() != rows * d
            || s.q_begin >= s.tokens
        {
            return Err(Error::shape(
                "attention backward buffers",
                format!("{s:?}"),
                format!(
                    "qkv {}, dout {}, dqkv {}",
                    qkv.len(),
                    dout.len(),
                    dqkv.len()
                ),
            ));
        }
        let stats = gpu.zeros::<f32>("attention stats", &[s.batch, s.heads, s.tokens, 3]);
        let params = uniform(gpu, "attention backward params", &AttnParams::new(s));
        const ACCESS: [Access; 5] = [
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ];
        let grid = [groups_for(s.tokens, 32), s.heads as u32, s.batch as u32];
        let buffers = [
            qkv.buffer(),
            dout.buffer(),
            dqkv.buffer(),
            stats.buffer(),
            &params,
        ];
        let bind = |entry: &'static str| -> Result<Dispatch> {
            let k = gpu.kernel(&KernelDesc::plain(entry, &[HASH, SRC], &ACCESS, crate::gpu::host::unported))?;
            k.dispatch(gpu, entry, &buffers, grid)
        };
        Ok(AttentionBackward {
            queries: bind("attention_backward_queries")?,
            keys: bind("attention_backward_keys")?,
            shape: s,
            params,
            _stats: stats,
        })
    }

    /// Probability dropout at `rate` with this step's `seed` (the forward's).
    pub fn set_dropout(&self, gpu: &Gpu, seed: u32, rate: f64) {
        let p = AttnParams::new(self.shape).with_dropout(seed, rate);
        gpu.write_uniform(&self.params, &p);
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.queries);
        rec.dispatch(&self.keys);
    }
}

pub mod cpu {
    use crate::model::transformer::AttnShape;

    fn idx(s: &AttnShape, b: usize, t: usize, part: usize, h: usize, c: usize) -> usize {
        let d = s.heads * s.head_dim;
        (b * s.tokens + t) * 3 * d + part * d + h * s.head_dim + c
    }

    /// The probability dropout factors m[i][j] of head h of example b (1
    /// everywhere without dropout), as the kernels draw them.
    pub fn factors(s: &AttnShape, b: usize, h: usize, drop: Option<(u32, f64)>) -> Vec<Vec<f64>> {
        (0..s.tokens)
            .map(|i| {
                (0..s.tokens)
                    .map(|j| match drop {
                        None => 1.0,
                        Some((seed, rate)) => {
                            let e = (((b * s.heads + h) * s.tokens + i) * s.tokens + j) as u32;
                            if crate::train::dropout::cpu::keep(seed, e, rate) {
                                1.0 / (1.0 - rate)
                            } else {
                                0.0
                            }
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// The softmax weights a[i][j] of head h of example b.
    fn weights(qkv: &[f64], s: &AttnShape, b: usize, h: usize) -> Vec<Vec<f64>> {
        let scale = 1.0 / (s.head_dim as f64).sqrt();
        (0..s.tokens)
            .map(|i| {
                let sc: Vec<f64> = (0..s.tokens)
                    .map(|j| {
                        (0..s.head_dim)
                            .map(|c| qkv[idx(s, b, i, 0, h, c)] * qkv[idx(s, b, j, 1, h, c)])
                            .sum::<f64>()
                            * scale
                    })
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|v| (v - m).exp()).collect();
                let z: f64 = e.iter().sum();
                e.into_iter().map(|v| v / z).collect()
            })
            .collect()
    }

    /// The forward in f64 ([B, L, d]; rows < q_begin zero), for differences.
    pub fn attention(qkv: &[f64], s: &AttnShape) -> Vec<f64> {
        attention_dropped(qkv, s, None)
    }

    /// With probability dropout (seed, rate), the mask held fixed.
    pub fn attention_dropped(qkv: &[f64], s: &AttnShape, drop: Option<(u32, f64)>) -> Vec<f64> {
        let d = s.heads * s.head_dim;
        let mut out = vec![0.0; s.batch * s.tokens * d];
        for b in 0..s.batch {
            for h in 0..s.heads {
                let a = weights(qkv, s, b, h);
                let m = factors(s, b, h, drop);
                for i in s.q_begin..s.tokens {
                    for c in 0..s.head_dim {
                        out[(b * s.tokens + i) * d + h * s.head_dim + c] = (0..s.tokens)
                            .map(|j| a[i][j] * m[i][j] * qkv[idx(s, b, j, 2, h, c)])
                            .sum();
                    }
                }
            }
        }
        out
    }

    /// dqkv in f64.
    pub fn attention_backward(qkv: &[f64], dout: &[f64], s: &AttnShape) -> Vec<f64> {
        attention_backward_dropped(qkv, dout, s, None)
    }

    /// dqkv in f64 with probability dropout (seed, rate).
    pub fn attention_backward_dropped(
        qkv: &[f64],
        dout: &[f64],
        s: &AttnShape,
        drop: Option<(u32, f64)>,
    ) -> Vec<f64> {
        let d = s.heads * s.head_dim;
        let scale = 1.0 / (s.head_dim as f64).sqrt();
        let mut g = vec![0.0; qkv.len()];
        let go = |b: usize, i: usize, h: usize, c: usize| {
            dout[(b * s.tokens + i) * d + h * s.head_dim + c]
        };
        for b in 0..s.batch {
            for h in 0..s.heads {
                let a = weights(qkv, s, b, h);
                let m = factors(s, b, h, drop);
                for i in s.q_begin..s.tokens {
                    // The gradient of the kept probabilities a_ij·m_ij.
                    let da: Vec<f64> = (0..s.tokens)
                        .map(|j| {
                            m[i][j]
                                * (0..s.head_dim)
                                    .map(|c| go(b, i, h, c) * qkv[idx(s, b, j, 2, h, c)])
                                    .sum::<f64>()
                        })
                        .collect();
                    let big_d: f64 = (0..s.tokens).map(|j| a[i][j] * da[j]).sum();
                    for j in 0..s.tokens {
                        let ds = a[i][j] * (da[j] - big_d) * scale;
                        for c in 0..s.head_dim {
                            g[idx(s, b, i, 0, h, c)] += ds * qkv[idx(s, b, j, 1, h, c)];
                            g[idx(s, b, j, 1, h, c)] += ds * qkv[idx(s, b, i, 0, h, c)];
                            g[idx(s, b, j, 2, h, c)] += a[i][j] * m[i][j] * go(b, i, h, c);
                        }
                    }
                }
            }
        }
        g
    }
}
