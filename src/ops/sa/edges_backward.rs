//! The backward of a set-abstraction layer's edge stage (the first Linear
//! split into a per-source GEMM and the position part, `model::sa`):
//! gradients to the per-source product (scattered over the edges that share
//! a source) and to W_pos (`shaders/sa_edges_backward.wgsl`), over the packed
//! edges (centre r owns rows `offsets[r] .. offsets[r + 1]`,
//! `ops::sa::packed::edge_offsets`). The source GEMM's own backward is a
//! `LinearBackward`.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

const SRC: &str = include_str!("../../../shaders/sa_edges_backward.wgsl");
const ROWS: &str = include_str!("../../../shaders/sa_packed_rows.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct EdgeBackParams {
    n: u32,
    k: u32,
    batch: u32,
    width: u32,
    slots: u32,
    first: u32,
    nbr_offset: u32,
    _pad: u32,
}

/// Geometry of the edges: `batch` examples from `first`, n sources and k
/// centres each, S slots per centre, the layer's lists at `nbr_offset`.
#[derive(Clone, Copy, Debug)]
pub struct EdgeShape {
    pub n: usize,
    pub k: usize,
    pub batch: usize,
    pub first: usize,
    pub slots: usize,
    pub width: usize,
    pub nbr_offset: usize,
}

pub struct EdgeTensors<'a> {
    /// [B·n, 4] source positions.
    pub pos: &'a GpuTensor<f32>,
    /// [B·k, 4] centres.
    pub centres: &'a GpuTensor<f32>,
    pub nbr: &'a GpuTensor<u32>,
    /// [batch·k + 1]: where each centre's packed rows start, then their count.
    pub offsets: &'a GpuTensor<u32>,
    /// [batch·k·S, C] gradient of the first Linear's output (the packed rows first).
    pub dpre: &'a GpuTensor<f32>,
    /// [B·n, C] accumulated gradient of the per-source product.
    pub dsrc: &'a GpuTensor<f32>,
    /// [3, C] accumulated gradient of W_pos.
    pub dwpos: &'a GpuTensor<f32>,
}

pub struct EdgeBackward {
    scatter: Dispatch,
    pos_grad: Dispatch,
    _params: crate::gpu::Buffer,
}

impl EdgeBackward {
    pub fn new(gpu: &Gpu, s: EdgeShape, t: EdgeTensors) -> Result<Self> {
        let edges = s.batch * s.k * s.slots;
        let total = s.first + s.batch;
        let ok = t.pos.len() >= total * s.n * 4
            && t.centres.len() >= total * s.k * 4
            && t.nbr.len() >= s.nbr_offset + total * s.k * s.slots
            && t.dpre.len() == edges * s.width
            && t.offsets.len() > s.batch * s.k
            && t.dsrc.len() >= total * s.n * s.width
            && t.dwpos.len() == 3 * s.width
            && edges > 0;
        if !ok {
            return Err(Error::shape(
                "edge backward",
                format!("{s:?}"),
                format!(
                    "pos {}, centres {}, nbr {}, offsets {}, dpre {}, dsrc {}, dwpos {}",
                    t.pos.len(),
                    t.centres.len(),
                    t.nbr.len(),
                    t.offsets.len(),
                    t.dpre.len(),
                    t.dsrc.len(),
                    t.dwpos.len()
                ),
            ));
        }
        let params = uniform(
            gpu,
            "edge backward params",
            &EdgeBackParams {
                n: s.n as u32,
                k: s.k as u32,
                batch: s.batch as u32,
                width: s.width as u32,
                slots: s.slots as u32,
                first: s.first as u32,
                nbr_offset: s.nbr_offset as u32,
                _pad: 0,
            },
        );
        const ACCESS: [Access; 8] = [
            Access::Read,
            Access::Read,
            Access::Read,
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Uniform,
            Access::Read,
        ];
        let buffers = [
            t.pos.buffer(),
            t.centres.buffer(),
            t.nbr.buffer(),
            t.dpre.buffer(),
            t.dsrc.buffer(),
            t.dwpos.buffer(),
            &params,
            t.offsets.buffer(),
        ];
        let entries = SharedBindings {
            sources: &[ROWS, SRC],
            access: &ACCESS,
            host_for: host::host_for,
            buffers: &buffers,
        };
        let bind = |entry: &'static str, grid| entries.dispatch(gpu, entry, grid);
        let per_element = [
            groups_for(s.width, 64),
            edges.min(65_535) as u32,
            edges.div_ceil(65_535) as u32,
        ];
        Ok(EdgeBackward {
            scatter: bind("edge_scatter", per_element)?,
            pos_grad: bind("edge_pos_grad", [s.width as u32, 3, 1])?,
            _params: params,
        })
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.scatter);
        rec.dispatch(&self.pos_grad);
    }
}

/// The host device's passes. The scatter is partitioned by destination:
/// a task is one example (its edges only reach its own sources) and a block
/// of channels, adding its edges in order (no atomics, no races). W_pos's
/// gradient is column sums over fixed chunks of edges.
mod host {
    use rayon::prelude::*;

    use super::EdgeBackParams;
    use crate::gpu::host::{no_host_kernel, HostFn};
    use crate::gpu::HostCall;
    use crate::ops::host_util::{chunk_sums, chunking, PAR_MIN};

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "edge_scatter" => scatter,
            "edge_pos_grad" => pos_grad,
            _ => no_host_kernel,
        }
    }

    /// The packed rows `rows` (clamped to the real ones) with their local
    /// centre r and slot s, walking the centres from the one holding the first.
    fn edges_of(
        offsets: &[u32],
        centres: usize,
        rows: std::ops::Range<usize>,
    ) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
        let end = rows.end.min(offsets[centres] as usize);
        let start = rows.start.min(end);
        let mut r = offsets[..centres]
            .partition_point(|&o| o as usize <= start)
            .saturating_sub(1);
        (start..end).map(move |e| {
            while offsets[r + 1] as usize <= e {
                r += 1;
            }
            (e, r, e - offsets[r] as usize)
        })
    }

    /// (n, k, width, batch, slots, first, nbr_offset) as indices.
    fn dims(p: &EdgeBackParams) -> (usize, usize, usize, usize, usize, usize, usize) {
        let u = |v: u32| v as usize;
        let (n, k, w, batch) = (u(p.n), u(p.k), u(p.width), u(p.batch));
        (n, k, w, batch, u(p.slots), u(p.first), u(p.nbr_offset))
    }

    /// dsrc[b·n + j, c] += dpre[e, c] over the packed edges (zeros skipped, as the WGSL).
    fn scatter(call: &HostCall<'_>) {
        let (n, k, w, batch, slots, first, off) = dims(&call.params(6));
        if k == 0 || w == 0 || batch == 0 {
            return;
        }
        let nbr = call.input::<u32>(2);
        let dpre = call.input::<f32>(3);
        let offsets = call.input::<u32>(7);
        let dsrc = call.shared::<f32>(4);
        let edges = (offsets[batch * k] as usize).min(dpre.len() / w);
        // Channel blocks (≥ 16 wide) when there are fewer examples than threads.
        let small = edges * w < PAR_MIN;
        let blocks = if small {
            1
        } else {
            rayon::current_num_threads()
                .div_ceil(batch)
                .min(w.div_ceil(16))
                .max(1)
        };
        let cb = w.div_ceil(blocks);
        let blocks = w.div_ceil(cb);
        let task = |t: usize| {
            let (local, c0) = (t / blocks, (t % blocks) * cb);
            let cw = cb.min(w - c0);
            let b = first + local;
            let rows = offsets[local * k] as usize..offsets[(local + 1) * k] as usize;
            for (e, r, s) in edges_of(offsets, batch * k, rows.start..rows.end.min(edges)) {
                let j = nbr[off + (first * k + r) * slots + s] as usize;
                if j >= n {
                    continue;
                }
                let g = &dpre[e * w + c0..][..cw];
                // SAFETY: task (example b, channels c0..c0 + cw) alone touches these
                // elements: rows b·n + j with j < n belong to example b.
                let d = unsafe { dsrc.slice((b * n + j) * w + c0, cw) };
                for (d, &g) in d.iter_mut().zip(g) {
                    *d = if g != 0.0 { *d + g } else { *d };
                }
            }
        };
        let tasks = batch * blocks;
        if small {
            (0..tasks).for_each(task);
        } else {
            (0..tasks).into_par_iter().for_each(task);
        }
    }

    /// dW_pos[a, c] += Σ_e (pos_j − pos_i)_a · dpre[e, c] over the packed edges.
    fn pos_grad(call: &HostCall<'_>) {
        let (n, k, w, batch, slots, first, off) = dims(&call.params(6));
        if w == 0 || k == 0 || batch == 0 {
            return;
        }
        let pos = call.input::<[f32; 4]>(0);
        let centres = call.input::<[f32; 4]>(1);
        let nbr = call.input::<u32>(2);
        let dpre = call.input::<f32>(3);
        let offsets = call.input::<u32>(7);
        let dwpos = &mut call.output::<f32>(5)[..3 * w];
        let edges = (offsets[batch * k] as usize).min(dpre.len() / w);
        let (per, chunks) = chunking(edges, 3 * w);
        chunk_sums(
            chunks,
            3 * w,
            |ck, part| {
                let (px, rest) = part.split_at_mut(w);
                let (py, pz) = rest.split_at_mut(w);
                let rows = ck * per..((ck + 1) * per).min(edges);
                for (e, r, s) in edges_of(offsets, batch * k, rows) {
                    let centre = first * k + r;
                    let j = nbr[off + centre * slots + s] as usize;
                    if j >= n {
                        continue;
                    }
                    let b = first + r / k;
                    let (sp, cp) = (pos[b * n + j], centres[centre]);
                    let (dx, dy, dz) = (sp[0] - cp[0], sp[1] - cp[1], sp[2] - cp[2]);
                    let row = &dpre[e * w..][..w];
                    for (((x, y), z), &g) in
                        px.iter_mut().zip(py.iter_mut()).zip(pz.iter_mut()).zip(row)
                    {
                        *x += dx * g;
                        *y += dy * g;
                        *z += dz * g;
                    }
                }
            },
            |total| {
                for (d, t) in dwpos.iter_mut().zip(total) {
                    *d += t;
                }
            },
        );
    }
}

pub mod cpu {
    use super::EdgeShape;

    /// (dsrc [total·n, C], dwpos [3, C]) in f64 over the packed edges of dpre
    /// (centre r = local·k + i owns rows offsets[r] .. offsets[r + 1], slot
    /// s = row − offsets[r]); `pos`, `centres` as [·, 4].
    pub fn edge_backward(
        s: &EdgeShape,
        pos: &[f64],
        centres: &[f64],
        nbr: &[u32],
        offsets: &[u32],
        dpre: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let total = s.first + s.batch;
        let (mut dsrc, mut dwpos) = (vec![0.0; total * s.n * s.width], vec![0.0; 3 * s.width]);
        for r in 0..s.batch * s.k {
            let (b, centre) = (s.first + r / s.k, s.first * s.k + r);
            for e in offsets[r] as usize..offsets[r + 1] as usize {
                let slot = e - offsets[r] as usize;
                let j = nbr[s.nbr_offset + centre * s.slots + slot] as usize;
                let src = b * s.n + j;
                for c in 0..s.width {
                    let g = dpre[e * s.width + c];
                    dsrc[src * s.width + c] += g;
                    for a in 0..3 {
                        dwpos[a * s.width + c] += (pos[src * 4 + a] - centres[centre * 4 + a]) * g;
                    }
                }
            }
        }
        (dsrc, dwpos)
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
            EdgeBackParams,
            "EdgeBackParams",
            &[ROWS, SRC],
            [n, k, batch, width, slots, first, nbr_offset]
        );
    }
}
