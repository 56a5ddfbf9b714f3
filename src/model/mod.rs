//! Models. MπFormer's building blocks so far: FPS, ball query, the
//! set-abstraction layer, embeddings and token assembly, LayerNorm and
//! attention (the full forward, weights and configs come next, issue 4).

pub mod ball_query;
pub mod config;
pub mod fps;
pub mod infer;
pub mod mpiformer;
pub mod sa;
pub mod sampling;
pub mod tokens;
pub mod transformer;
pub mod weights;
