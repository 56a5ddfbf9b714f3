//! The end of MπFormer's training model: the action token's rows of the
//! last encoder layer through the final LayerNorm and the action decoder
//! to Δq̃, and back from Δq̃'s gradient to the rows' gradient.

use crate::error::Result;
use crate::gpu::gemm::{Gemm, GemmSpec};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::mpiformer::transpose;
use crate::model::weights::MpiFormerWeights;
use crate::ops::layernorm::backward::{LayerNormBackward, LayerNormGrads};
use crate::ops::layernorm::{layernorm, Rows, LN_EPS};
use crate::ops::linear::{LinearBackward, LinearGrads};

pub(super) struct Head {
    /// The action token's rows [B, d] (copied out of the last layer's
    /// output) and their gradient (copied back into its dout).
    pub x: GpuTensor<f32>,
    pub dx: GpuTensor<f32>,
    /// Final LayerNorm (γ, β) and decoder (Wᵀ [d, dof], b), and their gradients.
    pub norm_params: [GpuTensor<f32>; 2],
    pub norm_grads: [GpuTensor<f32>; 2],
    pub decoder_params: [GpuTensor<f32>; 2],
    pub decoder_grads: [GpuTensor<f32>; 2],
    norm: Dispatch,
    decoder: Gemm,
    decoder_back: LinearBackward,
    norm_back: LayerNormBackward,
    /// The normalised rows and their gradient.
    _between: [GpuTensor<f32>; 2],
}

impl Head {
    /// Writes Δq̃ into `delta`; reads its gradient from `ddelta`.
    pub fn new(
        gpu: &Gpu,
        w: &MpiFormerWeights,
        batch: usize,
        delta: &GpuTensor<f32>,
        ddelta: &GpuTensor<f32>,
    ) -> Result<Self> {
        let (d, dof) = (w.config.d_model, w.config.dof);
        let up = |name: &str, data: &[f32]| gpu.tensor(name, &[data.len()], data);
        let norm_params = [
            up("final γ", w.get("encoder.norm.weight"))?,
            up("final β", w.get("encoder.norm.bias"))?,
        ];
        let norm_grads = [
            gpu.zeros::<f32>("d final γ", &[d]),
            gpu.zeros::<f32>("d final β", &[d]),
        ];
        let decoder_params = [
            up(
                "decoder Wᵀ",
                &transpose(w.get("action_decoder.weight"), dof, d),
            )?,
            up("decoder b", w.get("action_decoder.bias"))?,
        ];
        let decoder_grads = [
            gpu.zeros::<f32>("d decoder Wᵀ", &[d * dof]),
            gpu.zeros::<f32>("d decoder b", &[dof]),
        ];
        let x = gpu.zeros::<f32>("action rows", &[batch, d]);
        let dx = gpu.zeros::<f32>("d action rows", &[batch, d]);
        let encoded = gpu.zeros::<f32>("encoded", &[batch, d]);
        let dencoded = gpu.zeros::<f32>("d encoded", &[batch, d]);

        let norm = layernorm(
            gpu,
            &x,
            Rows::contiguous(batch, d),
            &norm_params[0],
            &norm_params[1],
            &encoded,
        )?;
        let decoder = Gemm::new(
            gpu,
            GemmSpec::new(batch, d, dof).with_bias(),
            &encoded,
            &decoder_params[0],
            Some(&decoder_params[1]),
            delta,
        )?;
        let decoder_back = LinearBackward::new(
            gpu,
            batch,
            d,
            dof,
            LinearGrads {
                x: &encoded,
                w: &decoder_params[0],
                dy: ddelta,
                dx: Some(&dencoded),
                dw: &decoder_grads[0],
                db: Some(&decoder_grads[1]),
            },
            false,
            true,
        )?;
        let norm_back = LayerNormBackward::new(
            gpu,
            batch,
            d,
            LN_EPS,
            LayerNormGrads {
                x: &x,
                gamma: &norm_params[0],
                dy: &dencoded,
                dx: &dx,
                dgamma: &norm_grads[0],
                dbeta: &norm_grads[1],
            },
            false,
        )?;
        Ok(Head {
            x,
            dx,
            norm_params,
            norm_grads,
            decoder_params,
            decoder_grads,
            norm,
            decoder,
            decoder_back,
            norm_back,
            _between: [encoded, dencoded],
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        rec.dispatch(&self.norm);
        self.decoder.record(rec);
    }

    /// Δq̃'s gradient to `dx` and the head's parameter gradients (accumulated).
    pub fn record_backward(&self, rec: &mut Recorder) {
        self.decoder_back.record(rec);
        self.norm_back.record(rec);
    }

    /// The gradients `record_backward` accumulates into.
    pub fn grads(&self) -> impl Iterator<Item = &GpuTensor<f32>> {
        self.norm_grads.iter().chain(&self.decoder_grads)
    }
}
