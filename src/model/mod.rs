//! Models: MπFormer (its building blocks — sampling and the set-abstraction
//! layer, assembled from `ops/` with the embeddings, LayerNorm and attention
//! — the forward, weights and configs), MπNets (`mpinets`, on the same sampling and SA kernels), the
//! `PolicyNet` seam the policy and the rollouts drive, and `any` for either
//! model's weights.

pub mod any;
pub mod ball_query;
pub mod config;
pub mod fps;
pub mod infer;
pub mod mpiformer;
pub mod mpinets;
pub mod net;
pub mod sa;
pub mod sampling;
pub mod weights;
