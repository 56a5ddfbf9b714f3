//! Batched forward kinematics on the GPU (`shaders/fk.wgsl`,
//! `shaders/place_points.wgsl`): every frame of the chain for B configurations,
//! then points (robot cloud, spheres, gripper) placed on those frames, written
//! straight into the buffers later kernels read. `cpu` holds the twins.
//!
//! The chain reaches the GPU as a joint table built from the URDF; nothing
//! Panda-specific is in the kernels.

pub mod cpu;
mod host;

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use glam::DMat4;

use crate::error::{Error, Result};
use crate::gpu::{
    groups_for, strided_span, uniform, Access, Dispatch, Gpu, GpuTensor, Kernel, KernelDesc,
    Recorder,
};
use crate::robot::chain::JointKind;
use crate::robot::{PointSet, Robot, Sphere};

const FK: &str = include_str!("../../../shaders/fk.wgsl");
const PLACE: &str = include_str!("../../../shaders/place_points.wgsl");
const RW5: &[Access] = &[
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
    Access::Uniform,
];

/// Floats per stored pose: three rows of [R | t].
pub const POSE_FLOATS: usize = 12;

/// The `Joint` struct of fk.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct GpuJoint {
    origin: [[f32; 4]; 3],
    axis: [f32; 4],
    info: [u32; 4],
    extra: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct FkParams {
    batch: u32,
    n_frames: u32,
    n_vars: u32,
    root_frame: u32,
    joint_begin: u32,
    joint_end: u32,
    _pad: [u32; 2],
    root_offset: [[f32; 4]; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct PlaceParams {
    batch: u32,
    n_points: u32,
    n_frames: u32,
    out_offset: u32,
    out_stride: u32,
    _pad: [u32; 3],
}

/// A pose as the three f32 rows the kernels store.
pub fn pose_rows(m: DMat4) -> [[f32; 4]; 3] {
    let r = m.transpose().to_cols_array_2d();
    [0, 1, 2].map(|i| r[i].map(|v| v as f32))
}

/// The robot's chain, point sets and spheres uploaded once.
pub struct GpuRobot {
    robot: Robot,
    joints: GpuTensor<GpuJoint>,
    fk: Arc<Kernel>,
    place: Arc<Kernel>,
}

/// Local points (xyz, w) and their frames, resident on the GPU.
pub struct GpuPointSet {
    pub local: GpuTensor<f32>,
    pub frame_of: GpuTensor<u32>,
}

impl GpuPointSet {
    pub fn len(&self) -> usize {
        self.frame_of.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl GpuRobot {
    pub fn new(gpu: &Gpu, robot: &Robot) -> Result<Self> {
        let table: Vec<GpuJoint> = robot
            .chain
            .joints
            .iter()
            .map(|j| {
                let drive = j.drive.unwrap_or(crate::robot::chain::Drive {
                    variable: 0,
                    multiplier: 0.0,
                    offset: 0.0,
                });
                GpuJoint {
                    origin: pose_rows(j.origin),
                    axis: [
                        j.axis.x as f32,
                        j.axis.y as f32,
                        j.axis.z as f32,
                        drive.multiplier as f32,
                    ],
                    info: [
                        j.parent as u32,
                        j.child as u32,
                        match j.kind {
                            JointKind::Fixed => 0,
                            JointKind::Revolute => 1,
                            JointKind::Prismatic => 2,
                        },
                        drive.variable as u32,
                    ],
                    extra: [drive.offset as f32, 0.0, 0.0, 0.0],
                }
            })
            .collect();
        let joints = gpu.tensor("joint table", &[table.len()], &table)?;
        let fk = gpu.kernel(&KernelDesc::plain("fk_frames", &[FK], RW5, host::fk_frames))?;
        let place = gpu.kernel(&KernelDesc::plain(
            "place_points",
            &[PLACE],
            RW5,
            host::place_points,
        ))?;
        Ok(GpuRobot {
            robot: robot.clone(),
            joints,
            fk,
            place,
        })
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Uploads a point set; each point's w is `w` (the cloud label, say).
    pub fn upload_points(&self, gpu: &Gpu, set: &PointSet, w: f32) -> Result<GpuPointSet> {
        let local: Vec<f32> = set
            .points
            .iter()
            .flat_map(|p| [p[0], p[1], p[2], w])
            .collect();
        let frames = set.frames(&self.robot.chain)?;
        Ok(GpuPointSet {
            local: gpu.tensor("local points", &[set.len(), 4], &local)?,
            frame_of: gpu.tensor("point frames", &[set.len()], &frames)?,
        })
    }

    /// Uploads a point set of the gripper (finger opening fixed) expressed in
    /// the target frame, every point on frame 0: placed on a batch of target
    /// poses ([`GpuRobot::place_on_poses`]) they are the gripper at each target,
    /// with no FK pass.
    pub fn upload_points_at_target(
        &self,
        gpu: &Gpu,
        set: &PointSet,
        w: f32,
    ) -> Result<GpuPointSet> {
        let frames = self.robot.gripper_fk(DMat4::IDENTITY);
        let frame_of = set.frames(&self.robot.chain)?;
        let local: Vec<f32> = set
            .points
            .iter()
            .zip(&frame_of)
            .flat_map(|(p, &f)| {
                let v = frames[f as usize].transform_point3(glam::DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                ));
                [v.x as f32, v.y as f32, v.z as f32, w]
            })
            .collect();
        Ok(GpuPointSet {
            local: gpu.tensor("points at target", &[set.len(), 4], &local)?,
            frame_of: gpu.zeros::<u32>("target frame", &[set.len()]),
        })
    }

    /// Uploads spheres as points whose w is the radius.
    pub fn upload_spheres(&self, gpu: &Gpu, spheres: &[Sphere]) -> Result<GpuPointSet> {
        let local: Vec<f32> = spheres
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
        let frames: Vec<u32> = spheres.iter().map(|s| s.frame as u32).collect();
        Ok(GpuPointSet {
            local: gpu.tensor("local spheres", &[spheres.len(), 4], &local)?,
            frame_of: gpu.tensor("sphere frames", &[spheres.len()], &frames)?,
        })
    }

    /// FK of the whole arm for `batch` configurations (base at each root pose).
    pub fn arm_fk(&self, gpu: &Gpu, batch: usize) -> Result<FkStep> {
        let r = &self.robot;
        FkStep::new(gpu, self, batch, r.base, DMat4::IDENTITY)
    }

    /// FK of the gripper subtree, placed so its target frame is at each root pose
    /// (for the gripper points at the target).
    pub fn gripper_fk(&self, gpu: &Gpu, batch: usize) -> Result<FkStep> {
        let r = &self.robot;
        let offset = r.gripper_root_pose(DMat4::IDENTITY);
        FkStep::new(gpu, self, batch, r.gripper_root, offset)
    }

    /// Places `points` on `fk`'s frames into `out` (vec4 elements): point i of
    /// configuration b goes to element `offset + b·stride + i`.
    pub fn place(
        &self,
        gpu: &Gpu,
        fk: &FkStep,
        points: &GpuPointSet,
        out: &GpuTensor<f32>,
        offset: usize,
        stride: usize,
    ) -> Result<Dispatch> {
        let n_frames = self.robot.chain.frames.len();
        self.place_on(
            gpu, &fk.frames, fk.batch, n_frames, points, out, offset, stride,
        )
    }

    /// Places points whose frame is 0 (see [`GpuRobot::upload_points_at_target`])
    /// on one pose per example, `poses` [B, 12] (rows of [R | t], as `pose_rows`).
    pub fn place_on_poses(
        &self,
        gpu: &Gpu,
        poses: &GpuTensor<f32>,
        points: &GpuPointSet,
        out: &GpuTensor<f32>,
        offset: usize,
        stride: usize,
    ) -> Result<Dispatch> {
        let batch = poses.len() / POSE_FLOATS;
        if batch == 0 || poses.len() != batch * POSE_FLOATS {
            return Err(Error::shape(
                "poses to place on",
                format!("B × {POSE_FLOATS} floats"),
                poses.len(),
            ));
        }
        self.place_on(gpu, poses, batch, 1, points, out, offset, stride)
    }

    #[allow(clippy::too_many_arguments)]
    fn place_on(
        &self,
        gpu: &Gpu,
        frames: &GpuTensor<f32>,
        batch: usize,
        n_frames: usize,
        points: &GpuPointSet,
        out: &GpuTensor<f32>,
        offset: usize,
        stride: usize,
    ) -> Result<Dispatch> {
        let n = points.len();
        let need = strided_span(batch, n, offset, stride);
        if out.len() < need * 4 {
            return Err(Error::shape(
                format!("point output {}", out.label()),
                format!("at least {} vec4 elements", need),
                out.len() / 4,
            ));
        }
        if stride < n && batch > 1 {
            return Err(Error::invalid(
                "point output stride",
                format!("{stride} is less than the {n} points per configuration"),
            ));
        }
        let params = uniform(
            gpu,
            "place params",
            &PlaceParams {
                batch: batch as u32,
                n_points: n as u32,
                n_frames: n_frames as u32,
                out_offset: offset as u32,
                out_stride: stride as u32,
                _pad: [0; 3],
            },
        );
        self.place.dispatch(
            gpu,
            format!("place_points ({n} points)"),
            &[
                points.local.buffer(),
                points.frame_of.buffer(),
                frames.buffer(),
                out.buffer(),
                &params,
            ],
            [groups_for(n, 64), batch as u32, 1],
        )
    }
}

/// One FK pass over a batch: its inputs (variables, root poses), its output
/// frames and the bound dispatch. Allocated once per batch size.
pub struct FkStep {
    pub batch: usize,
    /// [B, n_vars]: arm joints then the locked joints.
    pub vars: GpuTensor<f32>,
    /// [B, 12]: a root pose per configuration (identity for a fixed base).
    pub roots: GpuTensor<f32>,
    /// [B, n_frames, 12].
    pub frames: GpuTensor<f32>,
    n_vars: usize,
    dof: usize,
    /// The locked joints' values (the Panda's finger opening).
    locked: Vec<f32>,
    dispatch: Dispatch,
}

impl FkStep {
    fn new(
        gpu: &Gpu,
        robot: &GpuRobot,
        batch: usize,
        root: usize,
        root_offset: DMat4,
    ) -> Result<Self> {
        if batch == 0 {
            return Err(Error::invalid("FK batch", "must be at least 1"));
        }
        let r = &robot.robot;
        let n_frames = r.chain.frames.len();
        let n_vars = r.chain.variables.len();
        let joints = r.chain.subtree(root);
        let vars = gpu.zeros::<f32>("fk vars", &[batch, n_vars]);
        let identity: Vec<f32> = (0..batch)
            .flat_map(|_| pose_rows(DMat4::IDENTITY).concat())
            .collect();
        let roots = gpu.tensor("fk roots", &[batch, POSE_FLOATS], &identity)?;
        let frames = gpu.zeros::<f32>("fk frames", &[batch, n_frames, POSE_FLOATS]);
        let params = uniform(
            gpu,
            "fk params",
            &FkParams {
                batch: batch as u32,
                n_frames: n_frames as u32,
                n_vars: n_vars as u32,
                root_frame: root as u32,
                joint_begin: joints.start as u32,
                joint_end: joints.end as u32,
                _pad: [0; 2],
                root_offset: pose_rows(root_offset),
            },
        );
        let dispatch = robot.fk.dispatch(
            gpu,
            "fk_frames",
            &[
                robot.joints.buffer(),
                vars.buffer(),
                roots.buffer(),
                frames.buffer(),
                &params,
            ],
            [groups_for(batch, 64), 1, 1],
        )?;
        Ok(FkStep {
            batch,
            vars,
            roots,
            frames,
            n_vars,
            dof: r.dof(),
            locked: r.locked.iter().map(|&v| v as f32).collect(),
            dispatch,
        })
    }

    /// Writes B arm configurations (radians, `dof` each, flat) plus the locked joints.
    pub fn set_configurations(&self, gpu: &Gpu, q: &[f32]) -> Result<()> {
        if q.len() != self.batch * self.dof {
            return Err(Error::shape(
                "FK configurations",
                format!("{} × {} joints", self.batch, self.dof),
                q.len(),
            ));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "FK configurations",
                format!("element {i} is {}", q[i]),
            ));
        }
        let mut vars = vec![0.0f32; self.batch * self.n_vars];
        for b in 0..self.batch {
            vars[b * self.n_vars..b * self.n_vars + self.dof]
                .copy_from_slice(&q[b * self.dof..(b + 1) * self.dof]);
            for (v, &value) in (self.dof..self.n_vars).zip(&self.locked) {
                vars[b * self.n_vars + v] = value;
            }
        }
        gpu.write(&self.vars, &vars)
    }

    /// Writes B root poses (the base pose, or the target pose for the gripper).
    pub fn set_roots(&self, gpu: &Gpu, poses: &[DMat4]) -> Result<()> {
        if poses.len() != self.batch {
            return Err(Error::shape("FK root poses", self.batch, poses.len()));
        }
        let flat: Vec<f32> = poses.iter().flat_map(|p| pose_rows(*p).concat()).collect();
        gpu.write(&self.roots, &flat)
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.dispatch);
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(GpuJoint, "Joint", &[FK], [origin => ["origin0", "origin1", "origin2"], axis, info, extra]);
        assert_mirrors_wgsl!(FkParams, "FkParams", &[FK], [batch, n_frames, n_vars, root_frame, joint_begin, joint_end, root_offset => ["root_offset0", "root_offset1", "root_offset2"]]);
        assert_mirrors_wgsl!(
            PlaceParams,
            "PlaceParams",
            &[PLACE],
            [batch, n_points, n_frames, out_offset, out_stride]
        );
    }
}
