//! The control-loop API: one observation in, one joint delta out.
//!
//! `Policy::new` allocates everything once for a batch size. `step` writes the
//! configurations, target poses and obstacle points, records FK and placement
//! (robot points at q into slots 0..R of the cloud, gripper points on the
//! target pose into the last slots), the whole MπFormer forward, and the read of Δq̃ into one
//! encoder, submits once and maps once. Radians in, radians out: joints are
//! normalised with the Real limits inside.

use glam::DMat4;

use crate::error::{Error, Result};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Readback, Recorder};
use crate::model::any::NetWeights;
use crate::model::net::PolicyNet;
use crate::robot::kinematics::{pose_rows, FkStep, GpuPointSet, GpuRobot, POSE_FLOATS};
use crate::robot::pose::check_rigid;
use crate::robot::JointLimits;
use crate::robot::Robot;

/// What the policy sees for one problem.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// Joint angles, radians.
    pub q: &'a [f64],
    /// World ← target frame (right_gripper) pose.
    pub target: DMat4,
    /// Obstacle surface points, exactly the model's obstacle count.
    pub obstacle_points: &'a [[f32; 3]],
}

#[derive(Clone, Debug, PartialEq)]
pub struct JointDelta {
    /// The model's output Δq̃ (normalised).
    pub delta_normalized: Vec<f64>,
    /// q for the next step: unnormalise(clamp(q̃ + Δq̃, −1, 1)), radians.
    pub next_q: Vec<f64>,
    /// next_q − q, radians.
    pub delta: Vec<f64>,
}

pub struct Policy {
    /// The network (MπFormer or MπNets).
    pub net: Box<dyn PolicyNet>,
    /// The network's normalisation limits.
    limits: JointLimits,
    gpu_robot: GpuRobot,
    arm: FkStep,
    /// [B, 12]: the target poses the gripper points are placed on.
    targets: GpuTensor<f32>,
    _points: (GpuPointSet, GpuPointSet),
    place: (Dispatch, Dispatch),
    readback: Readback,
}

pub use crate::error::NON_FINITE_HINT;

/// Checks one input of a policy step or rollout (`what` names it): a
/// configuration inside `limits`, a rigid target pose, exactly `obstacles`
/// finite obstacle points.
pub fn check_input(
    what: &str,
    q: &[f64],
    target: DMat4,
    obstacle_points: &[[f32; 3]],
    obstacles: usize,
    limits: &JointLimits,
) -> Result<()> {
    limits.check(q)?;
    if !limits.contains(q) {
        return Err(Error::invalid(
            format!("{what} configuration"),
            format!("{q:?} is outside the joint limits"),
        ));
    }
    check_rigid(target, &format!("{what} target pose"))?;
    if obstacle_points.len() != obstacles {
        return Err(Error::shape(
            format!("{what} obstacle points"),
            obstacles,
            obstacle_points.len(),
        ));
    }
    if let Some(p) = obstacle_points
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(Error::invalid(
            format!("{what} obstacle points"),
            format!("point {p} is not finite"),
        ));
    }
    Ok(())
}

/// Refuses a model whose joint width is not the robot's arm.
pub fn check_model_dof(model_dof: usize, robot: &Robot) -> Result<()> {
    crate::robot::check_dof("robot", robot.dof())?;
    if model_dof == robot.dof() {
        Ok(())
    } else {
        Err(Error::shape(
            "the policy's joints against the robot",
            format!("the robot's {} arm joints", robot.dof()),
            format!("a model of {model_dof} joints"),
        ))
    }
}

impl Policy {
    /// A policy of either model (`MpiFormerWeights`, `MpiNetsWeights` or `ModelWeights`).
    pub fn new(gpu: &Gpu, weights: &dyn NetWeights, robot: &Robot, batch: usize) -> Result<Self> {
        let (rp, gp) = (robot.points.robot.len(), robot.points.gripper.len());
        if rp != weights.robot_points() || gp != weights.target_points() {
            return Err(Error::invalid(
                "policy",
                format!(
                    "the model expects {} robot and {} target points; the robot has {rp} and {gp}",
                    weights.robot_points(),
                    weights.target_points()
                ),
            ));
        }
        let model = weights.build(gpu, batch)?;
        check_model_dof(model.dof(), robot)?;
        let layout = model.layout();
        let gpu_robot = GpuRobot::new(gpu, robot)?;
        let arm = gpu_robot.arm_fk(gpu, batch)?;
        // The gripper at the target is rigid (its finger opening is fixed):
        // its points live in the target frame and go straight onto the pose.
        let targets = gpu.zeros::<f32>("target poses", &[batch, POSE_FLOATS]);
        let robot_pts = gpu_robot.upload_points(gpu, &robot.points.robot, 0.0)?;
        let gripper_pts = gpu_robot.upload_points_at_target(gpu, &robot.points.gripper, 2.0)?;
        let n = layout.points();
        let place_robot = gpu_robot.place(gpu, &arm, &robot_pts, model.cloud(), 0, n)?;
        let place_gripper = gpu_robot.place_on_poses(
            gpu,
            &targets,
            &gripper_pts,
            model.cloud(),
            layout.target_offset(),
            n,
        )?;
        Ok(Policy {
            limits: model.limits(robot),
            net: model,
            gpu_robot,
            arm,
            targets,
            _points: (robot_pts, gripper_pts),
            place: (place_robot, place_gripper),
            readback: Readback::new(),
        })
    }

    pub fn batch(&self) -> usize {
        self.net.batch()
    }

    pub fn gpu_robot(&self) -> &GpuRobot {
        &self.gpu_robot
    }

    /// One step of a batch-1 policy from a real depth frame: `observer` turns
    /// the frame (taken at `q`) into the obstacle points, robot cut out.
    pub fn step_depth(
        &mut self,
        gpu: &Gpu,
        observer: &mut crate::perception::depth::DepthObserver,
        q: &[f64],
        target: DMat4,
        frame: (DMat4, &[f32]),
    ) -> Result<JointDelta> {
        if self.batch() != 1 {
            return Err(Error::invalid("step_depth", "needs a batch-1 policy"));
        }
        let (camera, depth) = frame;
        let points = observer.observe(
            gpu,
            crate::perception::depth::CameraFrame { camera, depth, q },
        )?;
        let obs = [Observation {
            q,
            target,
            obstacle_points: &points,
        }];
        Ok(self.step(gpu, &obs)?.remove(0))
    }

    /// One policy step for `batch` observations: one submit, one readback.
    pub fn step(&mut self, gpu: &Gpu, obs: &[Observation]) -> Result<Vec<JointDelta>> {
        let layout = self.net.layout();
        let b = self.net.batch();
        if obs.len() != b {
            return Err(Error::shape("observations", b, obs.len()));
        }
        let limits = &self.limits;
        let dof = self.net.dof();
        let mut q32 = Vec::with_capacity(b * dof);
        let mut qn = Vec::with_capacity(b * dof);
        let mut targets = Vec::with_capacity(b);
        for (i, o) in obs.iter().enumerate() {
            check_input(
                &format!("observation {i}"),
                o.q,
                o.target,
                o.obstacle_points,
                layout.obstacles,
                limits,
            )?;
            q32.extend(o.q.iter().map(|&v| v as f32));
            qn.extend(limits.clamp_and_normalize(o.q)?.iter().map(|&v| v as f32));
            targets.push(o.target);
        }
        self.arm.set_configurations(gpu, &q32)?;
        let poses: Vec<f32> = targets
            .iter()
            .flat_map(|p| pose_rows(*p).concat())
            .collect();
        gpu.write(&self.targets, &poses)?;
        gpu.write(self.net.joints(), &qn)?;
        let n = layout.points();
        for (i, o) in obs.iter().enumerate() {
            let pts: Vec<f32> = o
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

        let mut rec = Recorder::new(gpu, "policy step");
        self.arm.record(&mut rec);
        rec.dispatch(&self.place.0);
        rec.dispatch(&self.place.1);
        self.net.record(&mut rec)?;
        let ticket = rec.read(self.net.delta());
        let delta = rec.run_and_read(&mut self.readback)?.get(&ticket);
        // Δq is read back anyway: checking its dof·B values here costs nothing
        // and no controller ever acts on a NaN.
        Error::check_finite(
            "the policy's Δq (observation, joint)",
            &delta,
            dof,
            NON_FINITE_HINT,
        )?;

        (0..b)
            .map(|i| {
                let dn: Vec<f64> = delta[i * dof..(i + 1) * dof]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                let next_n: Vec<f64> = (0..dof)
                    .map(|j| (qn[i * dof + j] as f64 + dn[j]).clamp(-1.0, 1.0))
                    .collect();
                let next_q = limits.unnormalize(&next_n)?;
                let delta = next_q.iter().zip(obs[i].q).map(|(a, b)| a - b).collect();
                Ok(JointDelta {
                    delta_normalized: dn,
                    next_q,
                    delta,
                })
            })
            .collect()
    }
}

/// `avoid infer` on a saved control-loop observation: `obstacle_points`
/// f32 [B, N, 3], `q` f64 [B, dof] (radians) and `target` f64 [B, 4, 4]
/// (world ← right_gripper, row-major) → the serialised step: `next_q`,
/// `delta` and `delta_normalized`, each f64 [B, dof]. The same `Policy::step`
/// a control loop (or the Python package) runs.
pub mod replay {
    use super::{Observation, Policy};
    use crate::error::{Error, Result};
    use crate::gpu::Gpu;
    use crate::model::any::ModelWeights;
    use crate::robot::Robot;

    /// Whether a file holds a control-loop observation (else the official forward arguments).
    pub fn is_step_observation(bytes: &[u8]) -> bool {
        safetensors::SafeTensors::deserialize(bytes)
            .map(|st| st.names().contains(&"obstacle_points"))
            .unwrap_or(false)
    }

    fn fail(m: String) -> Error {
        Error::Format {
            what: "step observation".into(),
            message: m,
        }
    }

    fn tensor<T: bytemuck::Pod>(
        st: &safetensors::SafeTensors,
        name: &str,
        dtype: safetensors::Dtype,
        shape: &dyn Fn(&[usize]) -> bool,
        expected: &str,
    ) -> Result<(Vec<usize>, Vec<T>)> {
        let t = st
            .tensor(name)
            .map_err(|_| fail(format!("missing key {name:?} ({expected})")))?;
        if t.dtype() != dtype || !shape(t.shape()) {
            return Err(fail(format!(
                "{name} is {:?} {:?}; expected {expected}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok((t.shape().to_vec(), bytemuck::pod_collect_to_vec(t.data())))
    }

    /// Runs the step; returns the output file's bytes.
    pub fn step_file(
        gpu: &Gpu,
        weights: &ModelWeights,
        robot: &Robot,
        bytes: &[u8],
    ) -> Result<Vec<u8>> {
        use safetensors::Dtype::{F32, F64};
        let st = crate::tensor_file::deserialize(bytes).map_err(fail)?;
        let n = weights.obstacle_points();
        let dof = robot.dof();
        let (shape, q) = tensor::<f64>(
            &st,
            "q",
            F64,
            &|s| s.len() == 2 && s[1] == dof && s[0] > 0,
            &format!("f64 [B, {dof}]"),
        )?;
        let b = shape[0];
        let (_, pts) = tensor::<f32>(
            &st,
            "obstacle_points",
            F32,
            &|s| s == [b, n, 3],
            &format!("f32 [{b}, {n}, 3]"),
        )?;
        let (_, target) = tensor::<f64>(
            &st,
            "target",
            F64,
            &|s| s == [b, 4, 4],
            &format!("f64 [{b}, 4, 4]"),
        )?;
        let robot =
            crate::observe::robot_for(robot, crate::model::any::NetWeights::robot_points(weights))?;
        let mut policy = Policy::new(gpu, weights, &robot, b)?;
        let pts: &[[f32; 3]] = bytemuck::cast_slice(&pts);
        let obs: Vec<Observation> = (0..b)
            .map(|i| Observation {
                q: &q[i * dof..(i + 1) * dof],
                target: glam::DMat4::from_cols_slice(&target[i * 16..(i + 1) * 16]).transpose(),
                obstacle_points: &pts[i * n..(i + 1) * n],
            })
            .collect();
        let out = policy.step(gpu, &obs)?;
        let cols = |f: &dyn Fn(&super::JointDelta) -> &Vec<f64>| -> Vec<f64> {
            out.iter().flat_map(|d| f(d).iter().copied()).collect()
        };
        let outputs = [
            ("next_q", cols(&|d| &d.next_q)),
            ("delta", cols(&|d| &d.delta)),
            ("delta_normalized", cols(&|d| &d.delta_normalized)),
        ];
        let views: Vec<(&str, safetensors::tensor::TensorView)> = outputs
            .iter()
            .map(|(name, v)| {
                safetensors::tensor::TensorView::new(F64, vec![b, dof], bytemuck::cast_slice(v))
                    .map(|t| (*name, t))
                    .map_err(|e| fail(e.to_string()))
            })
            .collect::<Result<_>>()?;
        let meta = std::collections::HashMap::from([(
            "source".to_string(),
            "avoid infer (policy step)".to_string(),
        )]);
        safetensors::serialize(views, Some(meta)).map_err(|e| fail(e.to_string()))
    }
}
