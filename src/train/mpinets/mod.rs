//! MπNets for training (spec-models §3.2, §3.4): the forward of
//! `model::mpinets` with its activations kept, and the backward, from the
//! training kernels. Sampling as the inference model (pointnet2_ops' FPS and
//! ball query) → SA1, SA2 (`SaKind::MpiNets` layers; the 1/r of
//! pointnet2_ops' relative positions is applied to the positions, by a 4×4
//! diagonal GEMM, so the position weights stay in the official units) → SA3
//! over all SA2 centres on absolute positions (points.rs) → fc_layer
//! (Linear, GroupNorm + LeakyReLU, twice, Linear) → pc code; the joint
//! encoder → joint code; the decoder, whose first Linear is kept as its
//! pc-code and joint-code column blocks (no concatenation buffer) → Δq̃
//! (mlps.rs).
//!
//! Every parameter is held [in, out]; `export` (official.rs) writes the
//! official names and layouts back. MπNets has no dropout and no BatchNorm,
//! so training and inference forwards are the same function.

mod mlps;
mod official;
mod points;

use crate::error::{Error, Result};
use crate::gpu::{Gpu, GpuTensor, Recorder};
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::sampling::Sampling;
use crate::train::sa::SaLayerTrain;
use official::{Official, Registry};

type Step = Box<dyn Fn(&mut Recorder)>;

pub struct MpiNetsTrain {
    pub config: MpiNetsConfig,
    pub batch: usize,
    /// Input [B, N, 4] (xyz, label) and q̃ [B, dof] (MπNets' normalisation).
    pub cloud: GpuTensor<f32>,
    pub q: GpuTensor<f32>,
    /// Output Δq̃ [B, dof] and its gradient (the loss writes it).
    pub delta: GpuTensor<f32>,
    pub ddelta: GpuTensor<f32>,
    sampling: Sampling,
    sa: Vec<SaLayerTrain>,
    counts: Vec<GpuTensor<u32>>,
    params: Vec<GpuTensor<f32>>,
    grads: Vec<GpuTensor<f32>>,
    /// Gradient tensors the backward accumulates into besides `grads`.
    scratch: Vec<GpuTensor<f32>>,
    _keep: Vec<GpuTensor<f32>>,
    official: Vec<Official>,
    /// The SA layers' scaled inputs (after the sampling), then the MLPs'
    /// forward (after the SA layers) and backward (before them).
    prepare: Step,
    forward: Vec<Step>,
    backward: Vec<Step>,
}

/// Which tensors `export` reads.
pub use crate::train::mpiformer::Which;

impl MpiNetsTrain {
    pub fn new(gpu: &Gpu, w: &MpiNetsWeights, batch: usize) -> Result<Self> {
        w.validate()?;
        let c = w.config.clone();
        if batch == 0 {
            return Err(Error::invalid("training batch", "must be at least 1"));
        }
        let n = c.points();
        let cloud = gpu.zeros::<f32>("train cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("train q", &[batch, c.dof()]);
        let sampling = Sampling::new(gpu, &cloud, &c.sampling_shape(batch))?;
        let prepared = points::prepare(gpu, &c, batch, &cloud, &sampling)?;
        let mut reg = Registry {
            gpu,
            params: Vec::new(),
            grads: Vec::new(),
            official: Vec::new(),
        };
        let (sa, counts) = points::sa_layers(&mut reg, w, batch, &sampling, &prepared)?;
        let scratch = sa
            .iter()
            .map(|s| s.grads.last().expect("scatter target").clone_handle())
            .collect();
        let ids = mlps::MlpIds::register(&mut reg, w)?;
        let sa3 = (&sa[2].out, &sa[2].dout);
        let mlps = mlps::mlps(gpu, &reg, &ids, &c, batch, sa3, &q)?;
        Ok(MpiNetsTrain {
            config: c,
            batch,
            cloud,
            q,
            delta: mlps.delta,
            ddelta: mlps.ddelta,
            sampling,
            sa,
            counts,
            params: reg.params,
            grads: reg.grads,
            scratch,
            _keep: prepared.keep,
            official: reg.official,
            prepare: prepared.step,
            forward: mlps.forward,
            backward: mlps.backward,
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        self.sampling.record(rec);
        (self.prepare)(rec);
        let b = self.batch;
        for (i, layer) in self.sa.iter().enumerate() {
            if i < 2 {
                let lv = &self.sampling.levels[i];
                rec.copy_bytes(
                    self.sampling.count.buffer(),
                    (lv.count_offset * 4) as u64,
                    self.counts[i].buffer(),
                    0,
                    (b * lv.k * 4) as u64,
                );
            }
            layer.record_forward(rec);
        }
        for step in &self.forward {
            step(rec);
        }
    }

    /// After `record_forward`: every parameter gradient from `ddelta`
    /// (accumulated: `zero_grads` first).
    pub fn record_backward(&self, rec: &mut Recorder) {
        for step in &self.backward {
            step(rec);
        }
        // Each layer reads the stage before in place and writes its input
        // gradient into the previous layer's dout.
        for layer in self.sa.iter().rev() {
            layer.record_backward(rec);
        }
    }

    /// Zeroes every parameter gradient and the scatter targets (on the GPU,
    /// in the step's recorder).
    pub fn record_zero_grads(&self, rec: &mut Recorder) {
        for t in self.grads.iter().chain(&self.scratch) {
            rec.clear(t);
        }
    }

    /// `record_zero_grads` in a submit of its own (tests, one-off use).
    pub fn zero_grads(&self, gpu: &Gpu) -> Result<()> {
        let mut rec = Recorder::new(gpu, "zero gradients");
        self.record_zero_grads(&mut rec);
        rec.run()
    }

    /// Every (parameter, gradient) pair, for the optimiser.
    pub fn parameters(&self) -> Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> {
        self.params.iter().zip(&self.grads).collect()
    }
}
