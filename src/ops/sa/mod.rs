//! The set-abstraction edge kernels (`shaders/sa_*.wgsl`), all over packed
//! edges (only a centre's real neighbours are rows): edge_offsets,
//! edge_hidden_packed (the first Linear's position part per edge, over the
//! per-source product) and max_pool_packed (`packed.rs`, host versions in
//! `packed_host.rs`); for training the max-pool that keeps each maximum's
//! edge (`pool_train.rs`) and the edge stage's backward (`edges_backward.rs`).
//! The layers are assembled in `model::sa` and `train::sa`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::gemm::Activation;
use crate::gpu::{uniform, Gpu};

pub mod edges_backward;
pub mod packed;
mod packed_host;
pub mod pool_train;

const COMMON: &str = include_str!("../../../shaders/sa_common.wgsl");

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
    /// First example of the dispatch (inference runs the edge stage in chunks).
    first: u32,
    /// Where the layer's block starts in the shared neighbour tensor.
    nbr_offset: u32,
    /// edge_hidden's activation: 0 ReLU, 1 LeakyReLU(0.01), 2 none.
    act: u32,
    /// The packed kernels: where the layer's block starts in the shared count tensor.
    count_offset: u32,
    /// edge_offsets: the rows of one GEMM dispatch (the edge count is also
    /// written cut into parts of this many rows).
    part_rows: u32,
    _pad: [u32; 2],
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
    part_rows: usize,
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
            part_rows: u(part_rows),
            _pad: [0; 2],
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

/// `SaParams` against the `Params` block of every kernel that binds it.
#[cfg(test)]
mod wgsl_layout {
    use super::packed::{EDGES, OFFSETS, POOL};
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        for sources in [[COMMON, OFFSETS], [COMMON, EDGES], [COMMON, POOL]] {
            assert_mirrors_wgsl!(
                SaParams,
                "Params",
                &sources,
                [
                    n,
                    k,
                    batch,
                    width,
                    slots,
                    first,
                    nbr_offset,
                    act,
                    count_offset,
                    part_rows
                ]
            );
        }
    }
}
