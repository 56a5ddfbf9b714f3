//! MπFormer weights under the official state-dict names (spec-models §1.4,
//! Appendix A), in safetensors with the config in the metadata. Loading is
//! strict: a missing, unexpected or mis-shaped tensor is an error naming it.
//! The `mpiformer.` prefix of Lightning checkpoints is accepted, BatchNorm
//! `num_batches_tracked` counters are ignored, and without a config in the
//! metadata d_model, layers, FF width and point-id count come from the shapes.

use std::collections::{BTreeMap, HashMap};

use rand::Rng;

use crate::error::{Error, Result};
use crate::model::config::MpiFormerConfig;
use crate::model::sa::{BatchNorm, Linear, SaWeights};

pub const PREFIX: &str = "mpiformer.";

#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MpiFormerWeights {
    pub config: MpiFormerConfig,
    pub tensors: BTreeMap<String, Tensor>,
}

fn sa_prefix(i: usize) -> String {
    format!("point_cloud_embedder.sa{}_module.conv.local_nn", i + 1)
}

fn layer_prefix(l: usize) -> String {
    format!("encoder.layers.{l}")
}

/// Every tensor a model of `c` has, with its shape.
pub fn expected(c: &MpiFormerConfig) -> Vec<(String, Vec<usize>)> {
    let d = c.d_model;
    let mut v: Vec<(String, Vec<usize>)> = vec![
        ("action_tokens".into(), vec![1, 1, d]),
        (
            "point_cloud_embedder.point_id_embedding".into(),
            vec![1, c.robot_points, c.feature_dim],
        ),
    ];
    for (i, ch) in c.sa_channels().iter().enumerate() {
        let p = sa_prefix(i);
        for l in 0..3 {
            v.push((format!("{p}.lins.{l}.weight"), vec![ch[l + 1], ch[l]]));
            v.push((format!("{p}.lins.{l}.bias"), vec![ch[l + 1]]));
        }
        for n in 0..2 {
            for t in ["weight", "bias", "running_mean", "running_var"] {
                v.push((format!("{p}.norms.{n}.module.{t}"), vec![ch[n + 1]]));
            }
        }
    }
    v.push((
        "point_cloud_embedder.feature_encoder.weight".into(),
        vec![3, c.feature_dim],
    ));
    v.push(("feature_embedder.weight".into(), vec![d, c.dof]));
    v.push(("feature_embedder.bias".into(), vec![d]));
    v.push(("action_decoder.weight".into(), vec![c.dof, d]));
    v.push(("action_decoder.bias".into(), vec![c.dof]));
    for l in 0..c.n_layers {
        let p = layer_prefix(l);
        for q in ["query", "key", "value"] {
            v.push((format!("{p}.self_attn.{q}.linear.weight"), vec![d, d]));
            v.push((format!("{p}.self_attn.{q}.linear.bias"), vec![d]));
        }
        v.push((format!("{p}.self_attn.output.weight"), vec![d, d]));
        v.push((format!("{p}.self_attn.output.bias"), vec![d]));
        v.push((
            format!("{p}.feed_forward.layer1.weight"),
            vec![c.ff_width, d],
        ));
        v.push((format!("{p}.feed_forward.layer1.bias"), vec![c.ff_width]));
        v.push((
            format!("{p}.feed_forward.layer2.weight"),
            vec![d, c.ff_width],
        ));
        v.push((format!("{p}.feed_forward.layer2.bias"), vec![d]));
        for n in ["norm_self_attn", "norm_ff"] {
            v.push((format!("{p}.{n}.weight"), vec![d]));
            v.push((format!("{p}.{n}.bias"), vec![d]));
        }
    }
    v.push(("encoder.norm.weight".into(), vec![d]));
    v.push(("encoder.norm.bias".into(), vec![d]));
    v.push(("token_type_embedding.weight".into(), vec![3, d]));
    v
}

fn fail(m: String) -> Error {
    Error::Format {
        what: "MπFormer weights".into(),
        message: m,
    }
}

impl MpiFormerWeights {
    /// Random weights (Linear: U(±1/√fan_in); embeddings and tokens: U(−1, 1);
    /// norms near identity), for tests and benchmarks.
    pub fn random(config: MpiFormerConfig, rng: &mut impl Rng) -> Result<Self> {
        config.validate()?;
        let mut tensors = BTreeMap::new();
        for (name, shape) in expected(&config) {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if name.ends_with("running_var") {
                (0..n).map(|_| rng.random_range(0.5..2.0)).collect()
            } else if name.contains("norm") && name.ends_with("weight") {
                (0..n).map(|_| rng.random_range(0.7..1.3)).collect()
            } else if name.ends_with("weight")
                && shape.len() == 2
                && !name.contains("embed")
                && !name.contains("encoder.weight")
            {
                let b = 1.0 / (shape[1] as f32).sqrt();
                (0..n).map(|_| rng.random_range(-b..b)).collect()
            } else if name.ends_with("bias") || name.ends_with("running_mean") {
                (0..n).map(|_| rng.random_range(-0.1..0.1)).collect()
            } else {
                (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
            };
            tensors.insert(name, Tensor { shape, data });
        }
        Ok(MpiFormerWeights { config, tensors })
    }

    pub fn get(&self, name: &str) -> &[f32] {
        &self
            .tensors
            .get(name)
            .unwrap_or_else(|| panic!("weights were validated but lack {name}"))
            .data
    }

    pub fn linear(&self, name: &str) -> Linear {
        let w = &self.tensors[&format!("{name}.weight")];
        Linear {
            weight: w.data.clone(),
            bias: self.get(&format!("{name}.bias")).to_vec(),
            inputs: w.shape[1],
            outputs: w.shape[0],
        }
    }

    pub fn sa(&self, i: usize) -> SaWeights {
        let p = sa_prefix(i);
        let norm = |n: usize| BatchNorm {
            weight: self.get(&format!("{p}.norms.{n}.module.weight")).to_vec(),
            bias: self.get(&format!("{p}.norms.{n}.module.bias")).to_vec(),
            running_mean: self
                .get(&format!("{p}.norms.{n}.module.running_mean"))
                .to_vec(),
            running_var: self
                .get(&format!("{p}.norms.{n}.module.running_var"))
                .to_vec(),
        };
        SaWeights {
            lins: [0, 1, 2].map(|l| self.linear(&format!("{p}.lins.{l}"))),
            norms: [norm(0), norm(1)],
        }
    }

    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        use safetensors::tensor::{Dtype, TensorView};
        let bytes: Vec<(&String, &Tensor, &[u8])> = self
            .tensors
            .iter()
            .map(|(n, t)| (n, t, bytemuck::cast_slice::<f32, u8>(&t.data)))
            .collect();
        let views: Vec<(String, TensorView)> = bytes
            .iter()
            .map(|(n, t, b)| {
                Ok((
                    (*n).clone(),
                    TensorView::new(Dtype::F32, t.shape.clone(), b)
                        .map_err(|e| fail(e.to_string()))?,
                ))
            })
            .collect::<Result<_>>()?;
        let meta = HashMap::from([
            (
                "config".to_string(),
                serde_json::to_string(&self.config).map_err(|e| fail(e.to_string()))?,
            ),
            ("format".into(), "avoid-everything/mpiformer/1".into()),
        ]);
        safetensors::serialize(views, Some(meta)).map_err(|e| fail(e.to_string()))
    }

    /// Strict load; `heads` overrides the head count when the file has no config.
    pub fn from_safetensors(bytes: &[u8], heads: Option<usize>) -> Result<Self> {
        let (found, meta) = read_tensors(bytes, PREFIX, "MπFormer weights")?;
        let mut config = match meta.get("config") {
            Some(text) => {
                serde_json::from_str(text).map_err(|e| fail(format!("metadata config: {e}")))?
            }
            None => infer_config(&found)?,
        };
        if let Some(h) = heads {
            config.n_heads = h;
        }
        let weights = MpiFormerWeights {
            config,
            tensors: found,
        };
        weights.validate()?;
        Ok(weights)
    }

    /// Every expected tensor present with its shape and length, and nothing else.
    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        check_dof_shapes(&self.config, &self.tensors)?;
        check_tensors(&expected(&self.config), &self.tensors, "MπFormer weights")
    }
}

/// The joint token's and the head's widths against the config's dof, with an
/// error naming both (before the generic shape check, which names one tensor).
fn check_dof_shapes(c: &MpiFormerConfig, t: &BTreeMap<String, Tensor>) -> Result<()> {
    for (name, axis) in [("feature_embedder.weight", 1), ("action_decoder.weight", 0)] {
        if let Some(w) = t.get(name).and_then(|w| w.shape.get(axis)) {
            if *w != c.dof {
                return Err(Error::shape(
                    format!("MπFormer weights' joints ({name})"),
                    format!("{} joints (config dof)", c.dof),
                    format!("{w} joints in the tensor"),
                ));
            }
        }
    }
    Ok(())
}

/// Every f32 tensor of a safetensors file (names without `prefix`; BatchNorm
/// `num_batches_tracked` counters dropped) and its metadata. `what` names the
/// file kind in errors.
pub fn read_tensors(
    bytes: &[u8],
    prefix: &str,
    what: &str,
) -> Result<(BTreeMap<String, Tensor>, HashMap<String, String>)> {
    let fail = |m: String| Error::Format {
        what: what.into(),
        message: m,
    };
    let (_, header) = crate::tensor_file::read_metadata(bytes).map_err(fail)?;
    let st = crate::tensor_file::deserialize(bytes).map_err(fail)?;
    let mut found: BTreeMap<String, Tensor> = BTreeMap::new();
    for name in st.names() {
        let short = name.strip_prefix(prefix).unwrap_or(name).to_string();
        if short.ends_with("num_batches_tracked") {
            continue;
        }
        let view = st.tensor(name).map_err(|e| fail(format!("{name}: {e}")))?;
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(fail(format!(
                "{name} has dtype {:?}; expected F32 (convert with tools/convert_checkpoint.py)",
                view.dtype()
            )));
        }
        let data: Vec<f32> = bytemuck::pod_collect_to_vec(view.data());
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(fail(format!(
                "{name} holds a non-finite value at element {i}"
            )));
        }
        found.insert(
            short,
            Tensor {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    Ok((found, header.metadata().clone().unwrap_or_default()))
}

/// Strictness: every tensor of `want` in `found` with its shape, and nothing else.
pub fn check_tensors(
    want: &[(String, Vec<usize>)],
    found: &BTreeMap<String, Tensor>,
    what: &str,
) -> Result<()> {
    let fail = |m: String| Error::Format {
        what: what.into(),
        message: m,
    };
    for (name, shape) in want {
        match found.get(name) {
            None => return Err(fail(format!("missing tensor {name} (shape {shape:?})"))),
            Some(t) if &t.shape != shape || t.data.len() != shape.iter().product::<usize>() => {
                return Err(fail(format!(
                    "tensor {name} has shape {:?}, expected {shape:?}",
                    t.shape
                )))
            }
            _ => {}
        }
    }
    if let Some(extra) = found.keys().find(|k| !want.iter().any(|(n, _)| n == *k)) {
        return Err(fail(format!("unexpected tensor {extra}")));
    }
    Ok(())
}

/// d_model, layers, FF width and the point-id shape from an official state dict.
fn infer_config(t: &BTreeMap<String, Tensor>) -> Result<MpiFormerConfig> {
    let shape = |n: &str| {
        t.get(n)
            .map(|x| x.shape.clone())
            .ok_or_else(|| fail(format!("missing tensor {n} (needed to infer the config)")))
    };
    let d = shape("token_type_embedding.weight")?[1];
    let ids = shape("point_cloud_embedder.point_id_embedding")?;
    let n_layers = (0..)
        .take_while(|l| t.contains_key(&format!("encoder.layers.{l}.norm_ff.weight")))
        .count();
    let ff = shape("encoder.layers.0.feed_forward.layer1.weight")?[0];
    // The joint token's width (a missing tensor is reported by the strict check).
    let dof = t
        .get("feature_embedder.weight")
        .and_then(|w| w.shape.get(1).copied())
        .unwrap_or(crate::robot::PANDA_DOF);
    Ok(MpiFormerConfig {
        dof,
        d_model: d,
        n_layers,
        ff_width: ff,
        robot_points: ids[1],
        feature_dim: ids[2],
        ..MpiFormerConfig::default()
    })
}
