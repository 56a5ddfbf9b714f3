//! Training batches built on the GPU (spec-models §5.2–5.4): state samples
//! (problem, t) drawn uniformly over all valid states of an expert set in
//! shuffled epochs; per sample the input q_t + N(0, 0.015²) per joint
//! (clamped to the Real limits, normalised), the supervision q_{t+1}
//! (edge-padded, normalised), the target from the trajectory's last state,
//! and the 6272-point cloud: 2048 robot points at the noisy q (FK on the
//! GPU), 4096 fresh obstacle surface points, 128 gripper points at the
//! target — the clouds never leave the GPU.

use glam::DMat4;
use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::robot::kinematics::{pose_rows, FkStep, GpuPointSet, GpuRobot};
use crate::robot::Robot;
use crate::scene::collision::GpuScenes;
use crate::scene::Obstacles;
use crate::train::surface::SurfacePoints;

/// The released input noise (rad).
pub const INPUT_NOISE_RAD: f64 = 0.015;

/// Every valid state (problem, t) of a set, visited in shuffled epochs.
pub struct StateSampler {
    seed: u64,
    states: Vec<(usize, usize)>,
    order: Vec<usize>,
    at: usize,
    pub epoch: u64,
    rng: rand_chacha::ChaCha8Rng,
}

impl StateSampler {
    pub fn new(set: &ExpertSet, seed: u64) -> Result<Self> {
        let states: Vec<(usize, usize)> = set
            .trajectories
            .iter()
            .enumerate()
            .flat_map(|(p, t)| (0..t.len()).map(move |k| (p, k)))
            .collect();
        if states.is_empty() {
            return Err(Error::invalid(
                "training data",
                "the expert set holds no states",
            ));
        }
        let mut s = StateSampler {
            seed,
            order: (0..states.len()).collect(),
            states,
            at: 0,
            epoch: 0,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        };
        s.order.shuffle(&mut s.rng);
        Ok(s)
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Where the sampler is: its epoch order, position, epoch count and RNG
    /// position, so a resumed run draws the same batches.
    pub fn state(&self) -> SamplerState {
        SamplerState {
            seed: self.seed,
            order: self.order.iter().map(|&i| i as u32).collect(),
            at: self.at as u64,
            epoch: self.epoch,
            word_pos: self.rng.get_word_pos(),
        }
    }

    /// Continues from `state` (of a sampler over the same set).
    pub fn restore(&mut self, state: &SamplerState) -> Result<()> {
        let n = self.states.len();
        let mut seen = vec![false; n];
        let valid = state.order.len() == n
            && state.at as usize <= n
            && state
                .order
                .iter()
                .all(|&i| (i as usize) < n && !std::mem::replace(&mut seen[i as usize], true));
        if !valid {
            return Err(Error::invalid(
                "sampler state",
                format!(
                    "not an order of this set's {n} states (holds {}, at {})",
                    state.order.len(),
                    state.at
                ),
            ));
        }
        self.order = state.order.iter().map(|&i| i as usize).collect();
        self.at = state.at as usize;
        self.epoch = state.epoch;
        self.seed = state.seed;
        self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(state.seed);
        self.rng.set_word_pos(state.word_pos);
        Ok(())
    }

    /// The next `n` states, reshuffling at each epoch's end.
    pub fn next(&mut self, n: usize) -> Vec<(usize, usize)> {
        (0..n)
            .map(|_| {
                if self.at == self.order.len() {
                    self.order.shuffle(&mut self.rng);
                    self.at = 0;
                    self.epoch += 1;
                }
                self.at += 1;
                self.states[self.order[self.at - 1]]
            })
            .collect()
    }
}

/// A sampler's position (see `StateSampler::state`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SamplerState {
    pub seed: u64,
    pub order: Vec<u32>,
    pub at: u64,
    pub epoch: u64,
    pub word_pos: u128,
}

/// One sample's joint inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleInputs {
    /// q_t + noise, clamped, normalised.
    pub q: Vec<f64>,
    /// q_{t+1} (the last state at the end), normalised.
    pub supervision: Vec<f64>,
    /// `right_gripper` at the trajectory's last state.
    pub target: DMat4,
    /// The noisy q in radians (where the robot points go).
    pub noisy: Vec<f64>,
}

pub fn sample_inputs(
    robot: &Robot,
    trajectory: &[Vec<f64>],
    t: usize,
    noise: f64,
    rng: &mut impl rand::Rng,
) -> Result<SampleInputs> {
    let limits = &robot.real_limits;
    let last = trajectory.len() - 1;
    let noisy: Vec<f64> = trajectory[t]
        .iter()
        .map(|&v| v + noise * crate::plan::rrt_star::normal(rng))
        .collect();
    let noisy = limits.clamp(&noisy)?;
    let next = limits.clamp(&trajectory[(t + 1).min(last)])?;
    Ok(SampleInputs {
        q: limits.normalize(&noisy)?,
        supervision: limits.normalize(&next)?,
        target: robot.target_pose(&trajectory[last])?,
        noisy,
    })
}

/// One training example in radians: the state the model sees (robot points
/// there), its supervision, and the problem whose scene and target (the
/// trajectory's last state) it belongs to. ROPE's corrected examples and
/// DAgger's relabelled states are these too.
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    pub problem: usize,
    pub state: Vec<f64>,
    pub next: Vec<f64>,
}

impl Example {
    /// Expert state t of `problem` with input noise (as `sample_inputs`).
    pub fn expert(
        robot: &Robot,
        set: &ExpertSet,
        problem: usize,
        t: usize,
        noise: f64,
        rng: &mut impl rand::Rng,
    ) -> Result<Example> {
        let trajectory = &set.trajectories[problem];
        let x = sample_inputs(robot, trajectory, t, noise, rng)?;
        Ok(Example {
            problem,
            state: x.noisy,
            next: trajectory[(t + 1).min(trajectory.len() - 1)].clone(),
        })
    }
}

/// The GPU side of a batch of B samples.
pub struct TrainingBatch {
    pub batch: usize,
    /// [B, N, 4]: robot | obstacles | target, w = label 0 / 1 / 2 (N = 6272 at the paper's sizes).
    pub cloud: GpuTensor<f32>,
    /// [B, dof] noisy normalised inputs.
    pub q: GpuTensor<f32>,
    /// [B, dof] normalised supervision.
    pub target: GpuTensor<f32>,
    /// The samples' scenes (for the surface points and the collision loss).
    pub scenes: GpuScenes,
    fk: FkStep,
    poses: GpuTensor<f32>,
    place_robot: Dispatch,
    place_target: Dispatch,
    surface: SurfacePoints,
    _points: (GpuPointSet, GpuPointSet),
}

impl TrainingBatch {
    /// `obstacle_points` per cloud (the paper's 4096; the small models' 512).
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        batch: usize,
        max_prims: usize,
        obstacle_points: usize,
    ) -> Result<Self> {
        let gr = GpuRobot::new(gpu, robot)?;
        let (nr, ng, no) = (
            robot.points.robot.len(),
            robot.points.gripper.len(),
            obstacle_points,
        );
        let stride = nr + no + ng;
        let cloud = gpu.zeros::<f32>("training cloud", &[batch, stride, 4]);
        let fk = gr.arm_fk(gpu, batch)?;
        let robot_pts = gr.upload_points(gpu, &robot.points.robot, 0.0)?;
        let gripper_pts = gr.upload_points_at_target(gpu, &robot.points.gripper, 2.0)?;
        let poses = gpu.zeros::<f32>("training target poses", &[batch, 12]);
        let place_robot = gr.place(gpu, &fk, &robot_pts, &cloud, 0, stride)?;
        let place_target = gr.place_on_poses(gpu, &poses, &gripper_pts, &cloud, nr + no, stride)?;
        let scenes = GpuScenes::new(gpu, batch, max_prims.max(1))?;
        let surface = SurfacePoints::new(gpu, &scenes, no, &cloud, nr, stride, 1.0)?;
        Ok(TrainingBatch {
            batch,
            cloud,
            q: gpu.zeros::<f32>("training q", &[batch, robot.dof()]),
            target: gpu.zeros::<f32>("training supervision", &[batch, robot.dof()]),
            scenes,
            fk,
            poses,
            place_robot,
            place_target,
            surface,
            _points: (robot_pts, gripper_pts),
        })
    }

    /// Uploads the joint inputs, poses and scenes of `states` of `set`.
    pub fn load(
        &self,
        gpu: &Gpu,
        robot: &Robot,
        set: &ExpertSet,
        states: &[(usize, usize)],
        noise: f64,
        rng: &mut impl rand::Rng,
    ) -> Result<()> {
        let examples: Vec<Example> = states
            .iter()
            .map(|&(p, t)| Example::expert(robot, set, p, t, noise, rng))
            .collect::<Result<_>>()?;
        self.load_examples(gpu, robot, set, &examples)
    }

    /// Uploads `examples` (states and supervision clamped to the robot's
    /// Real limits and normalised; scenes and targets from `set`).
    pub fn load_examples(
        &self,
        gpu: &Gpu,
        robot: &Robot,
        set: &ExpertSet,
        examples: &[Example],
    ) -> Result<()> {
        if examples.len() != self.batch {
            return Err(Error::shape(
                "training batch examples",
                self.batch,
                examples.len(),
            ));
        }
        let limits = &robot.real_limits;
        let (mut q, mut sup, mut poses, mut rad) = (vec![], vec![], vec![], vec![]);
        for e in examples {
            let state = limits.clamp(&e.state)?;
            let trajectory = &set.trajectories[e.problem];
            let target = robot.target_pose(&trajectory[trajectory.len() - 1])?;
            q.extend(limits.normalize(&state)?.iter().map(|&v| v as f32));
            sup.extend(
                limits
                    .normalize(&limits.clamp(&e.next)?)?
                    .iter()
                    .map(|&v| v as f32),
            );
            poses.extend(pose_rows(target).iter().flatten());
            rad.extend(state.iter().map(|&v| v as f32));
        }
        let scenes: Vec<&Obstacles> = examples.iter().map(|e| &set.obstacles[e.problem]).collect();
        gpu.write(&self.q, &q)?;
        gpu.write(&self.target, &sup)?;
        gpu.write(&self.poses, &poses)?;
        self.fk.set_configurations(gpu, &rad)?;
        self.scenes.set(gpu, &scenes)?;
        self.surface.set_scenes(gpu, &scenes)
    }

    /// Records the clouds: FK and robot points, target points, fresh obstacle points.
    pub fn record(&self, gpu: &Gpu, rec: &mut Recorder, seed: u32) {
        self.fk.record(rec);
        rec.dispatch(&self.place_robot);
        rec.dispatch(&self.place_target);
        self.surface.record(gpu, rec, seed);
    }
}
