//! BatchNorm1d in training mode over a set-abstraction layer's real edges,
//! forward and backward (`shaders/batchnorm_train.wgsl`). Inference folds the
//! BatchNorms into the Linears (`model::sa`); training cannot, because the
//! statistics are the mini-batch's: mean and biased variance over every real
//! edge (empty ball-query slots, which repeat slot 0, are excluded), running
//! statistics updated with momentum 0.1 and the unbiased variance, as torch.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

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
            && t.count.len() == rows;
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
        let bind = |entry: &'static str, grid: [u32; 3]| -> Result<Dispatch> {
            let k = gpu.kernel(&KernelDesc::plain(entry, &[SRC], &ACCESS, crate::gpu::host::unported))?;
            k.dispatch(gpu, entry, &buffers, grid)
        };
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

pub mod cpu {
    /// Forward and backward over real rows in f64: (y, dx, dγ, dβ, batch
    /// mean, biased batch variance).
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
                y[r * c + ch] = xh(r, ch) * gamma[ch] + beta[ch];
                if real[r] {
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
