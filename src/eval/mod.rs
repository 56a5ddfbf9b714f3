//! The paper's evaluation (`avoid eval`): roll out every problem on the GPU
//! in batches, judge each (`metrics`), and report (`report`). Problems come
//! from our problem sets or the official HDF5 layout (`official`).

pub mod metrics;
pub mod report;
pub mod run;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::net::PolicyNet;
use crate::observe::{Observe, Observer};
use crate::robot::Robot;
use crate::rollout::{Outcome, Rollout, RolloutMode, RolloutProblem};
use crate::scene::{max_primitives, Problem};

pub use metrics::{ProblemResult, Summary};

/// Problems from `path`: our problems.json, or an .hdf5 / .h5 file in the
/// official layout.
pub fn load_problems(path: &std::path::Path, robot: &Robot) -> Result<Vec<Problem>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext.eq_ignore_ascii_case("hdf5") || ext.eq_ignore_ascii_case("h5") {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        crate::data::official::problems(&bytes, robot)
    } else {
        Ok(crate::scene::ProblemSet::load(path, robot.dof())?.problems)
    }
}

/// Every problem rolled out and judged.
pub struct Evaluation {
    pub results: Vec<ProblemResult>,
    pub outcomes: Vec<Outcome>,
    /// Batched policy steps run, and their wall time.
    pub policy_steps: usize,
    pub seconds: f64,
    pub batch: usize,
}

impl Evaluation {
    pub fn summary(&self) -> Summary {
        Summary::of(&self.results)
    }
    /// Wall time per batched policy step (ms).
    pub fn ms_per_step(&self) -> f64 {
        1e3 * self.seconds / self.policy_steps.max(1) as f64
    }
    /// Problem-steps per second (batch × steps / time).
    pub fn problem_steps_per_second(&self) -> f64 {
        (self.policy_steps * self.batch) as f64 / self.seconds.max(1e-12)
    }
}

/// Rolls out `problems` in batches of the engine's size (evaluation mode);
/// `progress(done, total)` after each batched step, counting batched steps.
pub fn evaluate<N: PolicyNet>(
    gpu: &Gpu,
    rollout: &mut Rollout<N>,
    robot: &Robot,
    problems: &[Problem],
    how: Observe,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Evaluation> {
    if !matches!(rollout.mode(), RolloutMode::Evaluation { .. }) {
        return Err(Error::invalid(
            "evaluation",
            "needs an evaluation-mode rollout",
        ));
    }
    if problems.is_empty() {
        return Err(Error::invalid("evaluation", "no problems"));
    }
    let n_obstacles = rollout.net.layout().obstacles;
    let batch = rollout.batch();
    let (mut results, mut outcomes) = (Vec::new(), Vec::new());
    let (mut policy_steps, mut seconds) = (0, 0.0);
    let steps = match rollout.mode() {
        RolloutMode::Evaluation { steps } => steps,
        RolloutMode::Rope { max_steps, .. } => max_steps,
    };
    let total = problems.len().div_ceil(batch) * steps;
    let mut observer = Observer::new(gpu, how, robot, batch, max_primitives(problems))?;
    for (c, chunk) in problems.chunks(batch).enumerate() {
        let first = c * batch;
        let points = observer.points(gpu, chunk, first, n_obstacles)?;
        let targets: Vec<_> = chunk.iter().map(|p| p.target.matrix()).collect();
        let batch_problems: Vec<RolloutProblem> = chunk
            .iter()
            .enumerate()
            .map(|(i, p)| RolloutProblem {
                start: &p.start,
                target: targets[i],
                obstacles: &p.obstacles,
                obstacle_points: &points[i],
                skip: false,
            })
            .collect();
        let run = rollout.run(gpu, &batch_problems, &mut |s| {
            progress(c * steps + s, total)
        })?;
        policy_steps += run.steps;
        seconds += run.seconds;
        for (i, o) in run.outcomes.into_iter().enumerate() {
            results.push(metrics::judge(robot, first + i, targets[i], &o)?);
            outcomes.push(o);
        }
    }
    Ok(Evaluation {
        results,
        outcomes,
        policy_steps,
        seconds,
        batch,
    })
}
