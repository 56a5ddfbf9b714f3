//! The networks' op families, each with its forward, its backward (where
//! training differentiates it), their host versions and their CPU twins side
//! by side, and the WGSL preludes the pair shares. Models (`model/`) and their
//! training versions (`train/`) are assembled from these; `gpu/` knows
//! nothing of networks.

pub mod activation;
pub mod attention;
pub mod batchnorm;
pub mod dropout;
pub mod groupnorm;
mod host_util;
pub mod layernorm;
pub mod linear;
pub mod sa;
pub mod tokens;
