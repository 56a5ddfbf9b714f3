//! LayerNorm backward over contiguous rows (`shaders/layernorm_backward.wgsl`):
//! the input gradient per row, then γ and β gradients per column.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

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
        let entries = SharedBindings {
            sources: &[super::COMMON, SRC],
            access: &ACCESS,
            host_for: host::host_for,
            buffers: &buffers,
        };
        let per = |count: usize| [groups_for(count, 64), 1, 1];
        let input = entries.dispatch(gpu, "layernorm_backward_input", per(rows))?;
        let params_pass = entries.dispatch(gpu, "layernorm_backward_params", per(width))?;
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

/// The host device's passes: rows across rayon's threads for dx; γ and β
/// gradients as column sums over fixed chunks of rows.
mod host {
    use rayon::prelude::*;

    use super::LnBackParams;
    use crate::gpu::host::{no_host_kernel, HostFn};
    use crate::gpu::HostCall;
    use crate::ops::host_util::{chunk_sums, chunking, sum, sum_sq_dev, PAR_MIN};

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "layernorm_backward_input" => input,
            "layernorm_backward_params" => params,
            _ => no_host_kernel,
        }
    }

    /// dx per row, and the row's (μ, s) into stats.
    fn input(call: &HostCall<'_>) {
        let p: LnBackParams = call.params(7);
        let (rows, w) = (p.rows as usize, p.width as usize);
        if rows == 0 || w == 0 {
            return;
        }
        let x = call.input::<f32>(0);
        let gamma = &call.input::<f32>(1)[..w];
        let dy = call.input::<f32>(2);
        let dx = &mut call.output::<f32>(3)[..rows * w];
        let stats = &mut call.output::<f32>(6)[..rows * 2];
        let (acc, eps, wf) = (p.accumulate == 1, p.eps, w as f32);
        let row = |r: usize, out: &mut [f32], st: &mut [f32]| {
            let xr = &x[r * w..][..w];
            let gr = &dy[r * w..][..w];
            let mean = sum(xr) / wf;
            let s = 1.0 / (sum_sq_dev(xr, mean) / wf + eps).sqrt();
            st[0] = mean;
            st[1] = s;
            // Σ ĝ and Σ ĝ·x̂ in 8 lanes.
            let (mut mg, mut mgx) = ([0.0f32; 8], [0.0f32; 8]);
            for ((xc, gc), yc) in xr.chunks(8).zip(gamma.chunks(8)).zip(gr.chunks(8)) {
                for (l, ((&xv, &gv), &yv)) in xc.iter().zip(gc).zip(yc).enumerate() {
                    let g = yv * gv;
                    mg[l] += g;
                    mgx[l] += g * (xv - mean) * s;
                }
            }
            let mean_g = mg.iter().sum::<f32>() / wf;
            let mean_gx = mgx.iter().sum::<f32>() / wf;
            for (((o, &xv), &gv), &yv) in out.iter_mut().zip(xr).zip(gamma).zip(gr) {
                let xh = (xv - mean) * s;
                let v = s * (yv * gv - mean_g - xh * mean_gx);
                *o = if acc { *o + v } else { v };
            }
        };
        if rows * w < PAR_MIN {
            for (r, (o, st)) in dx.chunks_mut(w).zip(stats.chunks_mut(2)).enumerate() {
                row(r, o, st);
            }
        } else {
            dx.par_chunks_mut(w)
                .zip(stats.par_chunks_mut(2))
                .with_min_len((4096 / w).max(1))
                .enumerate()
                .for_each(|(r, (o, st))| row(r, o, st));
        }
    }

    /// dγ += Σ_r dy·x̂, dβ += Σ_r dy (stats from the input pass).
    fn params(call: &HostCall<'_>) {
        let p: LnBackParams = call.params(7);
        let (rows, w) = (p.rows as usize, p.width as usize);
        if w == 0 {
            return;
        }
        let x = call.input::<f32>(0);
        let dy = call.input::<f32>(2);
        let dgamma = &mut call.output::<f32>(4)[..w];
        let dbeta = &mut call.output::<f32>(5)[..w];
        let stats: &[f32] = call.output::<f32>(6);
        let (per, chunks) = chunking(rows, w);
        chunk_sums(
            chunks,
            2 * w,
            |k, part| {
                let (pg, pb) = part.split_at_mut(w);
                for r in k * per..((k + 1) * per).min(rows) {
                    let (mean, s) = (stats[2 * r], stats[2 * r + 1]);
                    let (xr, gr) = (&x[r * w..][..w], &dy[r * w..][..w]);
                    for (((a, b), &xv), &g) in pg.iter_mut().zip(pb.iter_mut()).zip(xr).zip(gr) {
                        *a += g * (xv - mean) * s;
                        *b += g;
                    }
                }
            },
            |total| {
                let (tg, tb) = total.split_at(w);
                for (d, t) in dgamma.iter_mut().zip(tg) {
                    *d += t;
                }
                for (d, t) in dbeta.iter_mut().zip(tb) {
                    *d += t;
                }
            },
        );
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

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            LnBackParams,
            "LnBackParams",
            &[super::super::COMMON, SRC],
            [rows, width, accumulate, eps]
        );
    }
}
