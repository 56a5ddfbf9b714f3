//! What a rollout needs of a policy network on the GPU, so MπFormer and
//! MπNets plug into the same loop: its input cloud, its joint input, its
//! output Δq̃ and a way to record one forward.

use crate::error::Result;
use crate::gpu::{GpuTensor, Recorder};
use crate::robot::{JointLimits, Robot};

/// Where each kind of point sits in a network's input cloud (per example:
/// robot points, then obstacle points, then target points).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CloudLayout {
    pub robot: usize,
    pub obstacles: usize,
    pub target: usize,
}

impl CloudLayout {
    pub fn points(&self) -> usize {
        self.robot + self.obstacles + self.target
    }
    /// First slot of the obstacle block.
    pub fn obstacle_offset(&self) -> usize {
        self.robot
    }
    /// First slot of the target block.
    pub fn target_offset(&self) -> usize {
        self.robot + self.obstacles
    }
}

pub trait PolicyNet: Send {
    fn batch(&self) -> usize;
    fn layout(&self) -> CloudLayout;
    /// [B, N, 4]: xyz and the label (0 robot, 1 obstacle, 2 target) as w.
    fn cloud(&self) -> &GpuTensor<f32>;
    /// [B, dof] normalised joints in.
    fn joints(&self) -> &GpuTensor<f32>;
    /// [B, dof] normalised Δq̃ out.
    fn delta(&self) -> &GpuTensor<f32>;
    /// The arm's joints it reads and writes (the width of `joints` and `delta`).
    fn dof(&self) -> usize {
        self.delta().len() / self.batch().max(1)
    }
    /// Records one forward reading `cloud` and `joints`, writing `delta`.
    fn record(&self, rec: &mut Recorder) -> Result<()>;
    /// The limits its joints are normalised with (MπFormer: the robot's Real
    /// limits; MπNets: robofin v0.0.1's, joint 6 from 0.05).
    fn limits(&self, robot: &Robot) -> JointLimits {
        robot.real_limits.clone()
    }
    /// What it is, for reports.
    fn describe(&self) -> String;
    /// Its set-abstraction layers' edges in the step last run, which their
    /// GEMMs then count FLOPs at (`SaLayer::count_edges`; benchmarks: the
    /// packed edges depend on the cloud).
    fn count_edges(&mut self, _gpu: &crate::gpu::Gpu) -> Result<Vec<crate::model::sa::EdgeCount>> {
        Ok(Vec::new())
    }
}
