//! Environment generators (spec-world §4): the Avoid Everything cubby and
//! tabletop, each producing obstacles and a start/target pair whose candidates
//! pass the official checks with the 5 mm buffer.

pub mod candidates;
pub mod cubby;
pub mod tabletop;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::robot::Robot;
use crate::scene::problem::Problem;

/// The environment kinds live with the problems they tag (`scene::kind`).
pub use crate::scene::kind::EnvKind;

/// Effort settings; the defaults are the official ones.
#[derive(Clone, Copy, Debug)]
pub struct EnvOptions {
    /// Collision-free IK retries per candidate pose (official: 1000).
    pub ik_retries: usize,
    /// Pose samples per candidate (official: 100).
    pub pose_samples: usize,
    /// Whole environments tried before giving up on one problem.
    pub max_environments: usize,
}

impl Default for EnvOptions {
    fn default() -> Self {
        EnvOptions {
            ik_retries: 1000,
            pose_samples: 100,
            max_environments: 50,
        }
    }
}

/// The RNG of problem `index` of a set made with `seed`: each problem is
/// reproducible on its own.
pub fn problem_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// Generates problem `index` of the set made with `seed`.
pub fn generate(
    robot: &Robot,
    kind: EnvKind,
    seed: u64,
    index: u64,
    opts: &EnvOptions,
) -> Result<Problem> {
    let mut rng = problem_rng(seed, index);
    for _ in 0..opts.max_environments {
        let found = match kind {
            EnvKind::Cubby => cubby::generate(robot, &mut rng, opts)?,
            EnvKind::Tabletop => tabletop::generate(robot, &mut rng, opts)?,
        };
        if let Some(mut p) = found {
            p.env = Some(kind);
            p.seed = Some(seed);
            p.index = Some(index);
            return Ok(p);
        }
    }
    Err(Error::invalid(
        "environment generation",
        format!(
            "no valid {kind} problem in {} environments (seed {seed}, index {index})",
            opts.max_environments
        ),
    ))
}

/// Problems 0..count of the set made with `seed`, in parallel; `progress` is
/// called once per finished problem.
pub fn generate_set(
    robot: &Robot,
    kind: EnvKind,
    seed: u64,
    count: usize,
    opts: &EnvOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<Problem>> {
    use rayon::prelude::*;
    (0..count as u64)
        .into_par_iter()
        .map(|i| {
            let p = generate(robot, kind, seed, i, opts);
            progress();
            p
        })
        .collect()
}
