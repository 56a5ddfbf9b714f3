//! The MπFormer forward on the GPU, written out as the sequence of dispatches
//! it records (spec-models §1.2): point features → SA1 → SA2 → SA3 → tokens
//! (positional encoding, joint token, action token) → pre-norm encoder layers
//! → final LayerNorm of the action token and decoder (one GEMM) → Δq̃.
//!
//! The last encoder layer computes only the action token's query, output
//! projection, LayerNorm and FF (the other tokens are never read again).
//! Everything is allocated once per (weights, batch); `record` adds one
//! forward to a step.

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec, Operand};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::config::MpiFormerConfig;
use crate::model::sa::SaLayer;
use crate::model::sampling::Sampling;
use crate::model::weights::MpiFormerWeights;
use crate::ops::attention::{attention, AttnShape};
use crate::ops::layernorm::{self, Rows, LN_EPS};
use crate::ops::tokens::{point_features, point_tokens, token_constant_rows, token_constants};

enum Step {
    Dispatch(Dispatch),
    Gemm(Gemm),
    /// FPS down all three levels, then every ball query.
    Sampling,
    Sa(usize),
    /// Copies the assembled tokens into the residual stream.
    CopyTokens,
}

pub struct MpiFormer {
    pub config: MpiFormerConfig,
    pub batch: usize,
    /// Input: [B, N, 4], xyz and the label (0 robot, 1 obstacle, 2 target) as w.
    pub cloud: GpuTensor<f32>,
    /// Input: [B, dof], normalised joints.
    pub q: GpuTensor<f32>,
    /// Stages, for parity checks: per-point features [B, N, F] …
    pub point_features: GpuTensor<f32>,
    /// … the sampling hierarchy (centres, indices, neighbour lists) …
    pub sampling: Sampling,
    /// … the three SA layers …
    pub sa: Vec<SaLayer>,
    /// … the token sequence before the encoder [B, L, d] …
    pub tokens: GpuTensor<f32>,
    /// … the residual stream [B, L, d] (after the encoder, its action-token rows
    /// are the encoder output before the final LayerNorm; see `read_encoded`) …
    pub residual: GpuTensor<f32>,
    /// … and the output Δq̃ [B, dof].
    pub delta: GpuTensor<f32>,
    /// [lo xyz, hi xyz] of the positional encoding (from the config; `avoid infer` may override).
    pub bounds: GpuTensor<f32>,
    /// The final LayerNorm's (γ, β), for `read_encoded`.
    final_norm: (Vec<f32>, Vec<f32>),
    steps: Vec<Step>,
    _keep: Vec<GpuTensor<f32>>,
}

/// LayerNorm(γ, β) followed by a Linear with Wᵀ [in, out] and bias b, as
/// a GEMM on normalised rows: (diag(γ)·Wᵀ, b + βᵀ·Wᵀ).
fn fold_layernorm(
    wt: &[f32],
    bias: &[f32],
    (gamma, beta): (&[f32], &[f32]),
) -> (Vec<f32>, Vec<f32>) {
    let (inputs, outputs) = (gamma.len(), bias.len());
    let mut w = vec![0.0f32; wt.len()];
    let mut b: Vec<f64> = bias.iter().map(|&v| v as f64).collect();
    for k in 0..inputs {
        for n in 0..outputs {
            let v = wt[k * outputs + n] as f64;
            w[k * outputs + n] = (gamma[k] as f64 * v) as f32;
            b[n] += beta[k] as f64 * v;
        }
    }
    (w, b.into_iter().map(|v| v as f32).collect())
}

/// Wᵀ of a [out, in] matrix, row-major [in, out].
pub(crate) fn transpose(w: &[f32], outputs: usize, inputs: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for o in 0..outputs {
        for i in 0..inputs {
            t[i * outputs + o] = w[o * inputs + i];
        }
    }
    t
}

impl MpiFormer {
    pub fn new(gpu: &Gpu, w: &MpiFormerWeights, batch: usize) -> Result<Self> {
        w.validate()?;
        let c = w.config.clone();
        if batch == 0 {
            return Err(Error::invalid("MπFormer batch", "must be at least 1"));
        }
        let (d, n, l, ff) = (c.d_model, c.points(), c.tokens(), c.ff_width);
        let dof = c.dof;
        let t = l - 2;
        let mut keep = Vec::new();
        let up = |name: &str, shape: &[usize], data: &[f32]| -> Result<GpuTensor<f32>> {
            gpu.tensor(name, shape, data)
        };

        let cloud = gpu.zeros::<f32>("cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("q", &[batch, dof]);
        let feats = gpu.zeros::<f32>("point features", &[batch, n, c.feature_dim]);
        let label_embedding = up(
            "label embedding",
            &[3, c.feature_dim],
            w.get("point_cloud_embedder.feature_encoder.weight"),
        )?;
        let point_id = up(
            "point ids",
            &[c.robot_points, c.feature_dim],
            w.get("point_cloud_embedder.point_id_embedding"),
        )?;
        let mut steps = vec![Step::Dispatch(point_features(
            gpu,
            &cloud,
            batch,
            n,
            &label_embedding,
            &point_id,
            c.robot_points,
            &feats,
        )?)];

        let sampling = Sampling::new(gpu, &cloud, &c.sampling_shape(batch))?;
        steps.push(Step::Sampling);
        let mut sa: Vec<SaLayer> = Vec::new();
        for i in 0..3 {
            let layer = {
                let (pos, x) = if i == 0 {
                    (&cloud, &feats)
                } else {
                    (&sampling.centres[i - 1], &sa[i - 1].features)
                };
                SaLayer::new(gpu, &w.sa(i), &sampling, i, pos, x, None)?
            };
            sa.push(layer);
            steps.push(Step::Sa(i));
        }

        // Tokens: point tokens, the joint token and the action token in one
        // kernel (the joint and action tokens carry their type embeddings).
        let types = w.get("token_type_embedding.weight");
        let action: Vec<f32> = w
            .get("action_tokens")
            .iter()
            .zip(&types[2 * d..3 * d])
            .map(|(a, b)| a + b)
            .collect();
        let joint_b: Vec<f32> = w
            .get("feature_embedder.bias")
            .iter()
            .zip(&types[d..2 * d])
            .map(|(a, b)| a + b)
            .collect();
        let joint_wt = transpose(w.get("feature_embedder.weight"), d, dof);
        let consts = up(
            "token constants",
            &[token_constant_rows(dof), d],
            &token_constants(&types[..d], &action, &joint_b, &joint_wt),
        )?;
        let b = c.pc_bounds;
        let bounds = up(
            "pc bounds",
            &[6],
            &[b[0][0], b[0][1], b[0][2], b[1][0], b[1][1], b[1][2]],
        )?;
        let tokens = gpu.zeros::<f32>("tokens", &[batch, l, d]);
        steps.push(Step::Dispatch(point_tokens(
            gpu,
            &sa[2].features,
            &sampling.centres[2],
            &q,
            batch,
            t,
            d,
            &consts,
            &bounds,
            &tokens,
        )?));
        steps.push(Step::CopyTokens);
        keep.extend([label_embedding, point_id, consts]);

        // Encoder. The residual stream x is [B, L, d]. Each LayerNorm is folded
        // into the GEMM that follows it (row_norm; γ and β in its weights).
        let x = gpu.zeros::<f32>("residual", &[batch, l, d]);
        let qkv = gpu.zeros::<f32>("qkv", &[batch * l, 3 * d]);
        let att = gpu.zeros::<f32>("attention", &[batch * l, d]);
        let hidden = gpu.zeros::<f32>("ff hidden", &[batch * l, ff]);
        // The action token's rows of a [B, L, width] buffer, as a GEMM operand.
        let action_view = |width: usize| Operand {
            offset: (l - 1) * width,
            row_stride: l * width,
            col_stride: 1,
            batch_stride: 0,
        };
        for layer in 0..c.n_layers {
            let p = format!("encoder.layers.{layer}");
            let last = layer + 1 == c.n_layers;
            // Rows the layer's second half works on: all tokens, or the action token's.
            let (rows, view) = if last {
                (batch, Some(action_view(d)))
            } else {
                (batch * l, None)
            };
            let ln = |name: &str| {
                (
                    w.get(&format!("{p}.{name}.weight")),
                    w.get(&format!("{p}.{name}.bias")),
                )
            };

            let mut wqkv = Vec::with_capacity(3 * d * d);
            let mut bqkv = Vec::with_capacity(3 * d);
            for part in ["query", "key", "value"] {
                wqkv.extend_from_slice(w.get(&format!("{p}.self_attn.{part}.linear.weight")));
                bqkv.extend_from_slice(w.get(&format!("{p}.self_attn.{part}.linear.bias")));
            }
            let (wqkv, bqkv) =
                fold_layernorm(&transpose(&wqkv, 3 * d, d), &bqkv, ln("norm_self_attn"));
            let wqkv = up("LN·Wqkvᵀ", &[d, 3 * d], &wqkv)?;
            let bqkv = up("bqkv", &[3 * d], &bqkv)?;
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                GemmSpec::new(batch * l, d, 3 * d)
                    .row_norm(LN_EPS)
                    .with_bias(),
                &x,
                &wqkv,
                Some(&bqkv),
                &qkv,
            )?));
            let shape = AttnShape {
                batch,
                tokens: l,
                heads: c.n_heads,
                head_dim: c.head_dim(),
                q_begin: if last { l - 1 } else { 0 },
            };
            steps.push(Step::Dispatch(attention(gpu, &qkv, shape, &att)?));

            let wo = up(
                "Woᵀ",
                &[d, d],
                &transpose(w.get(&format!("{p}.self_attn.output.weight")), d, d),
            )?;
            let bo = up("bo", &[d], w.get(&format!("{p}.self_attn.output.bias")))?;
            let (w1, bf1) = fold_layernorm(
                &transpose(w.get(&format!("{p}.feed_forward.layer1.weight")), ff, d),
                w.get(&format!("{p}.feed_forward.layer1.bias")),
                ln("norm_ff"),
            );
            let w1 = up("LN·W1ᵀ", &[d, ff], &w1)?;
            let bf1 = up("b1", &[ff], &bf1)?;
            let w2 = up(
                "W2ᵀ",
                &[ff, d],
                &transpose(w.get(&format!("{p}.feed_forward.layer2.weight")), d, ff),
            )?;
            let bf2 = up("b2", &[d], w.get(&format!("{p}.feed_forward.layer2.bias")))?;
            let on_rows = |mut spec: GemmSpec, a_rows: bool, c_rows: bool| {
                if let Some(v) = view {
                    if a_rows {
                        spec.a = v;
                    }
                    if c_rows {
                        spec.c = v;
                    }
                }
                spec
            };
            // x += out(att); x += FF2(GELU(FF1(LN(x)))), on `rows` rows.
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                on_rows(
                    GemmSpec::new(rows, d, d).with_bias().accumulate(),
                    true,
                    true,
                ),
                &att,
                &wo,
                Some(&bo),
                &x,
            )?));
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                on_rows(
                    GemmSpec::new(rows, d, ff)
                        .row_norm(LN_EPS)
                        .with_bias()
                        .activation(Activation::Gelu),
                    true,
                    false,
                ),
                &x,
                &w1,
                Some(&bf1),
                &hidden,
            )?));
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                on_rows(
                    GemmSpec::new(rows, ff, d).with_bias().accumulate(),
                    false,
                    true,
                ),
                &hidden,
                &w2,
                Some(&bf2),
                &x,
            )?));
            keep.extend([wqkv, bqkv, wo, bo, w1, bf1, w2, bf2]);
        }
        // The final LayerNorm of the action token, folded into the decoder GEMM.
        let (wd, bd) = fold_layernorm(
            &transpose(w.get("action_decoder.weight"), dof, d),
            w.get("action_decoder.bias"),
            (w.get("encoder.norm.weight"), w.get("encoder.norm.bias")),
        );
        let wd = up("LN·decoder Wᵀ", &[d, dof], &wd)?;
        let bd = up("decoder bias", &[dof], &bd)?;
        let delta = gpu.zeros::<f32>("delta q", &[batch, dof]);
        let mut decode = GemmSpec::new(batch, d, dof).row_norm(LN_EPS).with_bias();
        decode.a = action_view(d);
        steps.push(Step::Gemm(Gemm::new(
            gpu,
            decode,
            &x,
            &wd,
            Some(&bd),
            &delta,
        )?));
        keep.extend([wd, bd, qkv, att, hidden]);

        Ok(MpiFormer {
            config: c,
            batch,
            cloud,
            q,
            point_features: feats,
            sampling,
            sa,
            tokens,
            delta,
            bounds,
            residual: x,
            final_norm: (
                w.get("encoder.norm.weight").to_vec(),
                w.get("encoder.norm.bias").to_vec(),
            ),
            steps,
            _keep: keep,
        })
    }

    /// The encoder output for the action token after the final LayerNorm
    /// [B, d], after a forward ran: the GPU folds that LayerNorm into the
    /// decoder, so this applies it on the CPU to the residual stream (a stage
    /// for parity checks, not for the hot path).
    pub fn read_encoded(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let (l, d) = (self.config.tokens(), self.config.d_model);
        let rows = Rows {
            rows: self.batch,
            width: d,
            offset: (l - 1) * d,
            row_stride: l * d,
        };
        let x = gpu.read(&self.residual)?;
        Ok(layernorm::cpu::layernorm(
            &x,
            rows,
            &self.final_norm.0,
            &self.final_norm.1,
        ))
    }

    /// Records one forward (the inputs must already be written).
    pub fn record(&self, rec: &mut Recorder) -> Result<()> {
        for step in &self.steps {
            match step {
                Step::Dispatch(d) => rec.dispatch(d),
                Step::Gemm(g) => g.record(rec),
                Step::Sampling => self.sampling.record(rec),
                Step::Sa(i) => self.sa[*i].record(rec),
                Step::CopyTokens => rec.copy(&self.tokens, &self.residual)?,
            }
        }
        Ok(())
    }
}

impl crate::model::net::PolicyNet for MpiFormer {
    fn batch(&self) -> usize {
        self.batch
    }
    fn layout(&self) -> crate::model::net::CloudLayout {
        crate::model::net::CloudLayout {
            robot: self.config.robot_points,
            obstacles: self.config.obstacle_points,
            target: self.config.target_points,
        }
    }
    fn cloud(&self) -> &GpuTensor<f32> {
        &self.cloud
    }
    fn joints(&self) -> &GpuTensor<f32> {
        &self.q
    }
    fn delta(&self) -> &GpuTensor<f32> {
        &self.delta
    }
    fn record(&self, rec: &mut Recorder) -> Result<()> {
        MpiFormer::record(self, rec)
    }
    fn count_edges(&mut self, gpu: &crate::gpu::Gpu) -> Result<Vec<crate::model::sa::EdgeCount>> {
        self.sa
            .iter_mut()
            .map(|layer| layer.count_edges(gpu))
            .collect()
    }
    fn describe(&self) -> String {
        let c = &self.config;
        format!(
            "MπFormer (d {}, {} layers, {} points)",
            c.d_model,
            c.n_layers,
            c.points()
        )
    }
}
