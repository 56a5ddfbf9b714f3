//! Batched closed-loop rollouts on the GPU: the paper's evaluation rollout and
//! ROPE's `rollout_until_collisions` (`engine`), their per-step kernels
//! (`kernels`), ROPE's correction of colliding states (`correct`), and the
//! offline collection of corrected examples (`collect`).

pub mod collect;
pub mod correct;
pub mod engine;
pub mod kernels;
pub mod rope_round;

pub use engine::{Outcome, Rollout, RolloutMode, RolloutProblem, RolloutRun};
