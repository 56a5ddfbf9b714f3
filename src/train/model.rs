//! What the training step needs of a model, so one trainer, one `avoid
//! train` and one checkpoint format serve MπFormer and MπNets: the input
//! and output tensors, the recorded forward and backward, the parameters
//! with their gradients, and the weights in the inference format.

use crate::error::Result;
use crate::gpu::{Gpu, GpuTensor, Recorder};
use crate::model::any::ModelWeights;
use crate::model::mpinets::forward::mpinets_limits;
use crate::robot::Robot;
use crate::train::mpiformer::MpiFormerTrain;
use crate::train::mpinets::MpiNetsTrain;

pub trait TrainModel {
    /// [B, N, 4] cloud (xyz, label) and [B, dof] normalised joints, written by the batch.
    fn cloud(&self) -> &GpuTensor<f32>;
    fn q(&self) -> &GpuTensor<f32>;
    /// [B, dof] Δq̃ and its gradient (written by the loss).
    fn delta(&self) -> &GpuTensor<f32>;
    fn ddelta(&self) -> &GpuTensor<f32>;
    /// Zeroes the gradients inside the step's recorder.
    fn record_zero_grads(&self, rec: &mut Recorder);
    /// This step's dropout masks (models without dropout ignore it).
    fn set_dropout_seed(&self, _gpu: &Gpu, _seed: u32) {}
    fn record_forward(&self, rec: &mut Recorder);
    fn record_backward(&self, rec: &mut Recorder);
    fn parameters(&self) -> Vec<(&GpuTensor<f32>, &GpuTensor<f32>)>;
    /// The current weights, as `avoid eval` loads them.
    fn weights(&self, gpu: &Gpu) -> Result<ModelWeights>;
}

impl TrainModel for MpiFormerTrain {
    fn cloud(&self) -> &GpuTensor<f32> {
        &self.cloud
    }
    fn q(&self) -> &GpuTensor<f32> {
        &self.q
    }
    fn delta(&self) -> &GpuTensor<f32> {
        &self.delta
    }
    fn ddelta(&self) -> &GpuTensor<f32> {
        &self.ddelta
    }
    fn record_zero_grads(&self, rec: &mut Recorder) {
        MpiFormerTrain::record_zero_grads(self, rec)
    }
    fn set_dropout_seed(&self, gpu: &Gpu, seed: u32) {
        MpiFormerTrain::set_dropout_seed(self, gpu, seed)
    }
    fn record_forward(&self, rec: &mut Recorder) {
        MpiFormerTrain::record_forward(self, rec)
    }
    fn record_backward(&self, rec: &mut Recorder) {
        MpiFormerTrain::record_backward(self, rec)
    }
    fn parameters(&self) -> Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> {
        MpiFormerTrain::parameters(self)
    }
    fn weights(&self, gpu: &Gpu) -> Result<ModelWeights> {
        MpiFormerTrain::weights(self, gpu).map(ModelWeights::MpiFormer)
    }
}

impl TrainModel for MpiNetsTrain {
    fn cloud(&self) -> &GpuTensor<f32> {
        &self.cloud
    }
    fn q(&self) -> &GpuTensor<f32> {
        &self.q
    }
    fn delta(&self) -> &GpuTensor<f32> {
        &self.delta
    }
    fn ddelta(&self) -> &GpuTensor<f32> {
        &self.ddelta
    }
    fn record_zero_grads(&self, rec: &mut Recorder) {
        MpiNetsTrain::record_zero_grads(self, rec)
    }
    fn record_forward(&self, rec: &mut Recorder) {
        MpiNetsTrain::record_forward(self, rec)
    }
    fn record_backward(&self, rec: &mut Recorder) {
        MpiNetsTrain::record_backward(self, rec)
    }
    fn parameters(&self) -> Vec<(&GpuTensor<f32>, &GpuTensor<f32>)> {
        MpiNetsTrain::parameters(self)
    }
    fn weights(&self, gpu: &Gpu) -> Result<ModelWeights> {
        MpiNetsTrain::weights(self, gpu).map(ModelWeights::MpiNets)
    }
}

/// The training model for `weights` at `batch`, and the robot its batches
/// and loss normalise joints with (MπNets: robofin v0.0.1's limits, joint 6
/// from 0.05).
pub fn build(
    gpu: &Gpu,
    weights: &ModelWeights,
    robot: &Robot,
    batch: usize,
    dropout: f64,
) -> Result<(Box<dyn TrainModel>, Robot)> {
    Ok(match weights {
        ModelWeights::MpiFormer(w) => (
            Box::new(MpiFormerTrain::new(gpu, w, batch, dropout)?),
            robot.clone(),
        ),
        ModelWeights::MpiNets(w) => {
            let mut r = robot.clone();
            r.real_limits = mpinets_limits(robot);
            (Box::new(MpiNetsTrain::new(gpu, w, batch)?), r)
        }
    })
}
