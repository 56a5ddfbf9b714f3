//! Backward twins of the forward layers, written out by hand (no autodiff):
//! each takes the forward's saved inputs and the gradient of its output and
//! writes the gradients of its inputs and parameters, with a CPU twin.

pub mod activation;
pub mod attention;
pub mod edges;
pub mod groupnorm;
mod host_util;
pub mod layernorm;
pub mod linear;
pub mod pool;
pub mod tokens;
