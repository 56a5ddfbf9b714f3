//! Validation rollouts during training: the current weights (inference form:
//! BatchNorm running statistics, no dropout) rolled out on a fixed problem
//! set with the evaluation metrics of `eval` (SR, SCR, RSR, errors).

use std::path::Path;

use crate::error::{Error, Result};
use crate::eval::{self, metrics::Summary};
use crate::gpu::Gpu;
use crate::model::any::{ModelWeights, NetWeights};
use crate::observe::Observe;
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::Problem;

pub struct Validation {
    pub problems: Vec<Problem>,
    /// Rollout batch (at most the number of problems).
    pub batch: usize,
    /// Seeds the fully observed obstacle points.
    pub seed: u64,
}

impl Validation {
    /// The first `max` problems of `path` (problems.json or the official
    /// HDF5 layout, as `avoid eval` reads).
    pub fn load(path: &Path, robot: &Robot, max: usize, batch: usize, seed: u64) -> Result<Self> {
        let mut problems = eval::load_problems(path, robot)?;
        problems.truncate(max);
        if problems.is_empty() {
            return Err(Error::invalid(
                "validation problems",
                format!("{} holds no problems (or the count is 0)", path.display()),
            ));
        }
        let batch = batch.clamp(1, problems.len());
        Ok(Validation {
            problems,
            batch,
            seed,
        })
    }

    /// Rolls the weights out on every problem (70 steps) and summarises.
    pub fn run(&self, gpu: &Gpu, weights: &ModelWeights, robot: &Robot) -> Result<Summary> {
        let model_robot = crate::observe::robot_for(robot, weights.robot_points())?;
        let net = weights.build(gpu, self.batch)?;
        let mut rollout = Rollout::new(
            gpu,
            net,
            &model_robot,
            RolloutMode::EVALUATION,
            crate::scene::max_primitives(&self.problems),
        )?;
        let how = Observe::FullyObserved { seed: self.seed };
        let e = eval::evaluate(
            gpu,
            &mut rollout,
            &model_robot,
            &self.problems,
            how,
            &mut |_, _| {},
        )?;
        Ok(e.summary())
    }
}
