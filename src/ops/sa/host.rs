//! edge_hidden on the host device: the same `SaParams` and
//! bindings as `shaders/sa_common.wgsl`, one edge row of
//! `width` contiguous channels at a time, rows split across rayon's threads.

use rayon::prelude::*;

use super::SaParams;
use super::EMPTY;
use crate::gpu::HostCall;

/// Below this many output floats a call runs on the calling thread.
pub(super) const PARALLEL_FROM: usize = 1 << 15;

/// Channels the grid covers in row `r` of an example: the kernels run one
/// invocation per vec4, `groups·64` of them per example.
#[inline]
pub(super) fn covered(row: usize, w4: usize, per_example: usize) -> usize {
    4 * per_example.saturating_sub(row * w4).min(w4)
}

pub(super) fn edge_hidden(call: &HostCall<'_>) {
    let p: SaParams = call.params(0);
    let src = call.input::<f32>(1);
    let pos = call.input::<[f32; 4]>(2);
    let centres = call.input::<[f32; 4]>(3);
    let w_pos = call.input::<f32>(4);
    let nbr = call.input::<u32>(5);
    let h = call.output::<f32>(6);
    let [gx, gy, _] = call.workgroups();
    let (k, slots, n) = (p.k as usize, p.slots as usize, p.n as usize);
    let w4 = p.width as usize / 4;
    let w = 4 * w4;
    let examples = p.batch.min(gy) as usize;
    let rows = k * slots;
    if w == 0 || rows == 0 || examples == 0 {
        return;
    }
    let per_example = (rows * w4).min(gx as usize * 64);
    let (wx, wy, wz) = (&w_pos[..w], &w_pos[w..2 * w], &w_pos[2 * w..3 * w]);
    let nbr = &nbr[p.nbr_offset as usize..];
    // Robust access as a GPU does it: an out-of-range source row reads the last one.
    let last_row = (pos.len().min(src.len() / w)).saturating_sub(1);
    let first = p.first as usize;
    let act = p.act;
    let edge = |e: usize, out: &mut [f32]| {
        let (local, slot) = (e / rows, e % rows);
        let cols = covered(slot, w4, per_example);
        if cols == 0 {
            return;
        }
        let b = first + local;
        let centre = b * k + slot / slots;
        let mut j = nbr[b * rows + slot];
        if j == EMPTY {
            j = nbr[centre * slots];
        }
        let row = (b * n + j as usize).min(last_row);
        let (q, c) = (pos[row], centres[centre]);
        let (dx, dy, dz) = (q[0] - c[0], q[1] - c[1], q[2] - c[2]);
        let (wx, wy, wz) = (&wx[..cols], &wy[..cols], &wz[..cols]);
        edge_row(
            act,
            &src[row * w..row * w + cols],
            [dx, dy, dz],
            [wx, wy, wz],
            &mut out[..cols],
        );
    };
    let h = &mut h[..examples * rows * w];
    if h.len() >= PARALLEL_FROM {
        h.par_chunks_mut(w)
            .enumerate()
            .with_min_len(64)
            .for_each(|(e, out)| edge(e, out));
    } else {
        h.chunks_mut(w)
            .enumerate()
            .for_each(|(e, out)| edge(e, out));
    }
}

/// One edge's row: act(src_part row + d · W_pos), `act` as the WGSL's.
#[inline]
pub(super) fn edge_row(act: u32, s: &[f32], d: [f32; 3], w: [&[f32]; 3], out: &mut [f32]) {
    let [dx, dy, dz] = d;
    // Equal lengths up front, so the loops below need no bounds checks.
    let len = out.len();
    let (s, wx, wy, wz) = (&s[..len], &w[0][..len], &w[1][..len], &w[2][..len]);
    // One loop per activation, so each vectorises.
    match act {
        1 => {
            for o in 0..out.len() {
                let v = s[o] + (dx * wx[o] + dy * wy[o] + dz * wz[o]);
                out[o] = if v > 0.0 { v } else { v * 0.01 };
            }
        }
        2 => {
            for o in 0..out.len() {
                out[o] = s[o] + (dx * wx[o] + dy * wy[o] + dz * wz[o]);
            }
        }
        _ => {
            for o in 0..out.len() {
                let v = s[o] + (dx * wx[o] + dy * wy[o] + dz * wz[o]);
                out[o] = if v > 0.0 { v } else { 0.0 };
            }
        }
    }
}
