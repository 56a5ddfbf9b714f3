//! MπFormer for training: the whole forward with its activations kept and
//! the whole backward, from the training pieces (`train::sa`,
//! `train::encoder`, the embedding and LayerNorm backwards), dropout off.
//! BatchNorms use batch statistics, every encoder layer runs on all tokens,
//! and nothing is folded. `gradients` reads every parameter's gradient back
//! under its official name and layout, for the PyTorch parity check and the
//! optimiser.
//!
//! Between the stages the activations and gradients are moved with buffer
//! copies (the pieces own their buffers): the point features into SA1, each
//! SA output into the next, SA3 into the tokens, the tokens through the
//! layers, the action token's row out for the final LayerNorm.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::gpu::gemm::{Gemm, GemmSpec};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::config::MpiFormerConfig;
use crate::model::fps::FpsRule;
// Wᵀ of a row-major [rows, cols] matrix (the inference model's loader).
use crate::model::mpiformer::transpose;
use crate::model::sampling::{Sampling, SamplingShape};
use crate::model::weights::MpiFormerWeights;
use crate::ops::dropout::site_seed;
use crate::ops::layernorm::backward::{LayerNormBackward, LayerNormGrads};
use crate::ops::layernorm::{layernorm, Rows, LN_EPS};
use crate::ops::linear::{LinearBackward, LinearGrads};
use crate::ops::tokens::backward::{EmbeddingBackward, FeatureGrads, TokenGrads};
use crate::ops::tokens::{point_features, point_tokens, TOKEN_CONSTANT_ROWS};
use crate::train::encoder::{EncoderLayerTrain, LayerIo, LayerParams, LayerShape};
use crate::train::sa::{SaInputs, SaKind, SaLayerTrain, SaShape};

const TOKEN_PARAMS: &str = include_str!("../../shaders/token_params.wgsl");
const TOKEN_PARAMS_ACCESS: [crate::gpu::Access; 11] = {
    let mut a = [crate::gpu::Access::ReadWrite; 11];
    a[10] = crate::gpu::Access::Uniform;
    a
};

/// The host version of a `token_params.wgsl` entry.
fn token_params_host(entry: &str) -> crate::gpu::host::HostFn {
    match entry {
        "pack_token_constants" => host_pack_token_constants,
        "unpack_token_grads" => host_unpack_token_grads,
        _ => crate::gpu::host::no_host_kernel,
    }
}

/// The (channels, rows) a token-params grid covers: c < d, r < 10.
fn token_params_extent(call: &crate::gpu::HostCall<'_>) -> (usize, usize) {
    let d = call.params::<[u32; 4]>(10)[0] as usize;
    let [gx, gy, _] = call.workgroups();
    (
        d.min(gx as usize * 64),
        (gy as usize).min(TOKEN_CONSTANT_ROWS),
    )
}

/// Small (10 × d): serial row copies.
fn host_pack_token_constants(call: &crate::gpu::HostCall<'_>) {
    let d = call.params::<[u32; 4]>(10)[0] as usize;
    let (w, rows) = token_params_extent(call);
    let types = &*call.output::<f32>(0);
    let action = &*call.output::<f32>(1);
    let joint_b = &*call.output::<f32>(2);
    let joint_wt = &*call.output::<f32>(3);
    let consts = call.output::<f32>(4);
    for r in 0..rows {
        let dst = &mut consts[r * d..r * d + w];
        match r {
            0 => dst.copy_from_slice(&types[..w]),
            1 | 2 => {
                let (a, t) = if r == 1 {
                    (&action[..w], &types[2 * d..2 * d + w])
                } else {
                    (&joint_b[..w], &types[d..d + w])
                };
                for ((o, &a), &t) in dst.iter_mut().zip(a).zip(t) {
                    *o = a + t;
                }
            }
            _ => dst.copy_from_slice(&joint_wt[(r - 3) * d..(r - 3) * d + w]),
        }
    }
}

fn host_unpack_token_grads(call: &crate::gpu::HostCall<'_>) {
    let d = call.params::<[u32; 4]>(10)[0] as usize;
    let (w, rows) = token_params_extent(call);
    let dconsts = &*call.output::<f32>(5);
    let dtypes = call.output::<f32>(6);
    let daction = call.output::<f32>(7);
    let djoint_b = call.output::<f32>(8);
    let djoint_wt = call.output::<f32>(9);
    for r in 0..rows {
        let g = &dconsts[r * d..r * d + w];
        match r {
            0 => dtypes[..w].copy_from_slice(g),
            1 => {
                dtypes[2 * d..2 * d + w].copy_from_slice(g);
                daction[..w].copy_from_slice(g);
            }
            2 => {
                dtypes[d..d + w].copy_from_slice(g);
                djoint_b[..w].copy_from_slice(g);
            }
            _ => djoint_wt[(r - 3) * d..(r - 3) * d + w].copy_from_slice(g),
        }
    }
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

pub struct MpiFormerTrain {
    pub config: MpiFormerConfig,
    pub batch: usize,
    /// Inputs: [B, N, 4] (w = label) and [B, 7] normalised joints.
    pub cloud: GpuTensor<f32>,
    pub q: GpuTensor<f32>,
    /// Output Δq̃ [B, 7] and, for the backward, its gradient.
    pub delta: GpuTensor<f32>,
    pub ddelta: GpuTensor<f32>,
    features: Dispatch,
    sampling: Sampling,
    counts: Vec<GpuTensor<u32>>,
    sa: Vec<SaLayerTrain>,
    make_tokens: Dispatch,
    layers: Vec<EncoderLayerTrain>,
    /// The action token's rows (the final LayerNorm's input), the final
    /// LayerNorm and decoder, and their gradients.
    action_x: GpuTensor<f32>,
    final_grads: [GpuTensor<f32>; 2],
    norm: Dispatch,
    decoder: Gemm,
    decoder_grads: [GpuTensor<f32>; 2],
    decoder_back: LinearBackward,
    norm_back: LayerNormBackward,
    daction: GpuTensor<f32>,
    embed_back: EmbeddingBackward,
    /// d label embedding, d point ids, d token constants (scratch for unpack).
    dembed: [GpuTensor<f32>; 3],
    /// Label embedding, point ids, token types [3, d], action token,
    /// joint bias, joint Wᵀ [7, d]; and their gradients (the last four from
    /// the constants' by `unpack`).
    embed_params: [GpuTensor<f32>; 6],
    embed_grads: [GpuTensor<f32>; 4],
    pack: Dispatch,
    unpack: Dispatch,
    /// Final LayerNorm (γ, β) and decoder (Wᵀ [d, 7], b).
    final_norm: [GpuTensor<f32>; 2],
    decoder_params: [GpuTensor<f32>; 2],
    _keep: Vec<GpuTensor<f32>>,
    _pack_params: crate::gpu::Buffer,
}

/// Which tensors `export` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    Params,
    Grads,
}

/// SA layer `sw`'s parameters in `SA_PARAMS` order, laid out as the training
/// kernels read them: the official [out, in] Linears transposed, the first
/// split by its input, [x (cin), pos (3)], into W₁ₓ [cin, c1] and W_pos [3, c1].
fn sa_values(sw: &crate::model::sa::SaWeights) -> Vec<Vec<f32>> {
    let cin = sw.lins[0].inputs - 3;
    let first = &sw.lins[0];
    let wt = transpose(&first.weight, first.outputs, first.inputs);
    let (w1x, w1pos) = wt.split_at(cin * first.outputs);
    vec![
        w1x.to_vec(),
        w1pos.to_vec(),
        first.bias.clone(),
        sw.norms[0].weight.clone(),
        sw.norms[0].bias.clone(),
        transpose(&sw.lins[1].weight, sw.lins[1].outputs, sw.lins[1].inputs),
        sw.lins[1].bias.clone(),
        sw.norms[1].weight.clone(),
        sw.norms[1].bias.clone(),
        transpose(&sw.lins[2].weight, sw.lins[2].outputs, sw.lins[2].inputs),
        sw.lins[2].bias.clone(),
    ]
}

/// Encoder layer `layer`'s parameters from the official tensors: the
/// Linears transposed to [in, out], Q, K and V side by side in one [d, 3d].
fn encoder_layer_params(w: &MpiFormerWeights, layer: usize) -> LayerParams {
    let (d, ff) = (w.config.d_model, w.config.ff_width);
    let p = format!("encoder.layers.{layer}");
    let g = |name: &str| w.get(&format!("{p}.{name}")).to_vec();
    let lin_t = |name: &str, out: usize, inp: usize| {
        transpose(w.get(&format!("{p}.{name}.weight")), out, inp)
    };
    let mut wqkv = vec![0.0f32; d * 3 * d];
    let mut bqkv = Vec::with_capacity(3 * d);
    for (part, name) in ["query", "key", "value"].iter().enumerate() {
        let wt = lin_t(&format!("self_attn.{name}.linear"), d, d);
        for r in 0..d {
            wqkv[r * 3 * d + part * d..r * 3 * d + (part + 1) * d]
                .copy_from_slice(&wt[r * d..(r + 1) * d]);
        }
        bqkv.extend(g(&format!("self_attn.{name}.linear.bias")));
    }
    LayerParams {
        ln1: (g("norm_self_attn.weight"), g("norm_self_attn.bias")),
        wqkv,
        bqkv,
        wo: lin_t("self_attn.output", d, d),
        bo: g("self_attn.output.bias"),
        ln2: (g("norm_ff.weight"), g("norm_ff.bias")),
        w1: lin_t("feed_forward.layer1", ff, d),
        b1: g("feed_forward.layer1.bias"),
        w2: lin_t("feed_forward.layer2", d, ff),
        b2: g("feed_forward.layer2.bias"),
    }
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
        let t = l - 2;
        let up = |name: &str, data: &[f32]| gpu.tensor(name, &[data.len()], data);
        let cloud = gpu.zeros::<f32>("train cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("train q", &[batch, 7]);
        let feats = gpu.zeros::<f32>("train point features", &[batch, n, f]);
        let label = up(
            "label embedding",
            w.get("point_cloud_embedder.feature_encoder.weight"),
        )?;
        let point_id = up(
            "point ids",
            w.get("point_cloud_embedder.point_id_embedding"),
        )?;
        let features = point_features(
            gpu,
            &cloud,
            batch,
            n,
            &label,
            &point_id,
            c.robot_points,
            &feats,
        )?;
        let sampling = Sampling::new(
            gpu,
            &cloud,
            &SamplingShape {
                batch,
                n,
                ratio: c.sa_ratio,
                counts: None,
                rule: FpsRule::TorchCluster,
                radii: c.sa_radii.to_vec(),
                max_neighbours: c.max_neighbours,
            },
        )?;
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
            let values = sa_values(&sw);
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
            let pos = if i == 0 {
                &cloud
            } else {
                &sampling.centres[i - 1]
            };
            // Each layer reads the stage before in place (the point features,
            // then the previous layer's output) and writes its input gradient
            // into that layer's dout (SA1's stays its own: the embeddings' input).
            let inputs = SaInputs {
                pos,
                centres: &sampling.centres[i],
                nbr: &sampling.nbr,
                counts: &count,
                x: Some(sa.last().map_or(&feats, |prev| &prev.out)),
                dx: sa.last().map(|prev| &prev.dout),
            };
            let layer = SaLayerTrain::new(gpu, shape, &values, inputs)?;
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

        let types = up("token types", w.get("token_type_embedding.weight"))?;
        let action = up("action token", w.get("action_tokens"))?;
        let joint_b = up("joint bias", w.get("feature_embedder.bias"))?;
        let joint_wt = up(
            "joint Wᵀ",
            &transpose(w.get("feature_embedder.weight"), d, 7),
        )?;
        let consts = gpu.zeros::<f32>("token constants", &[TOKEN_CONSTANT_ROWS * d]);
        let b = c.pc_bounds;
        let bounds = up(
            "pc bounds",
            &[b[0][0], b[0][1], b[0][2], b[1][0], b[1][1], b[1][2]],
        )?;
        let tokens = gpu.zeros::<f32>("train tokens", &[batch, l, d]);
        let make_tokens = point_tokens(
            gpu,
            &sa[2].out,
            &sampling.centres[2],
            &q,
            batch,
            t,
            d,
            &consts,
            &bounds,
            &tokens,
        )?;

        let ls = LayerShape {
            batch,
            tokens: l,
            d,
            heads: c.n_heads,
            ff: c.ff_width,
        };
        let mut layers: Vec<EncoderLayerTrain> = Vec::new();
        for layer in 0..c.n_layers {
            let params = encoder_layer_params(w, layer);
            // Each layer reads the one before in place (the first, the
            // tokens) and writes its input gradient into that one's dout.
            let io = match layers.last() {
                Some(prev) => LayerIo {
                    x: Some(&prev.out),
                    dx: Some(&prev.dout),
                },
                None => LayerIo {
                    x: Some(&tokens),
                    dx: None,
                },
            };
            let layer = EncoderLayerTrain::chained(gpu, ls, &params, dropout, io)?;
            layers.push(layer);
        }

        let final_norm = [
            up("final γ", w.get("encoder.norm.weight"))?,
            up("final β", w.get("encoder.norm.bias"))?,
        ];
        let final_grads = [
            gpu.zeros::<f32>("d final γ", &[d]),
            gpu.zeros::<f32>("d final β", &[d]),
        ];
        let action_x = gpu.zeros::<f32>("action rows", &[batch, d]);
        let encoded = gpu.zeros::<f32>("encoded", &[batch, d]);
        let norm = layernorm(
            gpu,
            &action_x,
            Rows::contiguous(batch, d),
            &final_norm[0],
            &final_norm[1],
            &encoded,
        )?;
        let decoder_w = up(
            "decoder Wᵀ",
            &transpose(w.get("action_decoder.weight"), 7, d),
        )?;
        let decoder_b = up("decoder b", w.get("action_decoder.bias"))?;
        let delta = gpu.zeros::<f32>("train Δq̃", &[batch, 7]);
        let decoder = Gemm::new(
            gpu,
            GemmSpec::new(batch, d, 7).with_bias(),
            &encoded,
            &decoder_w,
            Some(&decoder_b),
            &delta,
        )?;
        let ddelta = gpu.zeros::<f32>("d Δq̃", &[batch, 7]);
        let decoder_grads = [
            gpu.zeros::<f32>("d decoder Wᵀ", &[d * 7]),
            gpu.zeros::<f32>("d decoder b", &[7]),
        ];
        let dencoded = gpu.zeros::<f32>("d encoded", &[batch, d]);
        let decoder_back = LinearBackward::new(
            gpu,
            batch,
            d,
            7,
            LinearGrads {
                x: &encoded,
                w: &decoder_w,
                dy: &ddelta,
                dx: Some(&dencoded),
                dw: &decoder_grads[0],
                db: Some(&decoder_grads[1]),
            },
            false,
            true,
        )?;
        let daction = gpu.zeros::<f32>("d action rows", &[batch, d]);
        let norm_back = LayerNormBackward::new(
            gpu,
            batch,
            d,
            LN_EPS,
            LayerNormGrads {
                x: &action_x,
                gamma: &final_norm[0],
                dy: &dencoded,
                dx: &daction,
                dgamma: &final_grads[0],
                dbeta: &final_grads[1],
            },
            false,
        )?;
        let dembed = [
            gpu.zeros::<f32>("d label embedding", &[3 * f]),
            gpu.zeros::<f32>("d point ids", &[c.robot_points * f]),
            gpu.zeros::<f32>("d token constants", &[TOKEN_CONSTANT_ROWS * d]),
        ];
        let embed_grads = [
            gpu.zeros::<f32>("d token types", &[3 * d]),
            gpu.zeros::<f32>("d action token", &[d]),
            gpu.zeros::<f32>("d joint bias", &[d]),
            gpu.zeros::<f32>("d joint Wᵀ", &[7 * d]),
        ];
        let pack_params = crate::gpu::uniform(gpu, "token params", &[d as u32, 0, 0, 0]);
        let k = |entry: &'static str| {
            gpu.kernel(&crate::gpu::KernelDesc::plain(
                entry,
                &[TOKEN_PARAMS],
                &TOKEN_PARAMS_ACCESS,
                token_params_host(entry),
            ))
        };
        let buffers = [
            types.buffer(),
            action.buffer(),
            joint_b.buffer(),
            joint_wt.buffer(),
            consts.buffer(),
            dembed[2].buffer(),
            embed_grads[0].buffer(),
            embed_grads[1].buffer(),
            embed_grads[2].buffer(),
            embed_grads[3].buffer(),
            &pack_params,
        ];
        let grid = [crate::gpu::groups_for(d, 64), TOKEN_CONSTANT_ROWS as u32, 1];
        let pack =
            k("pack_token_constants")?.dispatch(gpu, "pack_token_constants", &buffers, grid)?;
        let unpack =
            k("unpack_token_grads")?.dispatch(gpu, "unpack_token_grads", &buffers, grid)?;
        let embed_back = EmbeddingBackward::new(
            gpu,
            batch,
            n,
            f,
            c.robot_points,
            t,
            d,
            FeatureGrads {
                cloud: &cloud,
                dx: &sa[0].dx,
                dlabel: &dembed[0],
                dpoint_id: &dembed[1],
            },
            TokenGrads {
                dtok: &layers[0].dx,
                q: &q,
                dconsts: &dembed[2],
            },
        )?;
        Ok(MpiFormerTrain {
            config: c,
            batch,
            cloud,
            q,
            delta,
            ddelta,
            features,
            sampling,
            counts,
            sa,
            make_tokens,
            layers,
            action_x,
            final_grads,
            norm,
            decoder,
            decoder_grads,
            decoder_back,
            norm_back,
            daction,
            embed_back,
            dembed,
            embed_params: [label, point_id, types, action, joint_b, joint_wt],
            embed_grads,
            pack,
            unpack,
            final_norm,
            decoder_params: [decoder_w, decoder_b],
            _keep: vec![consts, bounds, encoded, dencoded],
            _pack_params: pack_params,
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
        rec.dispatch(&self.pack);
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
        copy_blocks(rec, prev, (l - 1) * d, l * d, &self.action_x, 0, d, b, d);
        rec.dispatch(&self.norm);
        self.decoder.record(rec);
    }

    /// After `record_forward`: every parameter gradient from `ddelta`
    /// (accumulated: `zero_grads` first).
    pub fn record_backward(&self, rec: &mut Recorder) {
        let (b, l, d) = (self.batch, self.config.tokens(), self.config.d_model);
        self.decoder_back.record(rec);
        self.norm_back.record(rec);
        // Only the action token's rows of the last layer's output carry gradient.
        let last = self.layers.last().expect("at least one layer");
        rec.clear(&last.dout);
        copy_blocks(
            rec,
            &self.daction,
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
        rec.dispatch(&self.unpack);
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
            .final_grads
            .iter()
            .chain(&self.decoder_grads)
            .chain(&self.dembed)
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
        let e = &self.embed_params;
        let mut out: Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> =
            vec![(&e[0], &self.dembed[0]), (&e[1], &self.dembed[1])];
        out.extend(e[2..].iter().zip(&self.embed_grads));
        for s in &self.sa {
            out.extend(s.params.iter().zip(&s.grads));
        }
        for l in &self.layers {
            out.extend(l.params.iter().zip(&l.grads));
        }
        out.extend(self.final_norm.iter().zip(&self.final_grads));
        out.extend(self.decoder_params.iter().zip(&self.decoder_grads));
        out
    }

    /// Every parameter (or its gradient) under its official name and layout.
    pub fn export(&self, gpu: &Gpu, which: Which) -> Result<BTreeMap<String, Vec<f32>>> {
        let pick = |p: &GpuTensor<f32>, g: &GpuTensor<f32>| -> Result<Vec<f32>> {
            gpu.read(if which == Which::Params { p } else { g })
        };
        let c = &self.config;
        let d = c.d_model;
        let mut out = BTreeMap::new();
        let e = &self.embed_params;
        out.insert(
            "point_cloud_embedder.feature_encoder.weight".into(),
            pick(&e[0], &self.dembed[0])?,
        );
        out.insert(
            "point_cloud_embedder.point_id_embedding".into(),
            pick(&e[1], &self.dembed[1])?,
        );
        out.insert(
            "token_type_embedding.weight".into(),
            pick(&e[2], &self.embed_grads[0])?,
        );
        out.insert("action_tokens".into(), pick(&e[3], &self.embed_grads[1])?);
        out.insert(
            "feature_embedder.bias".into(),
            pick(&e[4], &self.embed_grads[2])?,
        );
        out.insert(
            "feature_embedder.weight".into(),
            transpose(&pick(&e[5], &self.embed_grads[3])?, 7, d),
        );
        for (i, s) in self.sa.iter().enumerate() {
            let p = format!("point_cloud_embedder.sa{}_module.conv.local_nn", i + 1);
            let g: Vec<Vec<f32>> = s
                .params
                .iter()
                .zip(&s.grads)
                .map(|(a, b)| pick(a, b))
                .collect::<Result<_>>()?;
            let [ci, c1, c2, c3] = s.shape.widths;
            let w1: Vec<f32> = [g[0].clone(), g[1].clone()].concat(); // [cin + 3, c1]
            out.insert(format!("{p}.lins.0.weight"), transpose(&w1, ci + 3, c1));
            out.insert(format!("{p}.lins.0.bias"), g[2].clone());
            out.insert(format!("{p}.norms.0.module.weight"), g[3].clone());
            out.insert(format!("{p}.norms.0.module.bias"), g[4].clone());
            out.insert(format!("{p}.lins.1.weight"), transpose(&g[5], c1, c2));
            out.insert(format!("{p}.lins.1.bias"), g[6].clone());
            out.insert(format!("{p}.norms.1.module.weight"), g[7].clone());
            out.insert(format!("{p}.norms.1.module.bias"), g[8].clone());
            out.insert(format!("{p}.lins.2.weight"), transpose(&g[9], c2, c3));
            out.insert(format!("{p}.lins.2.bias"), g[10].clone());
        }
        for (li, layer) in self.layers.iter().enumerate() {
            let p = format!("encoder.layers.{li}");
            let g: Vec<Vec<f32>> = layer
                .params
                .iter()
                .zip(&layer.grads)
                .map(|(a, b)| pick(a, b))
                .collect::<Result<_>>()?;
            out.insert(format!("{p}.norm_self_attn.weight"), g[0].clone());
            out.insert(format!("{p}.norm_self_attn.bias"), g[1].clone());
            for (part, name) in ["query", "key", "value"].iter().enumerate() {
                let mut wt = vec![0.0f32; d * d];
                for r in 0..d {
                    wt[r * d..(r + 1) * d]
                        .copy_from_slice(&g[2][r * 3 * d + part * d..r * 3 * d + (part + 1) * d]);
                }
                out.insert(
                    format!("{p}.self_attn.{name}.linear.weight"),
                    transpose(&wt, d, d),
                );
                out.insert(
                    format!("{p}.self_attn.{name}.linear.bias"),
                    g[3][part * d..(part + 1) * d].to_vec(),
                );
            }
            out.insert(
                format!("{p}.self_attn.output.weight"),
                transpose(&g[4], d, d),
            );
            out.insert(format!("{p}.self_attn.output.bias"), g[5].clone());
            out.insert(format!("{p}.norm_ff.weight"), g[6].clone());
            out.insert(format!("{p}.norm_ff.bias"), g[7].clone());
            out.insert(
                format!("{p}.feed_forward.layer1.weight"),
                transpose(&g[8], d, c.ff_width),
            );
            out.insert(format!("{p}.feed_forward.layer1.bias"), g[9].clone());
            out.insert(
                format!("{p}.feed_forward.layer2.weight"),
                transpose(&g[10], c.ff_width, d),
            );
            out.insert(format!("{p}.feed_forward.layer2.bias"), g[11].clone());
        }
        out.insert(
            "encoder.norm.weight".into(),
            pick(&self.final_norm[0], &self.final_grads[0])?,
        );
        out.insert(
            "encoder.norm.bias".into(),
            pick(&self.final_norm[1], &self.final_grads[1])?,
        );
        let dw = pick(&self.decoder_params[0], &self.decoder_grads[0])?;
        out.insert("action_decoder.weight".into(), transpose(&dw, d, 7));
        out.insert(
            "action_decoder.bias".into(),
            pick(&self.decoder_params[1], &self.decoder_grads[1])?,
        );
        Ok(out)
    }

    /// The current weights as a model file: the parameters and the
    /// BatchNorms' running statistics under their official names.
    pub fn weights(&self, gpu: &Gpu) -> Result<crate::model::weights::MpiFormerWeights> {
        use crate::model::weights::{expected, MpiFormerWeights, Tensor};
        let mut values = self.export(gpu, Which::Params)?;
        for (i, s) in self.sa.iter().enumerate() {
            let p = format!("point_cloud_embedder.sa{}_module.conv.local_nn", i + 1);
            for (k, running) in s.running.iter().enumerate() {
                let r = gpu.read(running)?;
                let (mean, var) = r.split_at(r.len() / 2);
                values.insert(format!("{p}.norms.{k}.module.running_mean"), mean.to_vec());
                values.insert(format!("{p}.norms.{k}.module.running_var"), var.to_vec());
            }
        }
        let mut tensors = std::collections::BTreeMap::new();
        for (name, shape) in expected(&self.config) {
            let data = values.remove(&name).ok_or_else(|| {
                Error::invalid("training model export", format!("{name} is missing"))
            })?;
            tensors.insert(name, Tensor { shape, data });
        }
        let w = MpiFormerWeights {
            config: self.config.clone(),
            tensors,
        };
        w.validate()?;
        Ok(w)
    }

    /// Every parameter's gradient under its official name and layout.
    pub fn gradients(&self, gpu: &Gpu) -> Result<BTreeMap<String, Vec<f32>>> {
        self.export(gpu, Which::Grads)
    }
}
