//! Models: MπFormer's point operations (FPS, ball query) so far; the set
//! abstraction, transformer, weights and configs come next (issue 4).

pub mod ball_query;
pub mod fps;
pub mod sa;
