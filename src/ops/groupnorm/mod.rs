//! GroupNorm over the channels of each row, with an optional LeakyReLU after
//! it (`shaders/groupnorm.wgsl`; MπNets' fc layers), its host version and its
//! CPU twin; the backward is `backward.rs`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::gemm::Activation;
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub mod backward;

const SRC: &str = include_str!("../../../shaders/groupnorm.wgsl");
/// The parameters and group statistics both GroupNorm files use.
pub const COMMON: &str = include_str!("../../../shaders/groupnorm_common.wgsl");

/// torch.nn.GroupNorm's default.
pub const GROUP_NORM_EPS: f32 = 1e-5;

/// GroupNormParams of groupnorm_common.wgsl, for the forward and the backward.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Params {
    rows: u32,
    channels: u32,
    groups: u32,
    act: u32,
    eps: f32,
    _pad: [u32; 3],
}

/// The shape of one GroupNorm: `rows` rows of `channels` in `groups`, then `activation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupNormShape {
    pub rows: usize,
    pub channels: usize,
    pub groups: usize,
    /// `None` or `LeakyRelu`.
    pub activation: Activation,
}

/// Binds `out = act(GroupNorm(x) · γ + β)` over [rows, channels] (`out` may not be `x`).
pub fn group_norm(
    gpu: &Gpu,
    x: &GpuTensor<f32>,
    s: GroupNormShape,
    gamma: &GpuTensor<f32>,
    beta: &GpuTensor<f32>,
    out: &GpuTensor<f32>,
) -> Result<Dispatch> {
    if s.groups == 0 || !s.channels.is_multiple_of(s.groups) {
        return Err(Error::invalid(
            "GroupNorm",
            format!(
                "{} channels do not split into {} groups",
                s.channels, s.groups
            ),
        ));
    }
    let act = match s.activation {
        Activation::None => 0,
        Activation::LeakyRelu => 1,
        other => {
            return Err(Error::invalid(
                "GroupNorm activation",
                format!("{other:?} is not supported"),
            ))
        }
    };
    let n = s.rows * s.channels;
    if x.len() < n || out.len() < n || gamma.len() != s.channels || beta.len() != s.channels {
        return Err(Error::shape(
            "GroupNorm buffers",
            format!(
                "{} × {} in and out, {} γ and β",
                s.rows, s.channels, s.channels
            ),
            format!(
                "{} / {} / {} / {}",
                x.len(),
                out.len(),
                gamma.len(),
                beta.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "group_norm",
        &[COMMON, SRC],
        &[
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::Uniform,
        ],
        host::group_norm,
    ))?;
    let params = uniform(
        gpu,
        "group norm params",
        &Params {
            rows: s.rows as u32,
            channels: s.channels as u32,
            groups: s.groups as u32,
            act,
            eps: GROUP_NORM_EPS,
            _pad: [0; 3],
        },
    );
    kernel.dispatch(
        gpu,
        "group_norm",
        &[
            x.buffer(),
            gamma.buffer(),
            beta.buffer(),
            out.buffer(),
            &params,
        ],
        [groups_for(s.groups, 64), s.rows as u32, 1],
    )
}

mod host {
    use rayon::prelude::*;

    use super::Params;
    use crate::gpu::host::lanes::sum_of as sum;
    use crate::gpu::HostCall;

    /// Below this many floats a call runs on the calling thread.
    const PARALLEL_FROM: usize = 1 << 15;

    /// `group_norm`: one row per task, each group's μ and 1/√(σ² + eps) in two passes.
    pub(super) fn group_norm(call: &HostCall<'_>) {
        let p: Params = call.params(4);
        let x = call.input::<f32>(0);
        let gamma = call.input::<f32>(1);
        let beta = call.input::<f32>(2);
        let out = call.output::<f32>(3);
        let [gx, gy, _] = call.workgroups();
        let (c, groups) = (p.channels as usize, p.groups as usize);
        let rows = p.rows.min(gy) as usize;
        if groups == 0 || c == 0 || rows == 0 {
            return;
        }
        let width = c / groups;
        // gid.x = g: the grid covers groups_for(groups, 64)·64 of them.
        let live = groups.min(gx as usize * 64);
        let (leaky, eps) = (p.act == 1, p.eps);
        let row = |(b, o): (usize, &mut [f32])| {
            for g in 0..live {
                let first = g * width;
                let v = &x[b * c + first..b * c + first + width];
                let mean = sum(v, |a| a) / width as f32;
                let inv = 1.0 / (sum(v, |a| (a - mean) * (a - mean)) / width as f32 + eps).sqrt();
                let (ga, be) = (&gamma[first..first + width], &beta[first..first + width]);
                let o = &mut o[first..first + width];
                for i in 0..width {
                    let y = (v[i] - mean) * inv * ga[i] + be[i];
                    o[i] = if leaky && y < 0.0 { y * 0.01 } else { y };
                }
            }
        };
        let out = &mut out[..rows * c];
        if out.len() >= PARALLEL_FROM && rows > 1 {
            out.par_chunks_mut(c).enumerate().for_each(row);
        } else {
            out.chunks_mut(c).enumerate().for_each(row);
        }
    }
}

pub mod cpu {
    use super::{GroupNormShape, GROUP_NORM_EPS};
    use crate::gpu::gemm::cpu::activate;

    /// The twin of `group_norm`, in f64.
    pub fn group_norm(x: &[f32], s: GroupNormShape, gamma: &[f32], beta: &[f32]) -> Vec<f32> {
        let width = s.channels / s.groups;
        let mut out = vec![0.0f32; s.rows * s.channels];
        for b in 0..s.rows {
            for g in 0..s.groups {
                let first = b * s.channels + g * width;
                let v: Vec<f64> = x[first..first + width].iter().map(|&v| v as f64).collect();
                let mean = v.iter().sum::<f64>() / width as f64;
                let var = v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / width as f64;
                let inv = 1.0 / (var + GROUP_NORM_EPS as f64).sqrt();
                for (i, a) in v.iter().enumerate() {
                    let c = g * width + i;
                    let y = (a - mean) * inv * gamma[c] as f64 + beta[c] as f64;
                    out[first + i] = activate(y, s.activation) as f32;
                }
            }
        }
        out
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
            Params,
            "GroupNormParams",
            &[COMMON, SRC],
            [rows, channels, groups, act, eps]
        );
    }
}
