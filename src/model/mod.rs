//! Models: MπFormer (its building blocks — sampling, set abstraction,
//! embeddings and tokens, LayerNorm and attention — the forward, weights and
//! configs) and the `PolicyNet` seam the rollouts drive.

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
pub mod tokens;
pub mod transformer;
pub mod weights;
