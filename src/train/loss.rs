//! The pretraining (and ROPE fine-tuning) loss on the GPU and its gradient
//! w.r.t. the network's output Δq̃ (spec-models §4): 1 · point match (MSE +
//! L1, batch means over the loss points' coordinates) + 5 · collision hinge
//! (mean over loss points of max(0, 0.03 − SDF)), both on the predicted next
//! state ŝ = clamp(q̃ + Δq̃, −1, 1) **unnormalised** before FK (the released
//! code runs FK on normalised joints, defect D3).
//!
//! One submit: `train_loss_prepare` writes both FK passes' variables, the two
//! FK passes run, `train_loss_grad` reduces each example's points in one
//! workgroup (`shaders/train_loss*.wgsl`). `cpu::loss_and_grad` is the f64 twin.

use bytemuck::{Pod, Zeroable};
use glam::DVec3;

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Readback, Recorder};
use crate::robot::kinematics::{FkStep, GpuRobot};
use crate::robot::{Robot, MAX_DOF};
use crate::rollout::correct::{jacobian_tables, joints_above};
use crate::scene::collision::GpuScenes;
use crate::scene::Obstacles;

/// The host device's versions of the two kernels.
#[path = "loss_host.rs"]
mod host;

const SDF_COMMON: &str = include_str!("../../shaders/sdf_common.wgsl");
const COMMON: &str = include_str!("../../shaders/train_loss.wgsl");
const PREPARE: &str = include_str!("../../shaders/train_loss_prepare.wgsl");
const GRAD: &str = include_str!("../../shaders/train_loss_grad.wgsl");

/// The released weights and margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossOptions {
    pub point_match_weight: f64,
    pub collision_weight: f64,
    pub margin: f64,
    /// The gradient through the clamp of ŝ = clamp(q̃ + Δq̃, −1, 1).
    pub clamp_gradient: ClampGradient,
}

/// What the clamp of the predicted state passes back to Δq̃.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum ClampGradient {
    /// Nothing outside [−1, 1] (the released code, autograd's clamp): a joint
    /// whose prediction overshoots its limit gets no gradient, so an output
    /// that starts or lands past a limit can stay there.
    #[default]
    Zero,
    /// The gradient as if the clamp were the identity (a straight-through
    /// estimator), pulling an overshooting prediction back inside.
    StraightThrough,
}

impl Default for LossOptions {
    fn default() -> Self {
        LossOptions {
            point_match_weight: 1.0,
            collision_weight: 5.0,
            margin: 0.03,
            clamp_gradient: ClampGradient::Zero,
        }
    }
}

/// Batch means.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LossTerms {
    pub point_match: f64,
    pub collision: f64,
    pub total: f64,
}

impl LossTerms {
    /// From per-example raw sums over `points` loss points.
    pub fn from_sums(pm: f64, col: f64, batch: usize, points: usize, o: &LossOptions) -> Self {
        let point_match = pm / (batch * points * 3) as f64;
        let collision = col / (batch * points) as f64;
        LossTerms {
            point_match,
            collision,
            total: o.point_match_weight * point_match + o.collision_weight * collision,
        }
    }
}

/// One training example as the loss sees it: normalised joints.
#[derive(Clone, Copy, Debug)]
pub struct LossInput<'a> {
    pub q: &'a [f64],
    pub delta: &'a [f64],
    /// The supervision: the expert's next configuration, normalised.
    pub target: &'a [f64],
    pub scene: &'a Obstacles,
}

/// The loss points (the robot's fixed loss set, base link excluded) with the
/// frame each rides on and the arm joints that move it.
pub struct LossPoints {
    pub local: Vec<DVec3>,
    pub frame: Vec<usize>,
    pub joints: Vec<u32>,
}

impl LossPoints {
    pub fn of(robot: &Robot) -> Result<Self> {
        let set = robot.loss_points();
        let frame: Vec<usize> = set
            .frames(&robot.chain)?
            .into_iter()
            .map(|f| f as usize)
            .collect();
        Ok(LossPoints {
            local: set
                .points
                .iter()
                .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect(),
            joints: frame.iter().map(|&f| joints_above(robot, f)).collect(),
            frame,
        })
    }
    pub fn len(&self) -> usize {
        self.local.len()
    }
    pub fn is_empty(&self) -> bool {
        self.local.is_empty()
    }
}

pub mod cpu {
    use super::*;

    /// The twin of the GPU loss in f64: the batch's terms and ∂total/∂Δq̃ per
    /// example (the robot's dof values each).
    pub fn loss_and_grad(
        robot: &Robot,
        points: &LossPoints,
        batch: &[LossInput],
        o: &LossOptions,
    ) -> Result<(LossTerms, Vec<Vec<f64>>)> {
        let (_, axes, children) = jacobian_tables(robot)?;
        let dof = robot.dof();
        let limits = &robot.real_limits;
        let (nb, np) = (batch.len(), points.len());
        let w_pm = o.point_match_weight / (nb * np * 3) as f64;
        let w_col = o.collision_weight / (nb * np) as f64;
        let (mut pm, mut col) = (0.0, 0.0);
        let mut grads = Vec::with_capacity(nb);
        for x in batch {
            let raw: Vec<f64> = (0..dof).map(|j| x.q[j] + x.delta[j]).collect();
            let pred: Vec<f64> = raw.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
            let target: Vec<f64> = x.target.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
            let fp = robot.fk(&limits.unnormalize(&pred)?)?;
            let fe = robot.fk(&limits.unnormalize(&target)?)?;
            let prims = x.scene.primitives();
            let mut gq = vec![0.0f64; dof];
            for i in 0..np {
                let f = points.frame[i];
                let x_hat = fp[f].transform_point3(points.local[i]);
                let d = x_hat - fe[f].transform_point3(points.local[i]);
                pm += d.dot(d) + d.x.abs() + d.y.abs() + d.z.abs();
                let sgn = |v: f64| if v == 0.0 { 0.0 } else { v.signum() };
                let mut g = w_pm * (2.0 * d + DVec3::new(sgn(d.x), sgn(d.y), sgn(d.z)));
                let mut best = (f64::INFINITY, DVec3::ZERO);
                for p in &prims {
                    let (s, n) = p.sdf_grad(x_hat);
                    if s < best.0 {
                        best = (s, n);
                    }
                }
                if o.margin - best.0 > 0.0 {
                    col += o.margin - best.0;
                    g -= w_col * best.1;
                }
                for (j, gj) in gq.iter_mut().enumerate() {
                    if points.joints[i] & (1 << j) == 0 {
                        continue;
                    }
                    let c = fp[children[j] as usize];
                    let a = axes[j];
                    let axis =
                        c.transform_vector3(DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64));
                    let origin = c.w_axis.truncate();
                    *gj += a[3] as f64 * g.dot(axis.cross(x_hat - origin));
                }
            }
            let mut gd = vec![0.0; dof];
            for j in 0..dof {
                let half = (limits.upper[j] - limits.lower[j]) / 2.0;
                let passes = (-1.0..=1.0).contains(&raw[j])
                    || o.clamp_gradient == ClampGradient::StraightThrough;
                gd[j] = if passes { gq[j] * half } else { 0.0 };
            }
            grads.push(gd);
        }
        Ok((LossTerms::from_sums(pm, col, nb, np, o), grads))
    }

    /// The loss alone (for finite differences).
    pub fn loss(
        robot: &Robot,
        points: &LossPoints,
        batch: &[LossInput],
        o: &LossOptions,
    ) -> Result<LossTerms> {
        Ok(loss_and_grad(robot, points, batch, o)?.0)
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LossParams {
    batch: u32,
    n_points: u32,
    n_frames: u32,
    max_prims: u32,
    n_vars: u32,
    margin: f32,
    w_pm: f32,
    w_col: f32,
    straight_through: u32,
    /// The arm's joints (≤ MAX_DOF, the length of the arrays below).
    dof: u32,
    _pad: [u32; 2],
    lo: [f32; MAX_DOF],
    hi: [f32; MAX_DOF],
    axes: [[f32; 4]; MAX_DOF],
    children: [u32; MAX_DOF],
}

/// The loss for a fixed batch size, its inputs and outputs resident on the GPU.
pub struct TrainLoss {
    pub batch: usize,
    pub opts: LossOptions,
    pub n_points: usize,
    /// [B, dof] normalised current configurations.
    pub q: GpuTensor<f32>,
    /// [B, dof] the network's output (a handle: the model may own it).
    pub delta: GpuTensor<f32>,
    /// [B, dof] normalised supervision.
    pub target: GpuTensor<f32>,
    pub scenes: GpuScenes,
    /// [B, 2] raw sums of point match and collision per example.
    pub terms: GpuTensor<f32>,
    /// [B, dof] ∂total/∂Δq̃.
    pub grad: GpuTensor<f32>,
    /// The robot's arm joints.
    pub dof: usize,
    pred: FkStep,
    expert: FkStep,
    prepare: Dispatch,
    loss: Dispatch,
    readback: Readback,
    _keep: (GpuTensor<f32>, GpuTensor<[u32; 4]>),
}

impl TrainLoss {
    /// `delta` is where the network writes Δq̃ ([B, dof], dof the robot's).
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        batch: usize,
        max_prims: usize,
        opts: LossOptions,
        delta: &GpuTensor<f32>,
    ) -> Result<Self> {
        let dof = robot.dof();
        if batch == 0 || delta.len() != batch * dof {
            return Err(Error::shape(
                "training loss Δq̃",
                format!("{batch} × {dof} (batch ≥ 1, the robot's joints)"),
                delta.len(),
            ));
        }
        let points = LossPoints::of(robot)?;
        let (_, axes, children) = jacobian_tables(robot)?;
        let gr = GpuRobot::new(gpu, robot)?;
        let (pred, expert) = (gr.arm_fk(gpu, batch)?, gr.arm_fk(gpu, batch)?);
        // Sets the finger columns once; the prepare kernel writes the arm joints.
        let rest = vec![0.0f32; batch * dof];
        pred.set_configurations(gpu, &rest)?;
        expert.set_configurations(gpu, &rest)?;
        let scenes = GpuScenes::new(gpu, batch, max_prims.max(1))?;
        let local: Vec<f32> = points
            .local
            .iter()
            .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32, 0.0])
            .collect();
        let info: Vec<[u32; 4]> = points
            .frame
            .iter()
            .zip(&points.joints)
            .map(|(&f, &m)| [f as u32, m, 0, 0])
            .collect();
        let local = gpu.tensor("loss points", &[points.len(), 4], &local)?;
        let info_t = gpu.tensor("loss point info", &[points.len()], &info)?;
        let q = gpu.zeros::<f32>("loss q", &[batch, dof]);
        let target = gpu.zeros::<f32>("loss target", &[batch, dof]);
        let terms = gpu.zeros::<f32>("loss terms", &[batch, 2]);
        let grad = gpu.zeros::<f32>("loss gradient", &[batch, dof]);
        let limits = &robot.real_limits;
        let (mut lo, mut hi) = ([0.0f32; MAX_DOF], [0.0f32; MAX_DOF]);
        for j in 0..dof {
            lo[j] = limits.lower[j] as f32;
            hi[j] = limits.upper[j] as f32;
        }
        let np = points.len();
        let params = LossParams {
            batch: batch as u32,
            n_points: np as u32,
            n_frames: robot.chain.frames.len() as u32,
            max_prims: scenes.max_prims as u32,
            n_vars: (pred.vars.len() / batch) as u32,
            margin: opts.margin as f32,
            w_pm: (opts.point_match_weight / (batch * np * 3) as f64) as f32,
            w_col: (opts.collision_weight / (batch * np) as f64) as f32,
            straight_through: (opts.clamp_gradient == ClampGradient::StraightThrough) as u32,
            dof: dof as u32,
            _pad: [0; 2],
            lo,
            hi,
            axes,
            children,
        };
        let params = uniform(gpu, "loss params", &params);
        let k_prepare = gpu.kernel(&KernelDesc::plain(
            "train_loss_prepare",
            &[COMMON, PREPARE],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::train_loss_prepare,
        ))?;
        let prepare = k_prepare.dispatch(
            gpu,
            "train_loss_prepare",
            &[
                q.buffer(),
                delta.buffer(),
                target.buffer(),
                pred.vars.buffer(),
                expert.vars.buffer(),
                &params,
            ],
            [crate::gpu::groups_for(batch, 64), 1, 1],
        )?;
        const ACCESS: [Access; 10] = [
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
        ];
        let k_grad = gpu.kernel(&KernelDesc::plain(
            "train_loss_grad",
            &[SDF_COMMON, COMMON, GRAD],
            &ACCESS,
            host::train_loss_grad,
        ))?;
        let loss = k_grad.dispatch(
            gpu,
            "train_loss_grad",
            &[
                pred.frames.buffer(),
                expert.frames.buffer(),
                local.buffer(),
                info_t.buffer(),
                scenes.prims.buffer(),
                q.buffer(),
                delta.buffer(),
                terms.buffer(),
                grad.buffer(),
                &params,
            ],
            [batch as u32, 1, 1],
        )?;
        Ok(TrainLoss {
            batch,
            opts,
            n_points: np,
            q,
            delta: delta.clone_handle(),
            target,
            scenes,
            terms,
            grad,
            dof,
            pred,
            expert,
            prepare,
            loss,
            readback: Readback::new(),
            _keep: (local, info_t),
        })
    }

    /// Records prepare → both FK passes → the loss and gradient.
    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.prepare);
        self.pred.record(rec);
        self.expert.record(rec);
        rec.dispatch(&self.loss);
    }

    /// Uploads a batch (its Δq̃ too), runs, reads back: the terms and ∂total/∂Δq̃.
    pub fn evaluate(
        &mut self,
        gpu: &Gpu,
        batch: &[LossInput],
    ) -> Result<(LossTerms, Vec<Vec<f64>>)> {
        let dof = self.dof;
        if batch.len() != self.batch {
            return Err(Error::shape("loss batch", self.batch, batch.len()));
        }
        let flat = |pick: for<'x> fn(&LossInput<'x>) -> &'x [f64]| -> Result<Vec<f32>> {
            let v: Vec<f32> = batch
                .iter()
                .flat_map(|x| pick(x).iter().map(|&v| v as f32))
                .collect();
            if v.len() != self.batch * dof {
                return Err(Error::shape(
                    "loss inputs",
                    format!("{} × {dof}", self.batch),
                    v.len(),
                ));
            }
            Ok(v)
        };
        gpu.write(&self.q, &flat(|x| x.q)?)?;
        gpu.write(&self.delta, &flat(|x| x.delta)?)?;
        gpu.write(&self.target, &flat(|x| x.target)?)?;
        let scenes: Vec<&Obstacles> = batch.iter().map(|x| x.scene).collect();
        self.scenes.set(gpu, &scenes)?;
        let mut rec = Recorder::new(gpu, "training loss");
        self.record(&mut rec);
        let t = rec.read(&self.terms);
        let g = rec.read(&self.grad);
        let out = rec.run_and_read(&mut self.readback)?;
        let (terms, grad) = (out.get(&t), out.get(&g));
        let pm: f64 = terms.chunks(2).map(|c| c[0] as f64).sum();
        let col: f64 = terms.chunks(2).map(|c| c[1] as f64).sum();
        let grads = grad
            .chunks(dof)
            .map(|c| c.iter().map(|&v| v as f64).collect())
            .collect();
        Ok((
            LossTerms::from_sums(pm, col, self.batch, self.n_points, &self.opts),
            grads,
        ))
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
            LossParams,
            "LossParams",
            &[SDF_COMMON, COMMON, GRAD],
            [
                batch,
                n_points,
                n_frames,
                max_prims,
                n_vars,
                margin,
                w_pm,
                w_col,
                straight_through,
                dof,
                lo,
                hi,
                axes,
                children
            ]
        );
    }
}
