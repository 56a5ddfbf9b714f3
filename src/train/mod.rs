//! Training (issue 7, in progress): the losses with their gradients and the
//! optimiser, on the GPU, each with an f64 CPU twin. The model's backward
//! pass and the training loop are still to come.

pub mod adamw;
pub mod backward;
pub mod batch;
pub mod batchnorm;
pub mod dropout;
pub mod encoder;
pub mod loss;
pub mod mpiformer;
pub mod run;
pub mod sa;
pub mod step;
pub mod surface;
