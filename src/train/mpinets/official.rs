//! MπNets' training model ↔ the official tensors: each official weight is
//! held as one or more [in, out] column blocks (the `Registry` repacks and
//! registers them with their gradients, in the optimiser's order), and
//! `export` / `weights` assemble the official names and layouts back.

use std::collections::BTreeMap;

use super::{MpiNetsTrain, Which};
use crate::error::Result;
use crate::gpu::{Gpu, GpuTensor};
use crate::model::mpinets::MpiNetsWeights;
use crate::model::weights::Tensor;

/// Where an official weight's columns come from: parameter `param` ([in,
/// out]) fills input columns `first..first + inputs`.
pub(super) struct Block {
    param: usize,
    first: usize,
    inputs: usize,
}

/// One official tensor and how it is assembled from our parameters.
pub(super) enum Official {
    /// A Linear / conv weight [out, in(, 1, 1)] from column blocks.
    Weight {
        name: String,
        shape: Vec<usize>,
        blocks: Vec<Block>,
    },
    /// A vector held as is (biases, GroupNorm affine).
    Plain { name: String, param: usize },
}

/// Registers parameters and their gradients.
pub(super) struct Registry<'g> {
    pub gpu: &'g Gpu,
    pub params: Vec<GpuTensor<f32>>,
    pub grads: Vec<GpuTensor<f32>>,
    pub official: Vec<Official>,
}

impl Registry<'_> {
    fn add(&mut self, label: &str, values: &[f32]) -> Result<usize> {
        self.params
            .push(self.gpu.tensor(label, &[values.len()], values)?);
        self.grads.push(
            self.gpu
                .zeros::<f32>(&format!("d {label}"), &[values.len()]),
        );
        Ok(self.params.len() - 1)
    }

    /// A Linear's Wᵀ [in, out] split into column blocks of the official
    /// weight (`splits` are the blocks' widths), and its bias.
    pub fn linear(
        &mut self,
        name: &str,
        w: &MpiNetsWeights,
        splits: &[usize],
        conv: bool,
    ) -> Result<(Vec<usize>, usize)> {
        let t = &w.tensors[&format!("{name}.weight")];
        let (out, inp) = (t.shape[0], t.shape[1]);
        let mut blocks = Vec::new();
        let mut ids = Vec::new();
        let mut first = 0;
        for &width in splits {
            let part: Vec<f32> = (first..first + width)
                .flat_map(|i| (0..out).map(move |o| (i, o)))
                .map(|(i, o)| t.data[o * inp + i])
                .collect();
            let id = self.add(&format!("{name} [{first}..]"), &part)?;
            blocks.push(Block {
                param: id,
                first,
                inputs: width,
            });
            ids.push(id);
            first += width;
        }
        debug_assert_eq!(first, inp);
        let shape = if conv {
            vec![out, inp, 1, 1]
        } else {
            vec![out, inp]
        };
        self.official.push(Official::Weight {
            name: format!("{name}.weight"),
            shape,
            blocks,
        });
        let b = self.plain(&format!("{name}.bias"), w)?;
        Ok((ids, b))
    }

    pub fn plain(&mut self, name: &str, w: &MpiNetsWeights) -> Result<usize> {
        let id = self.add(name, w.get(name))?;
        self.official.push(Official::Plain {
            name: name.to_string(),
            param: id,
        });
        Ok(id)
    }
}

impl Registry<'_> {
    /// Parameter `id` (a handle to the registered tensor).
    pub fn param(&self, id: usize) -> GpuTensor<f32> {
        self.params[id].clone_handle()
    }

    /// Parameter `id`'s gradient.
    pub fn grad(&self, id: usize) -> GpuTensor<f32> {
        self.grads[id].clone_handle()
    }
}

impl MpiNetsTrain {
    /// Every parameter (or its gradient) under its official name and layout.
    pub fn export(&self, gpu: &Gpu, which: Which) -> Result<BTreeMap<String, Tensor>> {
        let read = |id: usize| {
            gpu.read(if which == Which::Params {
                &self.params[id]
            } else {
                &self.grads[id]
            })
        };
        let mut out = BTreeMap::new();
        for o in &self.official {
            match o {
                Official::Weight {
                    name,
                    shape,
                    blocks,
                } => {
                    let (rows, cols) = (shape[0], shape[1]);
                    let mut data = vec![0.0f32; rows * cols];
                    for b in blocks {
                        let v = read(b.param)?;
                        for i in 0..b.inputs {
                            for r in 0..rows {
                                data[r * cols + b.first + i] = v[i * rows + r];
                            }
                        }
                    }
                    out.insert(
                        name.clone(),
                        Tensor {
                            shape: shape.clone(),
                            data,
                        },
                    );
                }
                Official::Plain { name, param } => {
                    let data = read(*param)?;
                    out.insert(
                        name.clone(),
                        Tensor {
                            shape: vec![data.len()],
                            data,
                        },
                    );
                }
            }
        }
        Ok(out)
    }

    /// The current weights (loadable by `avoid eval`).
    pub fn weights(&self, gpu: &Gpu) -> Result<MpiNetsWeights> {
        let w = MpiNetsWeights {
            config: self.config.clone(),
            tensors: self.export(gpu, Which::Params)?,
        };
        w.validate()?;
        Ok(w)
    }
}
