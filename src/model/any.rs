//! Either model's weights behind one type, chosen by the tensor names a
//! weights file holds, so one Policy API, one `avoid infer` and one rollout
//! engine serve MπFormer and MπNets alike.

use crate::error::Result;
use crate::gpu::Gpu;
use crate::model::mpiformer::MpiFormer;
use crate::model::mpinets::{weights::MARKER, MpiNets, MpiNetsWeights};
use crate::model::net::PolicyNet;
use crate::model::weights::MpiFormerWeights;

/// Weights that can build a network for a batch.
pub trait NetWeights {
    fn build(&self, gpu: &Gpu, batch: usize) -> Result<Box<dyn PolicyNet>>;
    fn robot_points(&self) -> usize;
    fn target_points(&self) -> usize;
    /// The arm's joints the network reads and writes.
    fn dof(&self) -> usize;
}

impl NetWeights for MpiFormerWeights {
    fn build(&self, gpu: &Gpu, batch: usize) -> Result<Box<dyn PolicyNet>> {
        Ok(Box::new(MpiFormer::new(gpu, self, batch)?))
    }
    fn robot_points(&self) -> usize {
        self.config.robot_points
    }
    fn target_points(&self) -> usize {
        self.config.target_points
    }
    fn dof(&self) -> usize {
        self.config.dof
    }
}

impl NetWeights for MpiNetsWeights {
    fn build(&self, gpu: &Gpu, batch: usize) -> Result<Box<dyn PolicyNet>> {
        Ok(Box::new(MpiNets::new(gpu, self, batch)?))
    }
    fn robot_points(&self) -> usize {
        self.config.robot_points
    }
    fn target_points(&self) -> usize {
        self.config.target_points
    }
    fn dof(&self) -> usize {
        self.config.dof()
    }
}

/// A weights file of either model.
#[derive(Clone, Debug)]
pub enum ModelWeights {
    MpiFormer(MpiFormerWeights),
    MpiNets(MpiNetsWeights),
}

impl ModelWeights {
    /// MπNets if the file has its tensors, else MπFormer (`heads` applies to
    /// MπFormer state dicts without a config).
    pub fn from_safetensors(bytes: &[u8], heads: Option<usize>) -> Result<Self> {
        let is_mpinets = safetensors::SafeTensors::deserialize(bytes)
            .map(|st| st.names().contains(&MARKER))
            .unwrap_or(false);
        Ok(if is_mpinets {
            ModelWeights::MpiNets(MpiNetsWeights::from_safetensors(bytes)?)
        } else {
            ModelWeights::MpiFormer(MpiFormerWeights::from_safetensors(bytes, heads)?)
        })
    }

    /// Obstacle points per cloud.
    pub fn obstacle_points(&self) -> usize {
        match self {
            ModelWeights::MpiFormer(w) => w.config.obstacle_points,
            ModelWeights::MpiNets(w) => w.config.obstacle_points,
        }
    }

    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        match self {
            ModelWeights::MpiFormer(w) => w.to_safetensors(),
            ModelWeights::MpiNets(w) => w.to_safetensors(),
        }
    }

    fn inner(&self) -> &dyn NetWeights {
        match self {
            ModelWeights::MpiFormer(w) => w,
            ModelWeights::MpiNets(w) => w,
        }
    }
}

impl NetWeights for ModelWeights {
    fn build(&self, gpu: &Gpu, batch: usize) -> Result<Box<dyn PolicyNet>> {
        self.inner().build(gpu, batch)
    }
    fn robot_points(&self) -> usize {
        self.inner().robot_points()
    }
    fn target_points(&self) -> usize {
        self.inner().target_points()
    }
    fn dof(&self) -> usize {
        self.inner().dof()
    }
}

impl<N: PolicyNet + ?Sized> PolicyNet for Box<N> {
    fn batch(&self) -> usize {
        (**self).batch()
    }
    fn layout(&self) -> crate::model::net::CloudLayout {
        (**self).layout()
    }
    fn cloud(&self) -> &crate::gpu::GpuTensor<f32> {
        (**self).cloud()
    }
    fn joints(&self) -> &crate::gpu::GpuTensor<f32> {
        (**self).joints()
    }
    fn delta(&self) -> &crate::gpu::GpuTensor<f32> {
        (**self).delta()
    }
    fn record(&self, rec: &mut crate::gpu::Recorder) -> Result<()> {
        (**self).record(rec)
    }
    fn limits(&self, robot: &crate::robot::Robot) -> crate::robot::JointLimits {
        (**self).limits(robot)
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn count_edges(&mut self, gpu: &crate::gpu::Gpu) -> Result<Vec<crate::model::sa::EdgeCount>> {
        (**self).count_edges(gpu)
    }
}
