//! Batched closed-loop rollouts, entirely on the GPU (spec-models §6.1, §7.1).
//!
//! Per step, recorded into one submit: place the robot points of the current
//! state into each cloud (in place) → the policy forward → `advance` (q̃ ←
//! clamp(q̃ + Δq̃), radians to FK and the trajectory) → the collision check (FK,
//! scene spheres, SDF, self spheres, minima) → `status` (reaching, collisions,
//! commit). The start state is checked the same way before the first step.
//! Nothing is read back per step in evaluation (a wait, for the progress bar);
//! ROPE reads the statuses to apply its early exit. At the end one readback of
//! trajectories and statuses.

use std::time::Instant;

use glam::DMat4;

use crate::error::{Error, Result};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Readback, Recorder};
use crate::model::net::PolicyNet;
use crate::robot::kinematics::{pose_rows, GpuPointSet, GpuRobot, POSE_FLOATS};
use crate::robot::Robot;
use crate::rollout::kernels::{self, Status, StatusMode, StepBuffers, StepShape, NONE};
use crate::scene::collision::{CollisionCheck, CollisionRule};
use crate::scene::Obstacles;

/// What is rolled out and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RolloutMode {
    /// The paper's evaluation: `steps` predicted steps (70), no early stop; the
    /// trajectory is cut at its first reaching state afterwards.
    Evaluation { steps: usize },
    /// ROPE's `rollout_until_collisions`: up to `max_steps` (50); a problem stops
    /// at its first scene collision or at reaching; the whole batch stops once
    /// more than `hard_negative_ratio` of it has collided.
    Rope {
        max_steps: usize,
        hard_negative_ratio: f64,
    },
}

impl RolloutMode {
    /// The paper's evaluation rollout: 70 steps.
    pub const EVALUATION: RolloutMode = RolloutMode::Evaluation { steps: 70 };
    /// ROPE's defaults: 50 steps, r = 0.2.
    pub const ROPE: RolloutMode = RolloutMode::Rope {
        max_steps: 50,
        hard_negative_ratio: 0.2,
    };

    fn steps(self) -> usize {
        match self {
            RolloutMode::Evaluation { steps } => steps,
            RolloutMode::Rope { max_steps, .. } => max_steps,
        }
    }
}

/// One problem to roll out.
#[derive(Clone, Copy, Debug)]
pub struct RolloutProblem<'a> {
    /// Start configuration, radians.
    pub start: &'a [f64],
    /// World ← target (right_gripper) pose.
    pub target: DMat4,
    /// The scene, for the collision check.
    pub obstacles: &'a Obstacles,
    /// What the policy sees of it: exactly the network's obstacle count.
    pub obstacle_points: &'a [[f32; 3]],
    /// ROPE: skip the rollout (the expert's next state already reaches).
    pub skip: bool,
}

/// What became of one problem.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Every state written, radians: the start and one per step taken.
    pub trajectory: Vec<Vec<f64>>,
    pub status: Status,
    /// ROPE: the state the policy was in when it collided (the last committed
    /// state) and the colliding state it produced.
    pub preceding: Vec<f64>,
    pub colliding: Option<Vec<f64>>,
}

impl Outcome {
    pub fn reached_at(&self) -> Option<usize> {
        (self.status.first_reach != NONE).then_some(self.status.first_reach as usize)
    }
    pub fn first_scene_collision(&self) -> Option<usize> {
        (self.status.first_scene != NONE).then_some(self.status.first_scene as usize)
    }
    /// A scene collision among the counted states (evaluation: up to the first
    /// reaching state).
    pub fn scene_collision(&self) -> bool {
        self.status.scene_hit != 0
    }
    pub fn self_collision(&self) -> bool {
        self.status.self_hit != 0
    }
    /// The trajectory cut at its first reaching state (all of it if none).
    pub fn cut(&self) -> &[Vec<f64>] {
        match self.reached_at() {
            Some(t) => &self.trajectory[..=t.min(self.trajectory.len() - 1)],
            None => &self.trajectory,
        }
    }
}

/// One batch rolled out.
#[derive(Clone, Debug)]
pub struct RolloutRun {
    pub outcomes: Vec<Outcome>,
    /// Policy steps taken (the batch's, not per problem).
    pub steps: usize,
    /// Wall time of the steps (not of the setup).
    pub seconds: f64,
    /// ROPE: the batch stopped early because too many collided.
    pub early_exit: bool,
}

/// A rollout engine for `batch` problems at a time, allocated once.
pub struct Rollout<N: PolicyNet> {
    pub net: N,
    /// The network's normalisation limits.
    limits: crate::robot::JointLimits,
    mode: RolloutMode,
    check: CollisionCheck,
    targets: GpuTensor<f32>,
    cand: GpuTensor<f32>,
    traj: GpuTensor<f32>,
    status: GpuTensor<Status>,
    place_robot: Dispatch,
    place_target: Dispatch,
    advance: Dispatch,
    status_start: Dispatch,
    status_step: Dispatch,
    traj_len: usize,
    /// The arm's joints (the network's and the robot's).
    dof: usize,
    readback: Readback,
    _points: (GpuPointSet, GpuPointSet),
}

impl<N: PolicyNet> Rollout<N> {
    /// `max_prims`: the most primitives a scene may have.
    pub fn new(
        gpu: &Gpu,
        net: N,
        robot: &Robot,
        mode: RolloutMode,
        max_prims: usize,
    ) -> Result<Self> {
        let batch = net.batch();
        let layout = net.layout();
        let (rp, gp) = (robot.points.robot.len(), robot.points.gripper.len());
        if rp != layout.robot || gp != layout.target {
            return Err(Error::invalid(
                "rollout",
                format!(
                    "the network expects {} robot and {} target points; the robot has {rp} and {gp}",
                    layout.robot, layout.target
                ),
            ));
        }
        crate::policy::check_model_dof(net.dof(), robot)?;
        let dof = robot.dof();
        if mode.steps() == 0 {
            return Err(Error::invalid("rollout", "needs at least one step"));
        }
        if let RolloutMode::Rope {
            hard_negative_ratio: r,
            ..
        } = mode
        {
            if !(0.0..=1.0).contains(&r) {
                return Err(Error::invalid(
                    "hard-negative ratio",
                    format!("{r} is not in [0, 1]"),
                ));
            }
        }
        let gr = GpuRobot::new(gpu, robot)?;
        let check = CollisionCheck::new(
            gpu,
            &gr,
            batch,
            batch,
            max_prims.max(1),
            CollisionRule::EVALUATION,
        )?;
        let n = layout.points();
        let robot_pts = gr.upload_points(gpu, &robot.points.robot, 0.0)?;
        let gripper_pts = gr.upload_points_at_target(gpu, &robot.points.gripper, 2.0)?;
        let targets = gpu.zeros::<f32>("rollout targets", &[batch, POSE_FLOATS]);
        let place_robot = gr.place(gpu, &check.fk, &robot_pts, net.cloud(), 0, n)?;
        let place_target = gr.place_on_poses(
            gpu,
            &targets,
            &gripper_pts,
            net.cloud(),
            layout.target_offset(),
            n,
        )?;
        let traj_len = mode.steps() + 1;
        let cand = gpu.zeros::<f32>("rollout candidates", &[batch, dof]);
        let traj = gpu.zeros::<f32>("trajectories", &[batch, traj_len, dof]);
        let status = gpu.zeros::<Status>("rollout status", &[batch]);
        let shape = StepShape {
            batch,
            mode: match mode {
                RolloutMode::Evaluation { .. } => StatusMode::Evaluation,
                RolloutMode::Rope { .. } => StatusMode::Rope,
            },
            n_vars: robot.chain.variables.len(),
            n_frames: robot.chain.frames.len(),
            target_frame: robot.target_frame,
            traj_len,
            limits: net.limits(robot),
        };
        let buffers = StepBuffers {
            delta: net.delta(),
            qn: net.joints(),
            cand: &cand,
            vars: &check.fk.vars,
            traj: &traj,
            status: &status,
            frames: &check.fk.frames,
            targets: &targets,
            flags: &check.flags,
        };
        let advance = kernels::advance(gpu, &shape, &buffers)?;
        let status_start = kernels::status(gpu, &shape, &buffers, true)?;
        let status_step = kernels::status(gpu, &shape, &buffers, false)?;
        Ok(Rollout {
            limits: net.limits(robot),
            net,
            mode,
            check,
            targets,
            cand,
            traj,
            status,
            place_robot,
            place_target,
            advance,
            status_start,
            status_step,
            traj_len,
            dof,
            readback: Readback::new(),
            _points: (robot_pts, gripper_pts),
        })
    }

    pub fn batch(&self) -> usize {
        self.net.batch()
    }

    pub fn mode(&self) -> RolloutMode {
        self.mode
    }

    /// Writes the problems (padded to the batch with copies of the last).
    fn load(&self, gpu: &Gpu, problems: &[RolloutProblem]) -> Result<()> {
        let b = self.batch();
        let layout = self.net.layout();
        let n = layout.points();
        let limits = &self.limits;
        let pick = |i: usize| &problems[i.min(problems.len() - 1)];
        let dof = self.dof;
        let mut q32 = Vec::with_capacity(b * dof);
        let mut qn = Vec::with_capacity(b * dof);
        let mut traj = vec![0.0f32; b * self.traj_len * dof];
        let mut poses = Vec::with_capacity(b * POSE_FLOATS);
        let mut status = Vec::with_capacity(b);
        let mut scenes = Vec::with_capacity(b);
        for i in 0..b {
            let p = pick(i);
            crate::policy::check_input(
                &format!("problem {i}"),
                p.start,
                p.target,
                p.obstacle_points,
                layout.obstacles,
                limits,
            )?;
            q32.extend(p.start.iter().map(|&v| v as f32));
            qn.extend(
                limits
                    .clamp_and_normalize(p.start)?
                    .iter()
                    .map(|&v| v as f32),
            );
            for (j, &v) in p.start.iter().enumerate() {
                traj[i * self.traj_len * dof + j] = v as f32;
            }
            poses.extend(pose_rows(p.target).concat());
            status.push(Status::fresh(!p.skip && i < problems.len()));
            scenes.push(p.obstacles);
        }
        self.check.fk.set_configurations(gpu, &q32)?;
        self.check.scenes.set(gpu, &scenes)?;
        gpu.write(self.net.joints(), &qn)?;
        gpu.write(&self.cand, &qn)?;
        gpu.write(&self.traj, &traj)?;
        gpu.write(&self.targets, &poses)?;
        gpu.write(&self.status, &status)?;
        for i in 0..b {
            let pts: Vec<f32> = pick(i)
                .obstacle_points
                .iter()
                .flat_map(|p| [p[0], p[1], p[2], 1.0])
                .collect();
            gpu.write_at(
                self.net.cloud(),
                (i * n + layout.obstacle_offset()) * 4,
                &pts,
            )?;
        }
        Ok(())
    }

    /// Records one policy step and its bookkeeping.
    fn record_step(&self, rec: &mut Recorder) -> Result<()> {
        rec.dispatch(&self.place_robot);
        self.net.record(rec)?;
        rec.dispatch(&self.advance);
        self.check.record(rec);
        rec.dispatch(&self.status_step);
        Ok(())
    }

    /// Rolls out up to `batch` problems; `progress(step)` after each step.
    pub fn run(
        &mut self,
        gpu: &Gpu,
        problems: &[RolloutProblem],
        progress: &mut dyn FnMut(usize),
    ) -> Result<RolloutRun> {
        let b = self.batch();
        if problems.is_empty() || problems.len() > b {
            return Err(Error::shape(
                "rollout problems",
                format!("1 to {b}"),
                problems.len(),
            ));
        }
        self.load(gpu, problems)?;
        let mut rec = Recorder::new(gpu, "rollout start");
        rec.dispatch(&self.place_target);
        if let RolloutMode::Evaluation { .. } = self.mode {
            self.check.record(&mut rec);
            rec.dispatch(&self.status_start);
        }
        rec.run()?;

        let started = Instant::now();
        let (mut steps, mut early_exit) = (0, false);
        for step in 1..=self.mode.steps() {
            let mut rec = Recorder::new(gpu, "rollout step");
            self.record_step(&mut rec)?;
            steps = step;
            match self.mode {
                RolloutMode::Evaluation { .. } => rec.run()?,
                RolloutMode::Rope {
                    hard_negative_ratio,
                    ..
                } => {
                    let ticket = rec.read(&self.status);
                    let st = rec.run_and_read(&mut self.readback)?.get(&ticket);
                    let st = &st[..problems.len()];
                    let collided = st.iter().filter(|s| s.scene_hit != 0).count();
                    if collided as f64 / problems.len() as f64 > hard_negative_ratio {
                        early_exit = true;
                    }
                    if early_exit || st.iter().all(|s| s.running == 0) {
                        progress(step);
                        break;
                    }
                }
            }
            progress(step);
        }
        let seconds = started.elapsed().as_secs_f64();

        let mut rec = Recorder::new(gpu, "rollout results");
        let t_traj = rec.read(&self.traj);
        let t_status = rec.read(&self.status);
        let t_qn = rec.read(self.net.joints());
        let t_cand = rec.read(&self.cand);
        let out = rec.run_and_read(&mut self.readback)?;
        let (traj, status, qn, cand) = (
            out.get(&t_traj),
            out.get(&t_status),
            out.get(&t_qn),
            out.get(&t_cand),
        );
        let limits = &self.limits;
        let unnorm = |v: &[f32]| -> Result<Vec<f64>> {
            limits.unnormalize(
                &v.iter()
                    .map(|&x| (x as f64).clamp(-1.0, 1.0))
                    .collect::<Vec<_>>(),
            )
        };
        let dof = self.dof;
        let outcomes = (0..problems.len())
            .map(|i| {
                let st = status[i];
                let written = st.steps as usize + 1;
                let states = &traj[i * self.traj_len * dof..(i * self.traj_len + written) * dof];
                Error::check_finite(
                    &format!("problem {i}'s rollout (state, joint)"),
                    states,
                    dof,
                    crate::error::NON_FINITE_HINT,
                )?;
                let trajectory = (0..written)
                    .map(|t| {
                        let at = (i * self.traj_len + t) * dof;
                        traj[at..at + dof].iter().map(|&v| v as f64).collect()
                    })
                    .collect();
                let colliding = match self.mode {
                    RolloutMode::Rope { .. } if st.scene_hit != 0 => {
                        Some(unnorm(&cand[i * dof..(i + 1) * dof])?)
                    }
                    _ => None,
                };
                Ok(Outcome {
                    trajectory,
                    status: st,
                    preceding: unnorm(&qn[i * dof..(i + 1) * dof])?,
                    colliding,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(RolloutRun {
            outcomes,
            steps,
            seconds,
            early_exit,
        })
    }
}
