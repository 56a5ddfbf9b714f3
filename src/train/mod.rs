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
