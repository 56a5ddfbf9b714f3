//! The transformer's own kernels: LayerNorm over strided rows
//! (`shaders/layernorm.wgsl`) and multi-head attention
//! (`shaders/attention.wgsl`), with CPU twins. The Linear layers are GEMMs.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, strided_span, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

const LN: &str = include_str!("../../shaders/layernorm.wgsl");
const ATTN: &str = include_str!("../../shaders/attention.wgsl");
const HASH: &str = crate::train::dropout::HASH;

/// torch.nn.LayerNorm's default.
pub const LN_EPS: f32 = 1e-5;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LnParams {
    rows: u32,
    width: u32,
    offset: u32,
    row_stride: u32,
    eps: f32,
    _pad: [u32; 3],
}

/// The attention kernels' parameters (forward and backward share them):
/// shape, 1/√d_k, and dropout on the attention probabilities (training
/// only; threshold 0 = off, the inference case).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub struct AttnParams {
    batch: u32,
    tokens: u32,
    heads: u32,
    head_dim: u32,
    q_begin: u32,
    scale: f32,
    dropout_seed: u32,
    dropout_threshold: u32,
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
    /// ((b·H + h)·L + i)·L + j is `train::dropout::cpu::keep(seed, ·, rate)`).
    pub fn with_dropout(mut self, seed: u32, rate: f64) -> Self {
        self.dropout_seed = seed;
        self.dropout_threshold = crate::train::dropout::threshold(rate);
        self
    }
}

/// Rows of x: row r is `x[offset + r·row_stride ..][..width]`.
#[derive(Clone, Copy, Debug)]
pub struct Rows {
    pub rows: usize,
    pub width: usize,
    pub offset: usize,
    pub row_stride: usize,
}

impl Rows {
    pub fn contiguous(rows: usize, width: usize) -> Self {
        Rows {
            rows,
            width,
            offset: 0,
            row_stride: width,
        }
    }
}

/// Binds LayerNorm of `rows` of `x` into `out` [rows, width].
pub fn layernorm(
    gpu: &Gpu,
    x: &GpuTensor<f32>,
    rows: Rows,
    gamma: &GpuTensor<f32>,
    beta: &GpuTensor<f32>,
    out: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let need = strided_span(rows.rows, rows.width, rows.offset, rows.row_stride);
    if x.len() < need
        || gamma.len() != rows.width
        || beta.len() != rows.width
        || out.len() < rows.rows * rows.width
    {
        return Err(Error::shape(
            "layernorm buffers",
            format!("{rows:?}"),
            format!(
                "x {}, γ {}, β {}, out {}",
                x.len(),
                gamma.len(),
                beta.len(),
                out.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "layernorm",
        &[LN],
        &[
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::Uniform,
        ], crate::gpu::host::unported,
    ))?;
    let params = uniform(
        gpu,
        "ln params",
        &LnParams {
            rows: rows.rows as u32,
            width: rows.width as u32,
            offset: rows.offset as u32,
            row_stride: rows.row_stride as u32,
            eps: LN_EPS,
            _pad: [0; 3],
        },
    );
    kernel.dispatch(
        gpu,
        "layernorm",
        &[
            x.buffer(),
            gamma.buffer(),
            beta.buffer(),
            out.buffer(),
            &params,
        ],
        [groups_for(rows.rows, 64), 1, 1],
    )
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
        &[HASH, ATTN],
        &[Access::Read, Access::ReadWrite, Access::Uniform], crate::gpu::host::unported,
    ))?;
    kernel.dispatch(
        gpu,
        "attention",
        &[qkv.buffer(), out.buffer(), &params],
        [
            groups_for(shape.tokens - shape.q_begin, 32),
            shape.heads as u32,
            shape.batch as u32,
        ],
    )
}

pub mod cpu {
    use super::{AttnShape, Rows, LN_EPS};

    pub fn layernorm(x: &[f32], rows: Rows, gamma: &[f32], beta: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(rows.rows * rows.width);
        for r in 0..rows.rows {
            let row = &x[rows.offset + r * rows.row_stride..][..rows.width];
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / rows.width as f64;
            let var =
                row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / rows.width as f64;
            let inv = 1.0 / (var + LN_EPS as f64).sqrt();
            out.extend(row.iter().enumerate().map(|(c, &v)| {
                ((v as f64 - mean) * inv * gamma[c] as f64 + beta[c] as f64) as f32
            }));
        }
        out
    }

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
