//! The token constants of MπFormer's training model: the token-type
//! embeddings, the action token, the joint embedder's bias and Wᵀ, packed
//! into the 3 + dof rows the token kernels read (`pack`), and their gradients
//! unpacked from those rows' gradient after the backward (`unpack`), by
//! `shaders/token_params.wgsl` and its host twins below.

use crate::error::Result;
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::mpiformer::transpose;
use crate::model::weights::MpiFormerWeights;
use crate::ops::tokens::token_constant_rows;

/// The parameters behind the token constants, their gradients, the packed
/// constants and the packed constants' gradient, with the two dispatches.
pub(super) struct TokenParams {
    /// Token types [3, d], action token [d], joint bias [d], joint Wᵀ [dof, d].
    pub params: [GpuTensor<f32>; 4],
    pub grads: [GpuTensor<f32>; 4],
    /// The packed rows the token kernels read, and their gradient.
    pub consts: GpuTensor<f32>,
    pub dconsts: GpuTensor<f32>,
    pack: Dispatch,
    unpack: Dispatch,
    _params: crate::gpu::Buffer,
}

impl TokenParams {
    pub fn new(gpu: &Gpu, w: &MpiFormerWeights) -> Result<Self> {
        let (d, dof) = (w.config.d_model, w.config.dof);
        let rows = token_constant_rows(dof);
        let up = |name: &str, data: &[f32]| gpu.tensor(name, &[data.len()], data);
        let params = [
            up("token types", w.get("token_type_embedding.weight"))?,
            up("action token", w.get("action_tokens"))?,
            up("joint bias", w.get("feature_embedder.bias"))?,
            up(
                "joint Wᵀ",
                &transpose(w.get("feature_embedder.weight"), d, dof),
            )?,
        ];
        let grads = [
            gpu.zeros::<f32>("d token types", &[3 * d]),
            gpu.zeros::<f32>("d action token", &[d]),
            gpu.zeros::<f32>("d joint bias", &[d]),
            gpu.zeros::<f32>("d joint Wᵀ", &[dof * d]),
        ];
        let consts = gpu.zeros::<f32>("token constants", &[rows * d]);
        let dconsts = gpu.zeros::<f32>("d token constants", &[rows * d]);
        let uniform = crate::gpu::uniform(gpu, "token params", &[d as u32, rows as u32, 0, 0]);
        // Both entries bind the same eleven buffers (token_params.wgsl).
        let buffers = [
            params[0].buffer(),
            params[1].buffer(),
            params[2].buffer(),
            params[3].buffer(),
            consts.buffer(),
            dconsts.buffer(),
            grads[0].buffer(),
            grads[1].buffer(),
            grads[2].buffer(),
            grads[3].buffer(),
            &uniform,
        ];
        let grid = [crate::gpu::groups_for(d, 64), rows as u32, 1];
        let entries = crate::gpu::SharedBindings {
            sources: &[TOKEN_PARAMS],
            access: &TOKEN_PARAMS_ACCESS,
            host_for: token_params_host,
            buffers: &buffers,
        };
        let pack = entries.dispatch(gpu, "pack_token_constants", grid)?;
        let unpack = entries.dispatch(gpu, "unpack_token_grads", grid)?;
        Ok(TokenParams {
            params,
            grads,
            consts,
            dconsts,
            pack,
            unpack,
            _params: uniform,
        })
    }

    /// The parameters into the packed rows (before the forward).
    pub fn record_pack(&self, rec: &mut Recorder) {
        rec.dispatch(&self.pack);
    }

    /// The packed rows' gradient into the parameters' (after the backward).
    pub fn record_unpack(&self, rec: &mut Recorder) {
        rec.dispatch(&self.unpack);
    }
}

const TOKEN_PARAMS: &str = include_str!("../../../shaders/token_params.wgsl");
const TOKEN_PARAMS_ACCESS: [crate::gpu::Access; 11] = {
    let mut a = [crate::gpu::Access::ReadWrite; 11];
    a[10] = crate::gpu::Access::Uniform;
    a
};

/// The host version of a `token_params.wgsl` entry.
fn token_params_host(entry: &str) -> crate::gpu::host::HostFn {
    match entry {
        "pack_token_constants" => host_pack_token_constants,
        "unpack_token_grads" => host_unpack_token_grads,
        _ => crate::gpu::host::no_host_kernel,
    }
}

/// The (channels, rows) a token-params grid covers: c < d, r < 3 + dof.
fn token_params_extent(call: &crate::gpu::HostCall<'_>) -> (usize, usize) {
    let [d, rows, _, _] = call.params::<[u32; 4]>(10);
    let [gx, gy, _] = call.workgroups();
    (
        (d as usize).min(gx as usize * 64),
        (gy as usize).min(rows as usize),
    )
}

/// Small ((3 + dof) × d): serial row copies.
fn host_pack_token_constants(call: &crate::gpu::HostCall<'_>) {
    let d = call.params::<[u32; 4]>(10)[0] as usize;
    let (w, rows) = token_params_extent(call);
    let types = &*call.output::<f32>(0);
    let action = &*call.output::<f32>(1);
    let joint_b = &*call.output::<f32>(2);
    let joint_wt = &*call.output::<f32>(3);
    let consts = call.output::<f32>(4);
    for r in 0..rows {
        let dst = &mut consts[r * d..r * d + w];
        match r {
            0 => dst.copy_from_slice(&types[..w]),
            1 | 2 => {
                let (a, t) = if r == 1 {
                    (&action[..w], &types[2 * d..2 * d + w])
                } else {
                    (&joint_b[..w], &types[d..d + w])
                };
                for ((o, &a), &t) in dst.iter_mut().zip(a).zip(t) {
                    *o = a + t;
                }
            }
            _ => dst.copy_from_slice(&joint_wt[(r - 3) * d..(r - 3) * d + w]),
        }
    }
}

fn host_unpack_token_grads(call: &crate::gpu::HostCall<'_>) {
    let d = call.params::<[u32; 4]>(10)[0] as usize;
    let (w, rows) = token_params_extent(call);
    let dconsts = &*call.output::<f32>(5);
    let dtypes = call.output::<f32>(6);
    let daction = call.output::<f32>(7);
    let djoint_b = call.output::<f32>(8);
    let djoint_wt = call.output::<f32>(9);
    for r in 0..rows {
        let g = &dconsts[r * d..r * d + w];
        match r {
            0 => dtypes[..w].copy_from_slice(g),
            1 => {
                dtypes[2 * d..2 * d + w].copy_from_slice(g);
                daction[..w].copy_from_slice(g);
            }
            2 => {
                dtypes[d..d + w].copy_from_slice(g);
                djoint_b[..w].copy_from_slice(g);
            }
            _ => djoint_wt[(r - 3) * d..(r - 3) * d + w].copy_from_slice(g),
        }
    }
}
