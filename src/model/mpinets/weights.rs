//! MπNets weights under the official state-dict names (spec-models §3.3; the
//! LightningModule is the network itself, so no prefix), 1×1 conv weights as
//! [out, in, 1, 1]. Strict loading as MπFormer's; without a config in the
//! metadata every width comes from the shapes.

use std::collections::{BTreeMap, HashMap};

use rand::Rng;

use crate::error::{Error, Result};
use crate::model::mpinets::MpiNetsConfig;
use crate::model::sa::Linear;
use crate::model::weights::{check_tensors, read_tensors, Tensor};

const WHAT: &str = "MπNets weights";
/// A tensor only MπNets has: how a weights file says which model it holds.
pub const MARKER: &str = "point_cloud_encoder.SA_modules.0.mlps.0.0.weight";

fn fail(m: String) -> Error {
    Error::Format {
        what: WHAT.into(),
        message: m,
    }
}

fn conv_name(i: usize, l: usize) -> String {
    format!("point_cloud_encoder.SA_modules.{i}.mlps.0.{}", 2 * l)
}

/// The fc_layer's Linears (0, 3, 6) and GroupNorms (1, 4).
fn fc_name(l: usize) -> String {
    format!("point_cloud_encoder.fc_layer.{}", 3 * l)
}
fn gn_name(l: usize) -> String {
    format!("point_cloud_encoder.fc_layer.{}", 3 * l + 1)
}

/// Every tensor a model of `c` has, with its shape.
pub fn expected(c: &MpiNetsConfig) -> Vec<(String, Vec<usize>)> {
    let mut v = Vec::new();
    let mut pair = |name: String, w: Vec<usize>, b: usize| {
        v.push((format!("{name}.weight"), w));
        v.push((format!("{name}.bias"), vec![b]));
    };
    for (i, ch) in c.sa_channels.iter().enumerate() {
        for l in 0..3 {
            pair(conv_name(i, l), vec![ch[l + 1], ch[l], 1, 1], ch[l + 1]);
        }
    }
    for l in 0..3 {
        pair(fc_name(l), vec![c.fc[l + 1], c.fc[l]], c.fc[l + 1]);
    }
    for l in 0..2 {
        pair(gn_name(l), vec![c.fc[l + 1]], c.fc[l + 1]);
    }
    for (key, widths) in [
        ("feature_encoder", &c.joint_encoder),
        ("decoder", &c.decoder),
    ] {
        for l in 0..widths.len() - 1 {
            pair(
                format!("{key}.{}", 2 * l),
                vec![widths[l + 1], widths[l]],
                widths[l + 1],
            );
        }
    }
    v
}

#[derive(Clone, Debug, PartialEq)]
pub struct MpiNetsWeights {
    pub config: MpiNetsConfig,
    pub tensors: BTreeMap<String, Tensor>,
}

impl MpiNetsWeights {
    /// Random weights (PyTorch's default U(±1/√fan_in); GroupNorm near identity).
    pub fn random(config: MpiNetsConfig, rng: &mut impl Rng) -> Result<Self> {
        config.validate()?;
        let mut tensors = BTreeMap::new();
        let fan_in: HashMap<String, usize> = expected(&config)
            .into_iter()
            .filter(|(n, s)| n.ends_with(".weight") && s.len() >= 2)
            .map(|(n, s)| (n.trim_end_matches(".weight").to_string(), s[1]))
            .collect();
        for (name, shape) in expected(&config) {
            let n: usize = shape.iter().product();
            let base = name.rsplit_once('.').map_or(name.as_str(), |(b, _)| b);
            let data: Vec<f32> = match fan_in.get(base) {
                Some(&f) => {
                    let b = 1.0 / (f as f32).sqrt();
                    (0..n).map(|_| rng.random_range(-b..b)).collect()
                }
                // GroupNorm affine.
                None if name.ends_with(".weight") => {
                    (0..n).map(|_| rng.random_range(0.7..1.3)).collect()
                }
                None => (0..n).map(|_| rng.random_range(-0.1..0.1)).collect(),
            };
            tensors.insert(name, Tensor { shape, data });
        }
        Ok(MpiNetsWeights { config, tensors })
    }

    pub fn get(&self, name: &str) -> &[f32] {
        &self
            .tensors
            .get(name)
            .unwrap_or_else(|| panic!("weights were validated but lack {name}"))
            .data
    }

    fn linear_named(&self, name: &str) -> Linear {
        let w = &self.tensors[&format!("{name}.weight")];
        Linear {
            weight: w.data.clone(),
            bias: self.get(&format!("{name}.bias")).to_vec(),
            inputs: w.shape[1],
            outputs: w.shape[0],
        }
    }

    /// Conv `l` (0–2) of SA module `i` (0–2) as a Linear [out, in].
    pub fn conv(&self, i: usize, l: usize) -> Linear {
        self.linear_named(&conv_name(i, l))
    }
    /// fc_layer Linear `l` (0–2).
    pub fn fc(&self, l: usize) -> Linear {
        self.linear_named(&fc_name(l))
    }
    /// fc_layer GroupNorm `l` (0–1): (γ, β).
    pub fn group_norm(&self, l: usize) -> (&[f32], &[f32]) {
        let n = gn_name(l);
        (
            self.get(&format!("{n}.weight")),
            self.get(&format!("{n}.bias")),
        )
    }
    /// Linear `l` of `feature_encoder` or `decoder`.
    pub fn mlp(&self, key: &str, l: usize) -> Linear {
        self.linear_named(&format!("{key}.{}", 2 * l))
    }

    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        use safetensors::tensor::{Dtype, TensorView};
        let views: Vec<(String, TensorView)> = self
            .tensors
            .iter()
            .map(|(n, t)| {
                Ok((
                    n.clone(),
                    TensorView::new(Dtype::F32, t.shape.clone(), bytemuck::cast_slice(&t.data))
                        .map_err(|e| fail(e.to_string()))?,
                ))
            })
            .collect::<Result<_>>()?;
        let meta = HashMap::from([
            (
                "config".to_string(),
                serde_json::to_string(&self.config).map_err(|e| fail(e.to_string()))?,
            ),
            ("format".into(), "avoid-everything/mpinets/1".into()),
        ]);
        safetensors::serialize(views, Some(meta)).map_err(|e| fail(e.to_string()))
    }

    /// Strict load (config from the metadata, else from the shapes).
    pub fn from_safetensors(bytes: &[u8]) -> Result<Self> {
        let (found, meta) = read_tensors(bytes, "", WHAT)?;
        let config = match meta.get("config") {
            Some(text) => {
                serde_json::from_str(text).map_err(|e| fail(format!("metadata config: {e}")))?
            }
            None => infer_config(&found)?,
        };
        let w = MpiNetsWeights {
            config,
            tensors: found,
        };
        w.validate()?;
        Ok(w)
    }

    pub fn validate(&self) -> Result<()> {
        self.config.validate()?;
        check_tensors(&expected(&self.config), &self.tensors, WHAT)
    }
}

/// Every width from an official state dict; points, centres and radii the paper's.
fn infer_config(t: &BTreeMap<String, Tensor>) -> Result<MpiNetsConfig> {
    let shape = |n: String| {
        t.get(&n)
            .map(|x| x.shape.clone())
            .ok_or_else(|| fail(format!("missing tensor {n} (needed to infer the config)")))
    };
    let mut sa = [[0usize; 4]; 3];
    for (i, ch) in sa.iter_mut().enumerate() {
        ch[0] = shape(format!("{}.weight", conv_name(i, 0)))?[1];
        for l in 0..3 {
            ch[l + 1] = shape(format!("{}.weight", conv_name(i, l)))?[0];
        }
    }
    let mut fc = [0usize; 4];
    fc[0] = shape(format!("{}.weight", fc_name(0)))?[1];
    for l in 0..3 {
        fc[l + 1] = shape(format!("{}.weight", fc_name(l)))?[0];
    }
    let widths = |key: &str| -> Result<Vec<usize>> {
        let layers = (0..)
            .take_while(|l| t.contains_key(&format!("{key}.{}.weight", 2 * l)))
            .count();
        if layers == 0 {
            return Err(fail(format!("missing tensor {key}.0.weight")));
        }
        let mut w = vec![shape(format!("{key}.0.weight"))?[1]];
        for l in 0..layers {
            w.push(shape(format!("{key}.{}.weight", 2 * l))?[0]);
        }
        Ok(w)
    };
    Ok(MpiNetsConfig {
        sa_channels: sa,
        fc,
        joint_encoder: widths("feature_encoder")?,
        decoder: widths("decoder")?,
        ..MpiNetsConfig::default()
    })
}
