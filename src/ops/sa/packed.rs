//! The packed edge stage of an inference set-abstraction layer: only a
//! centre's real neighbours become edge rows (`shaders/sa_offsets.wgsl`,
//! `sa_edges_packed.wgsl`, `sa_pool_packed.wgsl`). A 5 cm ball of the paper's
//! cloud holds ~8 of its 64 slots on average (BENCHMARKS.md), so running the
//! per-edge GEMMs over Σ count rows instead of k·S skips most of SA1's work;
//! the GEMMs read that row count from `offsets` on the device
//! (`Gemm::rows_from`). The result equals the padded stage's: an empty slot
//! there repeats slot 0's edge, which cannot change a max.
//!
//! Layout: centre c of the chunk (c = local example · k + i) owns rows
//! `offsets[c] .. offsets[c] + min(count, S)` of the edge buffer, in slot
//! order; `offsets[examples·k]` is the chunk's edge count.

use super::{act_code, sa_params, EdgeChunk, COMMON};
use crate::error::{Error, Result};
use crate::gpu::gemm::Activation;
use crate::gpu::{groups_for, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

pub(super) const OFFSETS: &str = include_str!("../../../shaders/sa_offsets.wgsl");
pub(super) const EDGES: &str = include_str!("../../../shaders/sa_edges_packed.wgsl");
pub(super) const POOL: &str = include_str!("../../../shaders/sa_pool_packed.wgsl");

/// A layer's neighbour counts: its block of the sampling's count tensor.
#[derive(Clone, Copy)]
pub struct Counts<'a> {
    pub count: &'a GpuTensor<u32>,
    /// Where the layer's block [B, k] starts.
    pub offset: usize,
}

impl Counts<'_> {
    fn check(&self, c: EdgeChunk, what: &str) -> Result<()> {
        if self.count.len() < self.offset + (c.first + c.examples) * c.k {
            return Err(Error::shape(
                format!("{what} counts"),
                format!(
                    "at least {} u32 ({c:?} from {})",
                    self.offset + (c.first + c.examples) * c.k,
                    self.offset
                ),
                format!("{}", self.count.len()),
            ));
        }
        Ok(())
    }
}

/// The layout edge_offsets writes for a chunk whose per-edge GEMMs cut their
/// rows into dispatches of `part_rows` (`Gemm::rows_per_dispatch`):
/// `[start of each centre (examples·k), E, rows of part 0, part 1, …]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OffsetsLayout {
    pub centres: usize,
    pub parts: usize,
    pub part_rows: usize,
}

impl OffsetsLayout {
    pub fn new(c: EdgeChunk, part_rows: usize) -> Self {
        let part_rows = part_rows.max(1);
        OffsetsLayout {
            centres: c.examples * c.k,
            parts: (c.examples * c.k * c.slots).div_ceil(part_rows),
            part_rows,
        }
    }
    /// Elements of the offsets tensor.
    pub fn len(&self) -> usize {
        self.centres + 1 + self.parts
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Where the edge count E is.
    pub fn edges_at(&self) -> usize {
        self.centres
    }
    /// Where part 0's row count is (part j's follows at + j): a GEMM's `rows_from`.
    pub fn parts_at(&self) -> usize {
        self.centres + 1
    }
}

/// `offsets` (`layout`): where each centre's edges start, the total, its parts.
pub fn edge_offsets(
    gpu: &Gpu,
    counts: Counts,
    c: EdgeChunk,
    layout: OffsetsLayout,
    offsets: &GpuTensor<u32>,
) -> Result<Dispatch> {
    counts.check(c, "edge_offsets")?;
    if offsets.len() < layout.len() || layout != OffsetsLayout::new(c, layout.part_rows) {
        return Err(Error::shape(
            "edge_offsets output",
            format!("at least {} u32 ({layout:?} of {c:?})", layout.len()),
            format!("{}", offsets.len()),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "edge_offsets",
        &[COMMON, OFFSETS],
        &[Access::Uniform, Access::Read, Access::ReadWrite],
        super::packed_host::edge_offsets,
    ))?;
    let params = sa_params(gpu, c, 4, 0, counts.offset, layout.part_rows);
    kernel.dispatch(
        gpu,
        "sa edge_offsets",
        &[&params, counts.count.buffer(), offsets.buffer()],
        [1, 1, 1],
    )
}

/// The sources, positions and first-Linear parts edge_hidden reads.
pub struct EdgeInputs<'a> {
    /// The per-source product [B·n, width].
    pub src_part: &'a GpuTensor<f32>,
    /// Sources [B·n, 4].
    pub pos: &'a GpuTensor<f32>,
    /// Centres [B·k, 4].
    pub centres: &'a GpuTensor<f32>,
    /// The first Linear's position rows [3, width].
    pub w_pos: &'a GpuTensor<f32>,
    /// The shared neighbour tensor (the layer's lists at `c.nbr_offset`).
    pub nbr: &'a GpuTensor<u32>,
}

/// Binds edge_hidden_packed for one chunk: the real edges' rows of `h`.
pub fn edge_hidden_packed(
    gpu: &Gpu,
    inputs: &EdgeInputs,
    counts: Counts,
    offsets: &GpuTensor<u32>,
    c: EdgeChunk,
    act: Activation,
    h: &GpuTensor<f32>,
) -> Result<Dispatch> {
    let act = act_code(act)?;
    let EdgeInputs {
        src_part,
        pos,
        centres,
        w_pos,
        nbr,
    } = *inputs;
    let width = w_pos.len() / 3;
    let batch = c.first + c.examples;
    counts.check(c, "edge_hidden_packed")?;
    if !width.is_multiple_of(4)
        || w_pos.len() != 3 * width
        || src_part.len() < batch * c.n * width
        || pos.len() < batch * c.n * 4
        || centres.len() < batch * c.k * 4
        || nbr.len() < c.nbr_offset + batch * c.k * c.slots
        || offsets.len() < c.examples * c.k + 1
        || h.len() < c.examples * c.k * c.slots * width
    {
        return Err(Error::shape(
            "edge_hidden_packed buffers",
            format!("{c:?}, width {width} (a multiple of 4)"),
            format!(
                "{} / {} / {} / {} / {} / {} / {}",
                src_part.len(),
                pos.len(),
                centres.len(),
                w_pos.len(),
                nbr.len(),
                offsets.len(),
                h.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "edge_hidden_packed",
        &[COMMON, EDGES],
        &[
            Access::Uniform,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
        ],
        super::packed_host::edge_hidden_packed,
    ))?;
    let params = sa_params(gpu, c, width, act, counts.offset, 0);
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
            counts.count.buffer(),
            offsets.buffer(),
            h.buffer(),
        ],
        [
            groups_for(c.k * c.slots * width / 4, 64),
            c.examples as u32,
            1,
        ],
    )
}

/// Binds max_pool_packed for one chunk: `out[first + b, i, :]` = the max over
/// the centre's packed rows of `h`.
pub fn max_pool_packed(
    gpu: &Gpu,
    h: &GpuTensor<f32>,
    counts: Counts,
    offsets: &GpuTensor<u32>,
    c: EdgeChunk,
    width: usize,
    out: &GpuTensor<f32>,
) -> Result<Dispatch> {
    counts.check(c, "max_pool_packed")?;
    if !width.is_multiple_of(4)
        || h.len() < c.examples * c.k * c.slots * width
        || offsets.len() < c.examples * c.k + 1
        || out.len() < (c.first + c.examples) * c.k * width
    {
        return Err(Error::shape(
            "max_pool_packed buffers",
            format!("{c:?}, width {width} (a multiple of 4)"),
            format!(
                "h {}, offsets {}, out {}",
                h.len(),
                offsets.len(),
                out.len()
            ),
        ));
    }
    let kernel = gpu.kernel(&KernelDesc::plain(
        "max_pool_packed",
        &[COMMON, POOL],
        &[
            Access::Uniform,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
        ],
        super::packed_host::max_pool_packed,
    ))?;
    let params = sa_params(gpu, c, width, 0, counts.offset, 0);
    kernel.dispatch(
        gpu,
        "sa max_pool",
        &[
            &params,
            h.buffer(),
            counts.count.buffer(),
            offsets.buffer(),
            out.buffer(),
        ],
        [groups_for(c.k * width / 4, 64), c.examples as u32, 1],
    )
}

/// The CPU twins of the packed kernels (f64 where they compute).
pub mod cpu {
    use super::{EdgeChunk, OffsetsLayout};
    use crate::gpu::gemm::cpu::activate;
    use crate::gpu::gemm::Activation;

    /// The chunk's counts, each at most S.
    fn counts(count: &[u32], count_offset: usize, c: EdgeChunk) -> Vec<usize> {
        let base = count_offset + c.first * c.k;
        count[base..base + c.examples * c.k]
            .iter()
            .map(|&v| (v as usize).min(c.slots))
            .collect()
    }

    /// `layout`: the exclusive prefix sums of the counts, the total E, then E
    /// cut into parts of `part_rows`.
    pub fn edge_offsets(
        count: &[u32],
        count_offset: usize,
        c: EdgeChunk,
        layout: OffsetsLayout,
    ) -> Vec<u32> {
        let mut out = vec![0u32];
        for v in counts(count, count_offset, c) {
            out.push(out.last().unwrap() + v as u32);
        }
        let edges = *out.last().unwrap() as usize;
        out.extend((0..layout.parts).map(|j| {
            edges
                .saturating_sub(j * layout.part_rows)
                .min(layout.part_rows) as u32
        }));
        out
    }

    /// The packed edge rows [Σ count, width], centre by centre, slot by slot.
    #[allow(clippy::too_many_arguments)]
    pub fn edge_hidden_packed(
        src_part: &[f32],
        pos: &[f32],
        centres: &[f32],
        w_pos: &[f32],
        nbr: &[u32],
        count: &[u32],
        count_offset: usize,
        c: EdgeChunk,
        act: Activation,
    ) -> Vec<f32> {
        let width = w_pos.len() / 3;
        let kept = counts(count, count_offset, c);
        let mut h = Vec::new();
        for (local_centre, &edges) in kept.iter().enumerate() {
            let b = c.first + local_centre / c.k;
            let centre = b * c.k + local_centre % c.k;
            let p = &centres[centre * 4..centre * 4 + 3];
            for s in 0..edges {
                let j = nbr[c.nbr_offset + centre * c.slots + s] as usize;
                let row = b * c.n + j;
                let q = &pos[row * 4..row * 4 + 3];
                h.extend((0..width).map(|o| {
                    let pos_part = (0..3)
                        .map(|d| (q[d] as f64 - p[d] as f64) * w_pos[d * width + o] as f64)
                        .sum::<f64>();
                    activate(src_part[row * width + o] as f64 + pos_part, act) as f32
                }));
            }
        }
        h
    }

    /// [examples·k, width]: each centre's max over its packed rows (0 without any).
    pub fn max_pool_packed(
        h: &[f32],
        count: &[u32],
        count_offset: usize,
        c: EdgeChunk,
        width: usize,
    ) -> Vec<f32> {
        let mut out = Vec::with_capacity(c.examples * c.k * width);
        let mut row = 0;
        for edges in counts(count, count_offset, c) {
            out.extend((0..width).map(|o| {
                (row..row + edges)
                    .map(|r| h[r * width + o])
                    .reduce(f32::max)
                    .unwrap_or(0.0)
            }));
            row += edges;
        }
        out
    }
}
