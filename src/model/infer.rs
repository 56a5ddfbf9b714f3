//! `avoid infer`: one step of either model on a saved observation holding the
//! official `forward` arguments, writing `delta_q` [B, dof] (normalised), so any
//! official batch can be checked against us directly. MπFormer:
//! `point_cloud` [B, N, 3], `point_cloud_labels` [B, N, 1] (0 robot, 1
//! obstacle, 2 target, as float), `q` [B, dof] normalised, `bounds` [2, 3].
//! MπNets: `xyz` [B, N, 4] (x, y, z, label) and `q` [B, dof] normalised with its
//! own limits. The weights file says which model it is.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::gpu::{Gpu, Readback, Recorder};
use crate::model::any::ModelWeights;
use crate::model::fps::FpsStart;
use crate::model::mpiformer::MpiFormer;
use crate::model::mpinets::{MpiNets, MpiNetsWeights};
use crate::model::weights::MpiFormerWeights;

fn fail(m: String) -> Error {
    Error::Format {
        what: "observation".into(),
        message: m,
    }
}

/// An input tensor by name: f32, with its shape checked by `check`.
fn input(
    st: &safetensors::SafeTensors,
    name: &str,
    check: impl Fn(&[usize]) -> bool,
    expected: &str,
) -> Result<(Vec<usize>, Vec<f32>)> {
    let t = st
        .tensor(name)
        .map_err(|_| fail(format!("missing key {name:?} ({expected})")))?;
    if t.dtype() != safetensors::Dtype::F32 || !check(t.shape()) {
        return Err(fail(format!(
            "{name} is {:?} {:?}; expected f32 {expected}",
            t.dtype(),
            t.shape()
        )));
    }
    let data: Vec<f32> = bytemuck::pod_collect_to_vec(t.data());
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(fail(format!(
            "{name} holds a non-finite value at element {i}"
        )));
    }
    Ok((t.shape().to_vec(), data))
}

/// Runs one step of either model; returns the output file's bytes. MπFormer's
/// FPS starts at `start` on every level (MπNets' always at index 0, as
/// pointnet2_ops).
pub fn infer(
    gpu: &Gpu,
    weights: &ModelWeights,
    observation: &[u8],
    start: FpsStart,
) -> Result<Vec<u8>> {
    match weights {
        ModelWeights::MpiFormer(w) => infer_mpiformer(gpu, w, observation, start),
        ModelWeights::MpiNets(w) => infer_mpinets(gpu, w, observation),
    }
}

/// MπNets' `forward(xyz [B, N, 4], q [B, dof])`.
fn infer_mpinets(gpu: &Gpu, weights: &MpiNetsWeights, observation: &[u8]) -> Result<Vec<u8>> {
    let st = crate::tensor_file::deserialize(observation).map_err(fail)?;
    let (shape, xyz) = input(
        &st,
        "xyz",
        |s| s.len() == 3 && s[2] == 4 && s[0] > 0,
        "[B, N, 4] (x, y, z, label)",
    )?;
    let (b, n) = (shape[0], shape[1]);
    let dof = weights.config.dof();
    let (_, q) = input(&st, "q", |s| s == [b, dof], &format!("[{b}, {dof}]"))?;
    let mut config = weights.config.clone();
    let fixed = config.robot_points + config.target_points;
    if n < fixed.max(config.sa_centres[0]) {
        return Err(fail(format!(
            "{n} points cannot hold the model's {} robot and {} target points and {} centres",
            config.robot_points, config.target_points, config.sa_centres[0]
        )));
    }
    config.obstacle_points = n - fixed;
    let w = MpiNetsWeights {
        config,
        tensors: weights.tensors.clone(),
    };
    let model = MpiNets::new(gpu, &w, b)?;
    gpu.write(&model.cloud, &xyz)?;
    gpu.write(&model.q, &q)?;
    run_and_write(gpu, &|rec| model.record(rec), &model.delta, b)
}

/// Records a forward, reads Δq̃ [B, dof] back and serialises it as `delta_q`.
fn run_and_write(
    gpu: &Gpu,
    record: &dyn Fn(&mut Recorder) -> Result<()>,
    delta: &crate::gpu::GpuTensor<f32>,
    b: usize,
) -> Result<Vec<u8>> {
    let mut rec = Recorder::new(gpu, "infer");
    record(&mut rec)?;
    let ticket = rec.read(delta);
    let delta = rec.run_and_read(&mut Readback::new())?.get(&ticket);
    let dof = delta.len() / b.max(1);
    Error::check_finite(
        "delta_q (batch row, joint)",
        &delta,
        dof,
        crate::error::NON_FINITE_HINT,
    )?;
    let view = safetensors::tensor::TensorView::new(
        safetensors::Dtype::F32,
        vec![b, dof],
        bytemuck::cast_slice(&delta),
    )
    .map_err(|e| fail(e.to_string()))?;
    let meta = HashMap::from([("source".to_string(), "avoid infer".to_string())]);
    safetensors::serialize([("delta_q", view)], Some(meta)).map_err(|e| fail(e.to_string()))
}

fn infer_mpiformer(
    gpu: &Gpu,
    weights: &MpiFormerWeights,
    observation: &[u8],
    start: FpsStart,
) -> Result<Vec<u8>> {
    let st = crate::tensor_file::deserialize(observation).map_err(fail)?;
    let (shape, cloud) = input(
        &st,
        "point_cloud",
        |s| s.len() == 3 && s[2] == 3 && s[0] > 0,
        "[B, N, 3]",
    )?;
    let (b, n) = (shape[0], shape[1]);
    let (_, labels) = input(
        &st,
        "point_cloud_labels",
        |s| s == [b, n, 1],
        &format!("[{b}, {n}, 1]"),
    )?;
    let dof = weights.config.dof;
    let (_, q) = input(&st, "q", |s| s == [b, dof], &format!("[{b}, {dof}]"))?;
    let (_, bounds) = input(&st, "bounds", |s| s == [2, 3], "[2, 3]")?;
    if let Some(c) = (0..3).find(|&c| bounds[3 + c] <= bounds[c]) {
        return Err(fail(format!(
            "bounds (rows: lower, upper corner) are empty along axis {}: lower {} is not below upper {}",
            ["x", "y", "z"][c],
            bounds[c],
            bounds[3 + c]
        )));
    }
    if let Some(i) = labels
        .iter()
        .position(|&l| l != 0.0 && l != 1.0 && l != 2.0)
    {
        return Err(fail(format!(
            "point_cloud_labels[{i}] is {}; labels are 0, 1 or 2",
            labels[i]
        )));
    }
    let mut config = weights.config.clone();
    if n < config.robot_points + config.target_points {
        return Err(fail(format!(
            "{n} points cannot hold the model's {} robot and {} target points",
            config.robot_points, config.target_points
        )));
    }
    // The cloud size is the caller's; only the robot block is fixed by the weights.
    config.obstacle_points = n - config.robot_points - config.target_points;
    let w = MpiFormerWeights {
        config,
        tensors: weights.tensors.clone(),
    };
    let model = MpiFormer::new(gpu, &w, b)?;
    model.sampling.set_start(gpu, start)?;
    let cloud4: Vec<f32> = (0..b * n)
        .flat_map(|i| [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2], labels[i]])
        .collect();
    gpu.write(&model.cloud, &cloud4)?;
    gpu.write(&model.q, &q)?;
    gpu.write(&model.bounds, &bounds)?;
    run_and_write(gpu, &|rec| model.record(rec), &model.delta, b)
}
