//! MπFormer's training model ↔ the official tensors: the weights repacked
//! into the layouts the training kernels read (`sa_values`,
//! `encoder_layer_params`), and back (`export`, `weights`, `gradients`:
//! every parameter or gradient under its official name and layout, for the
//! PyTorch parity check, the optimiser's checkpoints and model files).

use std::collections::BTreeMap;

use super::MpiFormerTrain;
use crate::error::{Error, Result};
use crate::gpu::{Gpu, GpuTensor};
use crate::model::mpiformer::transpose;
use crate::model::weights::MpiFormerWeights;
use crate::train::encoder::LayerParams;

/// Which tensors `export` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    Params,
    Grads,
}

/// SA layer `sw`'s parameters in `SA_PARAMS` order, laid out as the training
/// kernels read them: the official [out, in] Linears transposed, the first
/// split by its input, [x (cin), pos (3)], into W₁ₓ [cin, c1] and W_pos [3, c1].
pub(super) fn sa_values(sw: &crate::model::sa::SaWeights) -> Vec<Vec<f32>> {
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
pub(super) fn encoder_layer_params(w: &MpiFormerWeights, layer: usize) -> LayerParams {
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
    /// Every parameter (or its gradient) under its official name and layout.
    pub fn export(&self, gpu: &Gpu, which: Which) -> Result<BTreeMap<String, Vec<f32>>> {
        let pick = |p: &GpuTensor<f32>, g: &GpuTensor<f32>| -> Result<Vec<f32>> {
            gpu.read(if which == Which::Params { p } else { g })
        };
        let c = &self.config;
        let d = c.d_model;
        let mut out = BTreeMap::new();
        let (e, de) = (&self.point_embed, &self.point_embed_grads);
        out.insert(
            "point_cloud_embedder.feature_encoder.weight".into(),
            pick(&e[0], &de[0])?,
        );
        out.insert(
            "point_cloud_embedder.point_id_embedding".into(),
            pick(&e[1], &de[1])?,
        );
        let (t, dt) = (&self.tokens.params, &self.tokens.grads);
        out.insert("token_type_embedding.weight".into(), pick(&t[0], &dt[0])?);
        out.insert("action_tokens".into(), pick(&t[1], &dt[1])?);
        out.insert("feature_embedder.bias".into(), pick(&t[2], &dt[2])?);
        out.insert(
            "feature_embedder.weight".into(),
            transpose(&pick(&t[3], &dt[3])?, c.dof, d),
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
        let h = &self.head;
        out.insert(
            "encoder.norm.weight".into(),
            pick(&h.norm_params[0], &h.norm_grads[0])?,
        );
        out.insert(
            "encoder.norm.bias".into(),
            pick(&h.norm_params[1], &h.norm_grads[1])?,
        );
        let dw = pick(&h.decoder_params[0], &h.decoder_grads[0])?;
        out.insert("action_decoder.weight".into(), transpose(&dw, d, c.dof));
        out.insert(
            "action_decoder.bias".into(),
            pick(&h.decoder_params[1], &h.decoder_grads[1])?,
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
