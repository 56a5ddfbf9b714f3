//! The set-abstraction edge kernels (`shaders/sa_*.wgsl`): edge_hidden (the
//! first Linear's position part per edge, over the per-source product, every
//! slot: training's layout) and its host version (`host.rs`); for inference
//! the packed forms that keep only the real edges (`packed.rs`); for
//! training the max-pool that keeps each maximum's edge (`pool_train.rs`)
//! and the edge stage's backward (`edges_backward.rs`). The layers are
//! assembled in `model::sa` and `train::sa`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::gemm::Activation;
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub mod edges_backward;
mod host;
pub mod packed;
mod packed_host;
pub mod pool_train;

const COMMON: &str = include_str!("../../../shaders/sa_common.wgsl");
const EDGES: &str = include_str!("../../../shaders/sa_edges.wgsl");

/// An unused slot of the ball query's neighbour lists.
pub const EMPTY: u32 = u32::MAX;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SaParams {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    /// First example of the dispatch (the edge stage runs in chunks).
    first: u32,
    /// Where the layer's block starts in the shared neighbour tensor.
    nbr_offset: u32,
    /// edge_hidden's activation: 0 ReLU, 1 LeakyReLU(0.01), 2 none.
    act: u32,
    /// The packed kernels: where the layer's block starts in the shared count tensor.
    count_offset: u32,
    _pad: [u32; 3],
}

/// Examples `first .. first + examples` of a batch whose examples have `n`
/// sources, `k` centres and `slots` neighbour slots: one chunk of the edge stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeChunk {
    pub n: usize,
    pub k: usize,
    pub slots: usize,
    pub first: usize,
    pub examples: usize,
    /// Where the layer's lists start in the neighbour tensor.
    pub nbr_offset: usize,
}

fn sa_params(
    gpu: &Gpu,
    c: EdgeChunk,
    width: usize,
    act: u32,
    count_offset: usize,
) -> crate::gpu::Buffer {
    let u = |v: usize| v as u32;
    uniform(
        gpu,
        "sa params",
        &SaParams {
            n: u(c.n),
            k: u(c.k),
            batch: u(c.examples),
            width: u(width),
            slots: u(c.slots),
            first: u(c.first),
            nbr_offset: u(c.nbr_offset),
            act,
            count_offset: u(count_offset),
            _pad: [0; 3],
        },
    )
}

/// edge_hidden's activation code (the WGSL's `act`).
fn act_code(act: Activation) -> Result<u32> {
    match act {
        Activation::Relu => Ok(0),
        Activation::LeakyRelu => Ok(1),
        // Training: the BatchNorm between the Linear and its activation cannot be folded.
        Activation::None => Ok(2),
        other => Err(Error::invalid(
            "edge_hidden activation",
            format!("{other:?} is not supported (ReLU, LeakyReLU or none)"),
        )),
    }
}

/// Binds edge_hidden for one chunk: `h` [examples·k·slots, width] from the
/// per-source product `src_part` [B·n, width], the sources `pos` [B·n, 4], the
/// `centres` [B·k, 4], `w_pos` [3, width] and the neighbour lists in `nbr`.
#[allow(clippy::too_many_arguments)]
pub fn edge_hidden(
    gpu: &Gpu,
    src_part: &GpuTensor<f32>,
    pos: &GpuTensor<f32>,
    centres: &GpuTensor<f32>,
    w_pos: &GpuTensor<f32>,
    nbr: &GpuTensor<u32>,
    c: EdgeChunk,
    act: Activation,
    h: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let width = w_pos.len() / 3;
    let act = act_code(act)?;
    let batch = c.first + c.examples;
    if !width.is_multiple_of(4)
        || w_pos.len() != 3 * width
        || src_part.len() < batch * c.n * width
        || pos.len() < batch * c.n * 4
        || centres.len() < batch * c.k * 4
        || nbr.len() < c.nbr_offset + batch * c.k * c.slots
        || h.len() < c.examples * c.k * c.slots * width
    {
        return Err(Error::shape(
            "edge_hidden buffers",
            format!("{c:?}, width {width} (a multiple of 4)"),
            format!(
                "{} / {} / {} / {} / {} / {}",
                src_part.len(),
                pos.len(),
                centres.len(),
                w_pos.len(),
                nbr.len(),
                h.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "edge_hidden",
        &[COMMON, EDGES],
        &[
            Access::Uniform,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
        ],
        host::edge_hidden,
    ))?;
    let params = sa_params(gpu, c, width, act, 0);
    kernel.dispatch(
        gpu,
        "sa edge_hidden",
        &[
            &params,
            src_part.buffer(),
            pos.buffer(),
            centres.buffer(),
            w_pos.buffer(),
            nbr.buffer(),
            h.buffer(),
        ],
        [
            groups_for(c.k * c.slots * width / 4, 64),
            c.examples as u32,
            1,
        ],
    )
}

/// The CPU twin of edge_hidden.
pub mod cpu {
    use super::{EdgeChunk, EMPTY};
    use crate::gpu::gemm::cpu::activate;
    use crate::gpu::gemm::Activation;

    /// edge_hidden for one chunk: relu(src_part[j] + (pos_j − pos_i)·W_pos), an
    /// empty slot taking slot 0's source.
    pub fn edge_hidden(
        src_part: &[f32],
        pos: &[f32],
        centres: &[f32],
        w_pos: &[f32],
        nbr: &[u32],
        c: EdgeChunk,
        act: Activation,
    ) -> Vec<f32> {
        let width = w_pos.len() / 3;
        let nbr = &nbr[c.nbr_offset..];
        let mut h = Vec::with_capacity(c.examples * c.k * c.slots * width);
        for b in c.first..c.first + c.examples {
            for i in 0..c.k {
                let centre = b * c.k + i;
                let p = &centres[centre * 4..centre * 4 + 3];
                for s in 0..c.slots {
                    let mut j = nbr[centre * c.slots + s];
                    if j == EMPTY {
                        j = nbr[centre * c.slots];
                    }
                    let row = b * c.n + j as usize;
                    let q = &pos[row * 4..row * 4 + 3];
                    h.extend((0..width).map(|o| {
                        let pos_part = (0..3)
                            .map(|d| (q[d] as f64 - p[d] as f64) * w_pos[d * width + o] as f64)
                            .sum::<f64>();
                        activate(src_part[row * width + o] as f64 + pos_part, act) as f32
                    }));
                }
            }
        }
        h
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
            SaParams,
            "Params",
            &[COMMON, EDGES],
            [
                n,
                k,
                batch,
                width,
                slots,
                first,
                nbr_offset,
                act,
                count_offset
            ]
        );
    }
}
