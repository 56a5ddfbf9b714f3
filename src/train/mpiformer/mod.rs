//! MπFormer for training: the whole forward with its activations kept and
//! the whole backward, from the training pieces (`train::sa`,
//! `train::encoder`, the embedding and LayerNorm backwards), with the
//! transformer's dropout at the rate given. BatchNorms use batch statistics, every encoder layer runs on all tokens,
//! and nothing is folded. `gradients` (official.rs) reads every parameter's
//! gradient back under its official name and layout, for the PyTorch parity
//! check and the optimiser.
//!
//! Each SA layer and each encoder layer reads the stage before it in place
//! and writes its input gradient into that stage's output gradient; what is
//! still copied: the level counts into each SA layer, the action token's rows
//! out of the last layer (and their gradient back), and the point tokens'
//! gradient into SA3's layout.
//!
//! The constructor is the list of stages, each built by its own function:
//! the inputs and point embeddings, the sampling, the SA layers, the token
//! constants (token_params.rs), the tokens, the encoder layers, the head
//! (head.rs) and the embeddings' backward.

mod head;
mod official;
mod token_params;

pub use official::Which;

use crate::error::{Error, Result};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::config::MpiFormerConfig;
use crate::model::sampling::Sampling;
use crate::model::weights::MpiFormerWeights;
use crate::ops::dropout::site_seed;
use crate::ops::tokens::backward::{EmbeddingBackward, FeatureGrads, TokenGrads};
use crate::ops::tokens::{point_features, point_tokens};
use crate::train::encoder::{EncoderLayerTrain, LayerIo, LayerShape};
use crate::train::sa::{SaInputs, SaKind, SaLayerTrain, SaShape};
use head::Head;
use official::{encoder_layer_params, sa_values};
use token_params::TokenParams;

pub struct MpiFormerTrain {
    pub config: MpiFormerConfig,
    pub batch: usize,
    /// Inputs: [B, N, 4] (w = label) and [B, dof] normalised joints.
    pub cloud: GpuTensor<f32>,
    pub q: GpuTensor<f32>,
    /// Output Δq̃ [B, dof] and, for the backward, its gradient.
    pub delta: GpuTensor<f32>,
    pub ddelta: GpuTensor<f32>,
    /// The label embedding and the point ids, and their gradients.
    point_embed: [GpuTensor<f32>; 2],
    point_embed_grads: [GpuTensor<f32>; 2],
    features: Dispatch,
    sampling: Sampling,
    counts: Vec<GpuTensor<u32>>,
    sa: Vec<SaLayerTrain>,
    tokens: TokenParams,
    make_tokens: Dispatch,
    layers: Vec<EncoderLayerTrain>,
    head: Head,
    embed_back: EmbeddingBackward,
    /// The point features and the tokens (read in place by SA1 and layer 1),
    /// and the cloud's bounds.
    _keep: [GpuTensor<f32>; 3],
}

impl MpiFormerTrain {
    /// `dropout`: the transformer's rate (0.1 in training, 0 for the
    /// gradient-parity check); set each step's masks with `set_dropout_seed`.
    pub fn new(gpu: &Gpu, w: &MpiFormerWeights, batch: usize, dropout: f64) -> Result<Self> {
        w.validate()?;
        let c = w.config.clone();
        if batch == 0 {
            return Err(Error::invalid("training batch", "must be at least 1"));
        }
        let (d, n, l, f) = (c.d_model, c.points(), c.tokens(), c.feature_dim);
        let cloud = gpu.zeros::<f32>("train cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("train q", &[batch, c.dof]);
        let delta = gpu.zeros::<f32>("train Δq̃", &[batch, c.dof]);
        let ddelta = gpu.zeros::<f32>("d Δq̃", &[batch, c.dof]);
        let up = |name: &str, data: &[f32]| gpu.tensor(name, &[data.len()], data);
        let point_embed = [
            up(
                "label embedding",
                w.get("point_cloud_embedder.feature_encoder.weight"),
            )?,
            up(
                "point ids",
                w.get("point_cloud_embedder.point_id_embedding"),
            )?,
        ];
        let point_embed_grads = [
            gpu.zeros::<f32>("d label embedding", &[3 * f]),
            gpu.zeros::<f32>("d point ids", &[c.robot_points * f]),
        ];
        let feats = gpu.zeros::<f32>("train point features", &[batch, n, f]);
        let features = point_features(
            gpu,
            &cloud,
            batch,
            n,
            &point_embed[0],
            &point_embed[1],
            c.robot_points,
            &feats,
        )?;
        let sampling = Sampling::new(gpu, &cloud, &c.sampling_shape(batch))?;
        let (sa, counts) = sa_layers(gpu, w, batch, &sampling, &cloud, &feats)?;

        let tokens = TokenParams::new(gpu, w)?;
        let b = c.pc_bounds;
        let bounds = up(
            "pc bounds",
            &[b[0][0], b[0][1], b[0][2], b[1][0], b[1][1], b[1][2]],
        )?;
        let token_rows = gpu.zeros::<f32>("train tokens", &[batch, l, d]);
        let make_tokens = point_tokens(
            gpu,
            &sa[2].out,
            &sampling.centres[2],
            &q,
            batch,
            l - 2,
            d,
            &tokens.consts,
            &bounds,
            &token_rows,
        )?;
        let shape = LayerShape {
            batch,
            tokens: l,
            d,
            heads: c.n_heads,
            ff: c.ff_width,
        };
        let layers = encoder_layers(gpu, w, shape, dropout, &token_rows)?;
        let head = Head::new(gpu, w, batch, &delta, &ddelta)?;
        let embed_back = EmbeddingBackward::new(
            gpu,
            batch,
            n,
            f,
            c.robot_points,
            l - 2,
            d,
            FeatureGrads {
                cloud: &cloud,
                dx: &sa[0].dx,
                dlabel: &point_embed_grads[0],
                dpoint_id: &point_embed_grads[1],
            },
            TokenGrads {
                dtok: &layers[0].dx,
                q: &q,
                dconsts: &tokens.dconsts,
            },
        )?;
        Ok(MpiFormerTrain {
            config: c,
            batch,
            cloud,
            q,
            delta,
            ddelta,
            point_embed,
            point_embed_grads,
            features,
            sampling,
            counts,
            sa,
            tokens,
            make_tokens,
            layers,
            head,
            embed_back,
            _keep: [feats, token_rows, bounds],
        })
    }

    /// This step's dropout masks (each layer's sites from `seed` mixed with
    /// the layer's number).
    pub fn set_dropout_seed(&self, gpu: &Gpu, seed: u32) {
        for (l, layer) in self.layers.iter().enumerate() {
            layer.set_dropout_seed(gpu, site_seed(seed, 0x100 + l as u32));
        }
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        self.tokens.record_pack(rec);
        rec.dispatch(&self.features);
        self.sampling.record(rec);
        let b = self.batch;
        for (i, layer) in self.sa.iter().enumerate() {
            let lv = &self.sampling.levels[i];
            rec.copy_bytes(
                self.sampling.count.buffer(),
                (lv.count_offset * 4) as u64,
                self.counts[i].buffer(),
                0,
                (b * lv.k * 4) as u64,
            );
            layer.record_forward(rec);
        }
        rec.dispatch(&self.make_tokens);
        for layer in &self.layers {
            layer.record_forward(rec);
        }
        let prev = &self.layers.last().expect("at least one layer").out;
        let (l, d) = (self.config.tokens(), self.config.d_model);
        copy_blocks(rec, prev, (l - 1) * d, l * d, &self.head.x, 0, d, b, d);
        self.head.record_forward(rec);
    }

    /// After `record_forward`: every parameter gradient from `ddelta`
    /// (accumulated: `zero_grads` first).
    pub fn record_backward(&self, rec: &mut Recorder) {
        let (b, l, d) = (self.batch, self.config.tokens(), self.config.d_model);
        self.head.record_backward(rec);
        // Only the action token's rows of the last layer's output carry gradient.
        let last = self.layers.last().expect("at least one layer");
        rec.clear(&last.dout);
        copy_blocks(
            rec,
            &self.head.dx,
            0,
            d,
            &last.dout,
            (l - 1) * d,
            l * d,
            b,
            d,
        );
        // Each layer writes its input gradient into the previous one's dout.
        for layer in self.layers.iter().rev() {
            layer.record_backward(rec);
        }
        // The point tokens' gradient is SA3's output gradient.
        let t = l - 2;
        copy_blocks(
            rec,
            &self.layers[0].dx,
            0,
            l * d,
            &self.sa[2].dout,
            0,
            t * d,
            b,
            t * d,
        );
        for layer in self.sa.iter().rev() {
            layer.record_backward(rec);
        }
        self.embed_back.record(rec);
        self.tokens.record_unpack(rec);
    }

    /// Zeroes every parameter gradient (on the GPU, in the step's recorder).
    pub fn record_zero_grads(&self, rec: &mut Recorder) {
        for s in &self.sa {
            s.record_zero_grads(rec);
        }
        for layer in &self.layers {
            layer.record_zero_grads(rec);
        }
        for t in self
            .head
            .grads()
            .chain(&self.point_embed_grads)
            .chain([&self.tokens.dconsts])
        {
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
        let mut out: Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> = self
            .point_embed
            .iter()
            .zip(&self.point_embed_grads)
            .collect();
        out.extend(self.tokens.params.iter().zip(&self.tokens.grads));
        for s in &self.sa {
            out.extend(s.params.iter().zip(&s.grads));
        }
        for l in &self.layers {
            out.extend(l.params.iter().zip(&l.grads));
        }
        let h = &self.head;
        out.extend(h.norm_params.iter().zip(&h.norm_grads));
        out.extend(h.decoder_params.iter().zip(&h.decoder_grads));
        out
    }
}

/// The three SA layers on the sampling's levels, with their level-count
/// buffers: each reads the stage before in place (the point features, then
/// the previous layer's output) and writes its input gradient into that
/// layer's dout (SA1's stays its own: the embeddings' input).
fn sa_layers(
    gpu: &Gpu,
    w: &MpiFormerWeights,
    batch: usize,
    sampling: &Sampling,
    cloud: &GpuTensor<f32>,
    feats: &GpuTensor<f32>,
) -> Result<(Vec<SaLayerTrain>, Vec<GpuTensor<u32>>)> {
    let mut counts = Vec::new();
    let mut sa: Vec<SaLayerTrain> = Vec::new();
    for i in 0..3 {
        let lv = &sampling.levels[i];
        let sw = w.sa(i);
        let cin = sw.lins[0].inputs - 3;
        let widths = [
            cin,
            sw.lins[0].outputs,
            sw.lins[1].outputs,
            sw.lins[2].outputs,
        ];
        let count = gpu.zeros::<u32>("level counts", &[batch * lv.k]);
        let shape = SaShape {
            batch,
            n: lv.n,
            k: lv.k,
            slots: sampling.max_neighbours,
            widths,
            nbr_offset: lv.nbr_offset,
            kind: SaKind::MpiFormer,
        };
        let inputs = SaInputs {
            pos: if i == 0 {
                cloud
            } else {
                &sampling.centres[i - 1]
            },
            centres: &sampling.centres[i],
            nbr: &sampling.nbr,
            counts: &count,
            x: Some(sa.last().map_or(feats, |prev| &prev.out)),
            dx: sa.last().map(|prev| &prev.dout),
        };
        let layer = SaLayerTrain::new(gpu, shape, &sa_values(&sw), inputs)?;
        // Training continues the checkpoint's running statistics.
        for (k, norm) in sw.norms.iter().enumerate() {
            gpu.write(
                &layer.running[k],
                &[norm.running_mean.clone(), norm.running_var.clone()].concat(),
            )?;
        }
        sa.push(layer);
        counts.push(count);
    }
    Ok((sa, counts))
}

/// The encoder layers: each reads the one before in place (the first, the
/// tokens) and writes its input gradient into that one's dout.
fn encoder_layers(
    gpu: &Gpu,
    w: &MpiFormerWeights,
    shape: LayerShape,
    dropout: f64,
    tokens: &GpuTensor<f32>,
) -> Result<Vec<EncoderLayerTrain>> {
    let mut layers: Vec<EncoderLayerTrain> = Vec::new();
    for layer in 0..w.config.n_layers {
        let io = LayerIo {
            x: Some(layers.last().map_or(tokens, |prev| &prev.out)),
            dx: layers.last().map(|prev| &prev.dout),
        };
        let params = encoder_layer_params(w, layer);
        layers.push(EncoderLayerTrain::chained(
            gpu, shape, &params, dropout, io,
        )?);
    }
    Ok(layers)
}

/// Copies `len` floats from `src[from..]` to `dst[to..]`.
fn copy_span(
    rec: &mut Recorder,
    src: &GpuTensor<f32>,
    from: usize,
    dst: &GpuTensor<f32>,
    to: usize,
    len: usize,
) {
    rec.copy_bytes(
        src.buffer(),
        (from * 4) as u64,
        dst.buffer(),
        (to * 4) as u64,
        (len * 4) as u64,
    );
}

/// A batch of `blocks` blocks of `len` floats, from stride `s_stride` at
/// `s_off` to stride `d_stride` at `d_off`.
#[allow(clippy::too_many_arguments)]
fn copy_blocks(
    rec: &mut Recorder,
    src: &GpuTensor<f32>,
    s_off: usize,
    s_stride: usize,
    dst: &GpuTensor<f32>,
    d_off: usize,
    d_stride: usize,
    blocks: usize,
    len: usize,
) {
    for b in 0..blocks {
        copy_span(
            rec,
            src,
            s_off + b * s_stride,
            dst,
            d_off + b * d_stride,
            len,
        );
    }
}
