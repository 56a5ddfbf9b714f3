//! How a policy sees a scene: the obstacle points of each problem, fully
//! observed (sampled on the primitives' surfaces) or through a depth camera,
//! reproducibly from a seed and the problem's index; and the robot as a
//! model sees it (its point set thinned to the model's count). Evaluation,
//! rollouts, ROPE, DAgger, validation and the benches all observe through
//! this module, which sits below the policy and the rollouts.

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::perception::camera::{CameraJitter, DepthCamera, Intrinsics};
use crate::perception::depth::{downsample, DepthRig, View, DEPTH_BOUNDS};
use crate::robot::Robot;
use crate::scene::env::{problem_rng, EnvKind};
use crate::scene::Problem;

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
        Observe::FullyObserved { seed } => fully_observed(&problem.obstacles, seed, index, n),
        Observe::Depth { .. } => Err(Error::invalid(
            "observation",
            "depth views are rendered in batches: use observe::Observer",
        )),
    }
}

/// `n` points sampled uniformly on the surfaces of `obstacles`, drawn from
/// (`seed`, `index`): the obstacle points of every fully observed scene
/// (evaluation, ROPE, DAgger, validation) come from here.
pub fn fully_observed(
    obstacles: &crate::scene::Obstacles,
    seed: u64,
    index: usize,
    n: usize,
) -> Result<Vec<[f32; 3]>> {
    obstacles.surface_points(n, &mut problem_rng(seed, index as u64))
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
