//! The paper's evaluation (`avoid eval`): roll out every problem on the GPU
//! in batches, judge each (`metrics`), and report (`report`). Problems come
//! from our problem sets or the official HDF5 layout (`official`).

pub mod metrics;
pub mod official;
pub mod report;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::net::PolicyNet;
use crate::perception::camera::{CameraJitter, DepthCamera, Intrinsics};
use crate::perception::depth::{downsample, DepthRig, View};
use crate::robot::Robot;
use crate::rollout::{Outcome, Rollout, RolloutMode, RolloutProblem};
use crate::scene::env::{problem_rng, EnvKind};
use crate::scene::Problem;

pub use metrics::{ProblemResult, Summary};

/// How the policy sees each scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Observe {
    /// Obstacle points sampled uniformly on the primitives' surfaces (the
    /// paper's Tables 1 and 3), reproducibly from `seed` and the problem index.
    FullyObserved { seed: u64 },
    /// What one depth camera sees (the paper's Table 2): the environment's
    /// camera (cubby's when the problem does not say) randomised with
    /// `jitter`, the robot at the start configuration masked out of the image,
    /// the scene points cropped to the workspace and downsampled uniformly
    /// without replacement; reproducible from `seed` and the problem index.
    Depth { seed: u64, jitter: CameraJitter },
}

/// The workspace the depth points are cropped to (MπFormer's pc_bounds).
pub const DEPTH_BOUNDS: [[f32; 3]; 2] = [[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]];

/// Makes the obstacle points of batches of problems (a depth rig for `Depth`).
pub struct Observer {
    pub how: Observe,
    rig: Option<DepthRig>,
}

impl Observer {
    pub fn new(
        gpu: &Gpu,
        how: Observe,
        robot: &Robot,
        batch: usize,
        max_prims: usize,
    ) -> Result<Self> {
        let rig = match how {
            Observe::FullyObserved { .. } => None,
            Observe::Depth { .. } => Some(DepthRig::new(
                gpu,
                robot,
                batch,
                max_prims,
                Intrinsics::default(),
                DEPTH_BOUNDS,
            )?),
        };
        Ok(Observer { how, rig })
    }

    /// `n` obstacle points for each of `problems`, problem i having index `first + i`.
    pub fn points(
        &mut self,
        gpu: &Gpu,
        problems: &[Problem],
        first: usize,
        n: usize,
    ) -> Result<Vec<Vec<[f32; 3]>>> {
        match (self.how, self.rig.as_mut()) {
            (Observe::Depth { seed, jitter }, Some(rig)) => {
                let mut rngs: Vec<_> = (0..problems.len())
                    .map(|i| problem_rng(seed, (first + i) as u64))
                    .collect();
                let cameras: Vec<DepthCamera> = problems
                    .iter()
                    .zip(&mut rngs)
                    .map(|(p, rng)| {
                        DepthCamera::for_env(p.env.unwrap_or(EnvKind::Cubby), jitter, rng)
                    })
                    .collect();
                let mut out = Vec::with_capacity(problems.len());
                for (c, chunk) in problems.chunks(rig.batch).enumerate() {
                    let views: Vec<View> = chunk
                        .iter()
                        .enumerate()
                        .map(|(i, p)| View {
                            camera: cameras[c * rig.batch + i].pose,
                            obstacles: &p.obstacles,
                            q: Some(&p.start),
                        })
                        .collect();
                    for (i, frame) in rig.render(gpu, &views)?.into_iter().enumerate() {
                        let k = c * rig.batch + i;
                        out.push(downsample(&frame.points, n, &mut rngs[k]).map_err(|e| {
                            Error::invalid(
                                format!("problem {} depth view", first + k),
                                e.to_string(),
                            )
                        })?);
                    }
                }
                Ok(out)
            }
            (how, _) => problems
                .iter()
                .enumerate()
                .map(|(i, p)| observe(how, p, first + i, n))
                .collect(),
        }
    }
}

/// The obstacle points of problem `index` as the policy sees them.
pub fn observe(
    observe: Observe,
    problem: &Problem,
    index: usize,
    n: usize,
) -> Result<Vec<[f32; 3]>> {
    match observe {
        Observe::FullyObserved { seed } => {
            let mut rng = problem_rng(seed, index as u64);
            problem.obstacles.surface_points(n, &mut rng)
        }
        Observe::Depth { .. } => Err(Error::invalid(
            "observation",
            "depth views are rendered in batches: use eval::Observer",
        )),
    }
}

/// Problems from `path`: our problems.json, or an .hdf5 / .h5 file in the
/// official layout.
pub fn load_problems(path: &std::path::Path, robot: &Robot) -> Result<Vec<Problem>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext.eq_ignore_ascii_case("hdf5") || ext.eq_ignore_ascii_case("h5") {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        official::problems(&bytes, robot)
    } else {
        Ok(crate::scene::ProblemSet::load(path, robot.dof())?.problems)
    }
}

/// The robot a model sees: the robot's own 2048-point set, or every k-th of
/// it for a model trained on fewer robot points (2048 = k · robot_points).
pub fn robot_for(robot: &Robot, robot_points: usize) -> Result<Robot> {
    let n = robot.points.robot.len();
    let rp = robot_points;
    if rp == n {
        return Ok(robot.clone());
    }
    if rp == 0 || !n.is_multiple_of(rp) {
        return Err(Error::invalid(
            "model robot points",
            format!("the model expects {rp} robot points; the robot's set has {n}, not a multiple"),
        ));
    }
    let mut r = robot.clone();
    r.points.robot = robot.points.robot.every(n / rp);
    Ok(r)
}

/// The most primitives any problem's scene has (sizes the GPU scene buffer).
pub fn max_primitives(problems: &[Problem]) -> usize {
    problems
        .iter()
        .map(|p| p.obstacles.primitives().len())
        .max()
        .unwrap_or(1)
        .max(1)
}

/// The same over scenes.
pub fn max_primitives_of(scenes: &[crate::scene::Obstacles]) -> usize {
    scenes
        .iter()
        .map(|o| o.primitives().len())
        .max()
        .unwrap_or(1)
        .max(1)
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
