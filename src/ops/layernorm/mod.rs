//! LayerNorm over strided rows (`shaders/layernorm.wgsl`): the forward of
//! the transformer's and the encoder's LayerNorms, its host version and its
//! CPU twin; the backward is `backward.rs`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, strided_span, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub mod backward;

const LN: &str = include_str!("../../../shaders/layernorm.wgsl");
/// The row statistics, shared by the forward and the backward.
const COMMON: &str = include_str!("../../../shaders/layernorm_common.wgsl");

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
        &[COMMON, LN],
        &[
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host::layernorm,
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

/// The host device's LayerNorm: the WGSL's formula in f32, rows across
/// rayon's threads.
mod host {
    use rayon::prelude::*;

    use super::LnParams;
    use crate::gpu::host::lanes::{sum, sum_sq_dev};
    use crate::gpu::HostCall;

    /// LayerNorm: one output row per input row the grid covers (r < rows).
    pub(super) fn layernorm(call: &HostCall<'_>) {
        let p: LnParams = call.params(4);
        let rows = (p.rows as usize).min(call.workgroups()[0] as usize * 64);
        let width = p.width as usize;
        if rows == 0 || width == 0 {
            return;
        }
        let x = call.input::<f32>(0);
        let gamma = &call.input::<f32>(1)[..width];
        let beta = &call.input::<f32>(2)[..width];
        let out = &mut call.output::<f32>(3)[..rows * width];
        let (offset, stride, eps) = (p.offset as usize, p.row_stride as usize, p.eps);
        let row = |r: usize, o: &mut [f32]| {
            let xr = &x[offset + r * stride..][..width];
            let mean = sum(xr) / width as f32;
            let inv = 1.0 / (sum_sq_dev(xr, mean) / width as f32 + eps).sqrt();
            for (((o, &v), &g), &b) in o.iter_mut().zip(xr).zip(gamma).zip(beta) {
                *o = (v - mean) * inv * g + b;
            }
        };
        if rows * width < 1 << 15 {
            out.chunks_mut(width)
                .enumerate()
                .for_each(|(r, o)| row(r, o));
        } else {
            out.par_chunks_mut(width)
                .with_min_len((4096 / width).max(1))
                .enumerate()
                .for_each(|(r, o)| row(r, o));
        }
    }
}

pub mod cpu {
    use super::{Rows, LN_EPS};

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
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            LnParams,
            "LnParams",
            &[COMMON, LN],
            [rows, width, offset, row_stride, eps]
        );
    }
}
