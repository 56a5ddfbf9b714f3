//! Training on the GPU, written out by hand from the ops' forwards and
//! backwards (`ops/`, each with its twin): the loss and its gradient, AdamW, GPU batches with fresh obstacle points, the
//! assembled training models (`encoder`, `sa`, `mpiformer`, `mpinets`:
//! gradients checked against PyTorch autograd) behind one `model` trait,
//! one step (`step`), validation rollouts (`validate`), `avoid train`
//! (`run`; settings from flags and TOML in `config`), and the fine-tuning
//! that builds on them: ROPE (`rope`) and DAgger (`dagger`).

pub mod adamw;
pub mod batch;
pub mod config;
pub mod dagger;
pub mod encoder;
pub mod finetune;
pub mod loss;
pub mod model;
pub mod mpiformer;
pub mod mpinets;
pub mod rope;
pub mod run;
pub mod sa;
pub mod step;
pub mod surface;
pub mod validate;

use crate::error::{Error, Result};
use crate::gpu::{Gpu, GpuTensor};

/// A stage's input (or input-gradient) tensor in a stack: `given` read or
/// written in place when there is one (the neighbouring stage's, which must
/// hold `len` floats), else a zeroed tensor of the stage's own.
pub(crate) fn given_or_zeros(
    gpu: &Gpu,
    what: &str,
    label: &str,
    given: Option<&GpuTensor<f32>>,
    len: usize,
) -> Result<GpuTensor<f32>> {
    match given {
        None => Ok(gpu.zeros::<f32>(label, &[len])),
        Some(t) if t.len() == len => Ok(t.clone_handle()),
        Some(t) => Err(Error::shape(
            what,
            format!("{label}: {len} floats"),
            t.len().to_string(),
        )),
    }
}
