//! LayerNorm backward over contiguous rows (`shaders/layernorm_backward.wgsl`):
//! the input gradient per row, then γ and β gradients per column.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const SRC: &str = include_str!("../../../shaders/layernorm_backward.wgsl");
const ACCESS: [Access; 8] = [
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::ReadWrite,
    Access::Uniform,
];

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LnBackParams {
    rows: u32,
    width: u32,
    accumulate: u32,
    _pad0: u32,
    eps: f32,
    _pad1: [u32; 3],
}

/// Where one LayerNorm's backward reads and writes ([rows, width] row-major).
pub struct LayerNormGrads<'a> {
    pub x: &'a GpuTensor<f32>,
    pub gamma: &'a GpuTensor<f32>,
    pub dy: &'a GpuTensor<f32>,
    pub dx: &'a GpuTensor<f32>,
    pub dgamma: &'a GpuTensor<f32>,
    pub dbeta: &'a GpuTensor<f32>,
}

pub struct LayerNormBackward {
    input: Dispatch,
    params: Dispatch,
    _keep: (crate::gpu::Buffer, GpuTensor<f32>),
}

impl LayerNormBackward {
    /// `accumulate_dx` adds into dx (a residual stream's gradient); γ and β
    /// gradients always accumulate.
    pub fn new(
        gpu: &Gpu,
        rows: usize,
        width: usize,
        eps: f32,
        t: LayerNormGrads,
        accumulate_dx: bool,
    ) -> Result<Self> {
        let n = rows * width;
        if [t.x.len(), t.dy.len(), t.dx.len()] != [n; 3]
            || [t.gamma.len(), t.dgamma.len(), t.dbeta.len()] != [width; 3]
        {
            return Err(Error::shape(
                "LayerNorm backward",
                format!("x, dy, dx of {rows} × {width}; γ, dγ, dβ of {width}"),
                format!(
                    "{}, {}, {}; {}, {}, {}",
                    t.x.len(),
                    t.dy.len(),
                    t.dx.len(),
                    t.gamma.len(),
                    t.dgamma.len(),
                    t.dbeta.len()
                ),
            ));
        }
        let stats = gpu.zeros::<f32>("layernorm stats", &[rows.max(1), 2]);
        let params = uniform(
            gpu,
            "layernorm backward params",
            &LnBackParams {
                rows: rows as u32,
                width: width as u32,
                accumulate: accumulate_dx as u32,
                _pad0: 0,
                eps,
                _pad1: [0; 3],
            },
        );
        let buffers = [
            t.x.buffer(),
            t.gamma.buffer(),
            t.dy.buffer(),
            t.dx.buffer(),
            t.dgamma.buffer(),
            t.dbeta.buffer(),
            stats.buffer(),
            &params,
        ];
        let bind = |entry: &'static str, count: usize| -> Result<Dispatch> {
            let k = gpu.kernel(&KernelDesc::plain(entry, &[SRC], &ACCESS, crate::gpu::host::unported))?;
            k.dispatch(gpu, entry, &buffers, [groups_for(count, 64), 1, 1])
        };
        let input = bind("layernorm_backward_input", rows)?;
        let params_pass = bind("layernorm_backward_params", width)?;
        Ok(LayerNormBackward {
            input,
            params: params_pass,
            _keep: (params, stats),
        })
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.input);
        rec.dispatch(&self.params);
    }
}

pub mod cpu {
    /// (dx, dγ, dβ) in f64 for row-major x, dy [rows, width].
    pub fn layernorm_backward(
        x: &[f64],
        gamma: &[f64],
        dy: &[f64],
        width: usize,
        eps: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut dx = vec![0.0; x.len()];
        let (mut dg, mut db) = (vec![0.0; width], vec![0.0; width]);
        for (r, row) in x.chunks(width).enumerate() {
            let mean = row.iter().sum::<f64>() / width as f64;
            let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / width as f64;
            let s = 1.0 / (var + eps).sqrt();
            let xh: Vec<f64> = row.iter().map(|v| (v - mean) * s).collect();
            let g: Vec<f64> = (0..width).map(|c| dy[r * width + c] * gamma[c]).collect();
            let mg = g.iter().sum::<f64>() / width as f64;
            let mgx = g.iter().zip(&xh).map(|(a, b)| a * b).sum::<f64>() / width as f64;
            for c in 0..width {
                dx[r * width + c] = s * (g[c] - mg - xh[c] * mgx);
                dg[c] += dy[r * width + c] * xh[c];
                db[c] += dy[r * width + c];
            }
        }
        (dx, dg, db)
    }
}
