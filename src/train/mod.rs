//! Training on the GPU, written out by hand: per-layer backward kernels
//! (`backward/`, each with an f64 twin), the loss and its gradient, training
//! BatchNorm and dropout, AdamW, GPU batches with fresh obstacle points, the
//! assembled training model (`encoder`, `sa`, `mpiformer`: gradients checked
//! against PyTorch autograd), one step (`step`), validation rollouts
//! (`validate`) and `avoid train` (`run`; its settings from flags and TOML
//! in `config`). Not yet: MπNets training.

pub mod adamw;
pub mod backward;
pub mod batch;
pub mod batchnorm;
pub mod config;
pub mod dropout;
pub mod encoder;
pub mod loss;
pub mod model;
pub mod mpiformer;
pub mod mpinets;
pub mod run;
pub mod sa;
pub mod step;
pub mod surface;
pub mod validate;
