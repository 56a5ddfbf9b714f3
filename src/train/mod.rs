//! Training on the GPU, written out by hand: per-layer backward kernels
//! (`backward/`, each with an f64 twin), the loss and its gradient, training
//! BatchNorm and dropout, AdamW, GPU batches with fresh obstacle points, the
//! assembled training models (`encoder`, `sa`, `mpiformer`, `mpinets`:
//! gradients checked against PyTorch autograd) behind one `model` trait,
//! one step (`step`), validation rollouts (`validate`), `avoid train`
//! (`run`; settings from flags and TOML in `config`), and the fine-tuning
//! that builds on them: ROPE (`rope`) and DAgger (`dagger`).

pub mod adamw;
pub mod backward;
pub mod batch;
pub mod batchnorm;
pub mod config;
pub mod dagger;
pub mod dropout;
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
