//! ROPE's `optimize_supervision` on the GPU (spec-models §6.5): pull colliding
//! configurations out of collision by descending the summed hinge loss
//! Σ max(0, margin − clearance) over the scene spheres, its gradient through
//! the FK Jacobian (`shaders/hinge*.wgsl`).
//!
//! The released code creates a fresh `torch.optim.Adam(lr = 1e-3)` every
//! iteration, so each step is Adam's first: about 1 mrad per joint in the sign
//! of the gradient. That is the default; `Optimizer::Adam` keeps its state
//! across iterations (with optional decoupled weight decay), as the paper
//! describes. Per iteration: FK → loss and gradient → one readback of the
//! losses → the rule (give up if Σ loss > 0.5 · K; done if Σ loss ≤ 0) → the
//! update, clamped to the Real limits. All configurations succeed together or
//! not at all, as in the released code.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{
    groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Readback, Recorder,
};
use crate::robot::kinematics::{FkStep, GpuRobot};
use crate::robot::{JointKind, Robot, MAX_DOF};
use crate::scene::collision::GpuScenes;
use crate::scene::Obstacles;

mod host;

const SDF_COMMON: &str = include_str!("../../shaders/sdf_common.wgsl");
const COMMON: &str = include_str!("../../shaders/hinge.wgsl");
const GRAD: &str = include_str!("../../shaders/hinge_grad.wgsl");
const UPDATE: &str = include_str!("../../shaders/hinge_update.wgsl");

/// How each iteration moves the configurations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Optimizer {
    /// The released code: a fresh Adam each iteration (≈ lr · sign(g)).
    FreshAdam { lr: f32 },
    /// Adam with persistent moments; `weight_decay` > 0 makes it AdamW.
    Adam { lr: f32, weight_decay: f32 },
}

/// The released code's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrectOptions {
    pub margin: f32,
    pub max_iterations: usize,
    /// Give up when Σ loss > this × the number of configurations.
    pub give_up_per_config: f32,
    pub optimizer: Optimizer,
}

impl Default for CorrectOptions {
    fn default() -> Self {
        CorrectOptions {
            margin: 0.001,
            max_iterations: 200,
            give_up_per_config: 0.5,
            optimizer: Optimizer::FreshAdam { lr: 1e-3 },
        }
    }
}

/// How a correction ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Correction {
    /// Every sphere of every configuration clears the scene by ≥ margin.
    Succeeded {
        configs: Vec<Vec<f64>>,
        iterations: usize,
    },
    /// Σ loss exceeded the give-up threshold at this iteration.
    GaveUp { loss: f64, iteration: usize },
    /// No zero loss within the iteration budget.
    Exhausted { loss: f64 },
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct HingeParams {
    batch: u32,
    n_spheres: u32,
    n_frames: u32,
    max_prims: u32,
    margin: f32,
    /// The arm's joints (≤ MAX_DOF, the length of `axes` and `children`).
    dof: u32,
    _pad: [u32; 2],
    axes: [[f32; 4]; MAX_DOF],
    children: [u32; MAX_DOF],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct UpdateParams {
    batch: u32,
    n_vars: u32,
    mode: u32,
    /// The arm's joints (≤ MAX_DOF, the length of `lo` and `hi`).
    dof: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    _pad1: [u32; 3],
    lo: [f32; MAX_DOF],
    hi: [f32; MAX_DOF],
}

/// Floats per configuration of the optimiser state: m[0..dof], the step
/// count at [dof], v[dof + 1..2·dof + 1], one spare (the Panda's 16).
pub fn state_width(dof: usize) -> usize {
    2 * dof + 2
}

/// What the Jacobian needs: per scene sphere [frame, mask of the arm joints
/// above it, 0, 0]; per arm joint its local axis and drive multiplier, and its
/// child frame (entries past the robot's dof are zero).
pub type JacobianTables = (Vec<[u32; 4]>, [[f32; 4]; MAX_DOF], [u32; MAX_DOF]);

pub fn jacobian_tables(robot: &Robot) -> Result<JacobianTables> {
    let chain = &robot.chain;
    let dof = robot.dof();
    crate::robot::check_dof("robot", dof)?;
    let mut axes = [[0.0f32; 4]; MAX_DOF];
    let mut children = [0u32; MAX_DOF];
    let mut joint_of_child = vec![None; chain.frames.len()];
    for (k, j) in chain.joints.iter().enumerate() {
        joint_of_child[j.child] = Some(k);
        if let (Some(d), JointKind::Revolute) = (j.drive, j.kind) {
            if d.variable < dof {
                axes[d.variable] = [
                    j.axis.x as f32,
                    j.axis.y as f32,
                    j.axis.z as f32,
                    d.multiplier as f32,
                ];
                children[d.variable] = j.child as u32;
            }
        }
    }
    if axes[..dof]
        .iter()
        .any(|a| a[0] == 0.0 && a[1] == 0.0 && a[2] == 0.0)
    {
        return Err(Error::invalid(
            "robot",
            format!("the correction needs {dof} revolute arm joints (one per arm variable)"),
        ));
    }
    let info = robot
        .spheres
        .scene
        .iter()
        .map(|s| [s.frame as u32, joints_above(robot, s.frame), 0, 0])
        .collect();
    Ok((info, axes, children))
}

/// Bit j set when arm joint j (a revolute drive of variable j < dof) lies on
/// the chain from the base to `frame`: the joints that move a point on it.
pub fn joints_above(robot: &Robot, frame: usize) -> u32 {
    let chain = &robot.chain;
    let mut mask = 0u32;
    let mut f = frame;
    while let Some(j) = chain.joints.iter().find(|j| j.child == f) {
        if let (Some(d), JointKind::Revolute) = (j.drive, j.kind) {
            if d.variable < robot.dof() {
                mask |= 1 << d.variable;
            }
        }
        f = j.parent;
    }
    mask
}

#[allow(clippy::too_many_arguments)]
fn update_dispatch(
    gpu: &Gpu,
    robot: &Robot,
    batch: usize,
    opt: Optimizer,
    fk: &FkStep,
    out: &GpuTensor<f32>,
    s: &GpuTensor<f32>,
    state: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let (mode, lr, weight_decay) = match opt {
        Optimizer::FreshAdam { lr } => (0, lr, 0.0),
        Optimizer::Adam { lr, weight_decay } => (1, lr, weight_decay),
    };
    let limits = &robot.real_limits;
    let mut lo = [0.0f32; MAX_DOF];
    let mut hi = [0.0f32; MAX_DOF];
    for j in 0..robot.dof() {
        lo[j] = limits.lower[j] as f32;
        hi[j] = limits.upper[j] as f32;
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "hinge_update",
        &[COMMON, UPDATE],
        &[
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host::hinge_update,
    ))?;
    let params = uniform(
        gpu,
        "hinge update params",
        &UpdateParams {
            batch: batch as u32,
            n_vars: (fk.vars.len() / batch) as u32,
            mode,
            dof: robot.dof() as u32,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            _pad1: [0; 3],
            lo,
            hi,
        },
    );
    kernel.dispatch(
        gpu,
        "hinge_update",
        &[
            out.buffer(),
            s.buffer(),
            state.buffer(),
            fk.vars.buffer(),
            &params,
        ],
        [groups_for(batch, 64), 1, 1],
    )
}

/// The correction engine for up to `batch` configurations at once, with its
/// options fixed.
pub struct Corrector {
    pub batch: usize,
    pub opts: CorrectOptions,
    robot: Robot,
    fk: FkStep,
    scenes: GpuScenes,
    /// [B, 1 + dof]: loss, then the gradient.
    pub out: GpuTensor<f32>,
    dof: usize,
    s: GpuTensor<f32>,
    state: GpuTensor<f32>,
    grad: Dispatch,
    update: Dispatch,
    readback: Readback,
    _keep: (GpuTensor<f32>, GpuTensor<[u32; 4]>),
}

impl Corrector {
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        batch: usize,
        max_prims: usize,
        opts: CorrectOptions,
    ) -> Result<Self> {
        if batch == 0 {
            return Err(Error::invalid("corrector batch", "must be at least 1"));
        }
        let gr = GpuRobot::new(gpu, robot)?;
        let fk = gr.arm_fk(gpu, batch)?;
        let scenes = GpuScenes::new(gpu, batch, max_prims.max(1))?;
        let (info, axes, children) = jacobian_tables(robot)?;
        let dof = robot.dof();
        let spheres: Vec<f32> = robot
            .spheres
            .scene
            .iter()
            .flat_map(|s| {
                [
                    s.centre.x as f32,
                    s.centre.y as f32,
                    s.centre.z as f32,
                    s.radius as f32,
                ]
            })
            .collect();
        let spheres = gpu.tensor("correction spheres", &[info.len(), 4], &spheres)?;
        let info_t = gpu.tensor("correction sphere info", &[info.len()], &info)?;
        let out = gpu.zeros::<f32>("hinge loss and gradient", &[batch, 1 + dof]);
        let s = gpu.zeros::<f32>("corrected configurations", &[batch, dof]);
        let state = gpu.zeros::<f32>("adam state", &[batch, state_width(dof)]);
        let kernel = gpu.kernel(&KernelDesc::plain(
            "hinge_grad",
            &[SDF_COMMON, COMMON, GRAD],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::hinge_grad,
        ))?;
        let params = uniform(
            gpu,
            "hinge params",
            &HingeParams {
                batch: batch as u32,
                n_spheres: info.len() as u32,
                n_frames: robot.chain.frames.len() as u32,
                max_prims: scenes.max_prims as u32,
                margin: opts.margin,
                dof: dof as u32,
                _pad: [0; 2],
                axes,
                children,
            },
        );
        let grad = kernel.dispatch(
            gpu,
            "hinge_grad",
            &[
                fk.frames.buffer(),
                spheres.buffer(),
                info_t.buffer(),
                scenes.prims.buffer(),
                out.buffer(),
                &params,
            ],
            [groups_for(batch, 64), 1, 1],
        )?;
        let update = update_dispatch(gpu, robot, batch, opts.optimizer, &fk, &out, &s, &state)?;
        Ok(Corrector {
            batch,
            opts,
            robot: robot.clone(),
            fk,
            scenes,
            out,
            dof,
            s,
            state,
            grad,
            update,
            readback: Readback::new(),
            _keep: (spheres, info_t),
        })
    }

    /// Loads configurations (radians, clamped to the Real limits) and their scenes;
    /// slots past `configs.len()` repeat the last one.
    fn load(&self, gpu: &Gpu, configs: &[Vec<f64>], scenes: &[&Obstacles]) -> Result<()> {
        let b = self.batch;
        if configs.is_empty() || configs.len() > b || scenes.len() != configs.len() {
            return Err(Error::shape(
                "configurations to correct",
                format!("1 to {b}, one scene each"),
                configs.len(),
            ));
        }
        let pick = |i: usize| i.min(configs.len() - 1);
        let mut s = Vec::with_capacity(b * self.dof);
        for i in 0..b {
            s.extend(
                self.robot
                    .real_limits
                    .clamp(&configs[pick(i)])?
                    .iter()
                    .map(|&v| v as f32),
            );
        }
        let all: Vec<&Obstacles> = (0..b).map(|i| scenes[pick(i)]).collect();
        self.scenes.set(gpu, &all)?;
        self.fk.set_configurations(gpu, &s)?;
        gpu.write(&self.s, &s)?;
        gpu.write(&self.state, &vec![0.0; b * state_width(self.dof)])
    }

    /// Runs the update kernel alone, `steps.len()` times, from `configs`
    /// (radians) with the given gradient at each step (the optimiser state
    /// starts at zero and persists across the steps); returns the states after
    /// each step. For tests and tools: the correction loop computes the
    /// gradients itself. Each gradient has dof values.
    pub fn update_steps<G: AsRef<[f64]>>(
        &mut self,
        gpu: &Gpu,
        configs: &[Vec<f64>],
        steps: &[Vec<G>],
    ) -> Result<Vec<Vec<Vec<f64>>>> {
        let (b, dof) = (self.batch, self.dof);
        if configs.len() != b
            || configs.iter().any(|c| c.len() != dof)
            || steps
                .iter()
                .any(|g| g.len() != b || g.iter().any(|g| g.as_ref().len() != dof))
        {
            return Err(Error::shape(
                "update steps",
                format!("{b} configurations and gradients of {dof} joints"),
                configs.len(),
            ));
        }
        let s: Vec<f32> = configs.iter().flatten().map(|&v| v as f32).collect();
        gpu.write(&self.s, &s)?;
        gpu.write(&self.state, &vec![0.0; b * state_width(dof)])?;
        let mut out = Vec::with_capacity(steps.len());
        for grads in steps {
            let packed: Vec<f32> = grads
                .iter()
                .flat_map(|g| std::iter::once(0.0f32).chain(g.as_ref().iter().map(|&v| v as f32)))
                .collect();
            gpu.write(&self.out, &packed)?;
            let mut rec = Recorder::new(gpu, "hinge update");
            rec.dispatch(&self.update);
            let t = rec.read(&self.s);
            let got = rec.run_and_read(&mut self.readback)?.get(&t);
            out.push(
                got.chunks(dof)
                    .map(|c| c.iter().map(|&v| v as f64).collect())
                    .collect(),
            );
        }
        Ok(out)
    }

    /// Loss and gradient at `configs` (radians, clamped to the Real limits)
    /// against their scenes: per configuration (loss, ∂loss/∂q).
    pub fn loss_and_gradient(
        &mut self,
        gpu: &Gpu,
        configs: &[Vec<f64>],
        scenes: &[&Obstacles],
    ) -> Result<Vec<(f64, Vec<f64>)>> {
        self.load(gpu, configs, scenes)?;
        let mut rec = Recorder::new(gpu, "hinge loss");
        self.fk.record(&mut rec);
        rec.dispatch(&self.grad);
        let t = rec.read(&self.out);
        let out = rec.run_and_read(&mut self.readback)?.get(&t);
        let w = 1 + self.dof;
        Ok((0..configs.len())
            .map(|i| {
                let g = out[i * w + 1..(i + 1) * w]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                (out[i * w] as f64, g)
            })
            .collect())
    }

    /// Corrects `configs` (radians) jointly against their scenes.
    pub fn correct(
        &mut self,
        gpu: &Gpu,
        configs: &[Vec<f64>],
        scenes: &[&Obstacles],
    ) -> Result<Correction> {
        let opts = self.opts;
        self.load(gpu, configs, scenes)?;
        let k = configs.len();
        let mut loss = f64::INFINITY;
        for iteration in 0..opts.max_iterations {
            let mut rec = Recorder::new(gpu, "hinge iteration");
            self.fk.record(&mut rec);
            rec.dispatch(&self.grad);
            let t_out = rec.read(&self.out);
            let t_s = rec.read(&self.s);
            let read = rec.run_and_read(&mut self.readback)?;
            let out = read.get(&t_out);
            let (dof, w) = (self.dof, 1 + self.dof);
            loss = (0..k).map(|i| out[i * w] as f64).sum();
            if loss > opts.give_up_per_config as f64 * k as f64 {
                return Ok(Correction::GaveUp { loss, iteration });
            }
            if loss <= 0.0 {
                let s = read.get(&t_s);
                return Ok(Correction::Succeeded {
                    configs: (0..k)
                        .map(|i| {
                            s[i * dof..(i + 1) * dof]
                                .iter()
                                .map(|&v| v as f64)
                                .collect()
                        })
                        .collect(),
                    iterations: iteration,
                });
            }
            let mut rec = Recorder::new(gpu, "hinge update");
            rec.dispatch(&self.update);
            rec.submit()?;
        }
        Ok(Correction::Exhausted { loss })
    }
}

pub mod cpu {
    use super::Optimizer;
    use crate::error::Result;
    use crate::robot::{JointLimits, Robot};
    use crate::scene::Obstacles;

    /// Adam's moments and step count for one configuration (the twin of the
    /// kernel's state row; the moments start empty and grow to the arm's joints).
    #[derive(Clone, Debug, Default)]
    pub struct AdamState {
        pub m: Vec<f64>,
        pub v: Vec<f64>,
        pub t: f64,
    }

    /// The twin of hinge_update for one configuration (dof = `limits.dof()`), in f64.
    pub fn update(
        s: &[f64],
        g: &[f64],
        state: &mut AdamState,
        opt: Optimizer,
        limits: &JointLimits,
    ) -> Vec<f64> {
        let (b1, b2, eps) = (0.9, 0.999, 1e-8);
        let t = state.t + 1.0;
        let dof = limits.dof();
        state.m.resize(dof, 0.0);
        state.v.resize(dof, 0.0);
        let out = (0..dof)
            .map(|j| {
                let x = match opt {
                    Optimizer::FreshAdam { lr } => s[j] - lr as f64 * g[j] / (g[j].abs() + eps),
                    Optimizer::Adam { lr, weight_decay } => {
                        state.m[j] = b1 * state.m[j] + (1.0 - b1) * g[j];
                        state.v[j] = b2 * state.v[j] + (1.0 - b2) * g[j] * g[j];
                        let m_hat = state.m[j] / (1.0 - b1.powf(t));
                        let v_hat = state.v[j] / (1.0 - b2.powf(t));
                        let (lr, wd) = (lr as f64, weight_decay as f64);
                        s[j] * (1.0 - lr * wd) - lr * m_hat / (v_hat.sqrt() + eps)
                    }
                };
                x.clamp(limits.lower[j], limits.upper[j])
            })
            .collect();
        if matches!(opt, Optimizer::Adam { .. }) {
            state.t = t;
        }
        out
    }

    /// The hinge loss Σ max(0, margin − clearance) over the scene spheres, in f64.
    pub fn hinge_loss(robot: &Robot, scene: &Obstacles, q: &[f64], margin: f64) -> Result<f64> {
        let poses = robot.fk(q)?;
        let prims = scene.primitives();
        Ok(robot
            .spheres
            .scene
            .iter()
            .map(|s| {
                let c = poses[s.frame].transform_point3(s.centre);
                let d = prims.iter().map(|p| p.sdf(c)).fold(f64::INFINITY, f64::min);
                (margin - (d - s.radius)).max(0.0)
            })
            .sum())
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            HingeParams,
            "HingeParams",
            &[SDF_COMMON, COMMON, GRAD],
            [batch, n_spheres, n_frames, max_prims, margin, dof, axes, children]
        );
        assert_mirrors_wgsl!(UpdateParams, "UpdateParams", &[COMMON, UPDATE], [batch, n_vars, mode, dof, lr, beta1, beta2, eps, weight_decay, lo => ["lo0", "lo1"], hi => ["hi0", "hi1"]]);
    }
}
