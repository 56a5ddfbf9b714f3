//! The packed edge kernels on the host device: the same `SaParams` and
//! bindings as `shaders/sa_offsets.wgsl`, `sa_edges_packed.wgsl` and
//! `sa_pool_packed.wgsl`, edge rows (or pooled centres) split across rayon's threads.

use rayon::prelude::*;

use super::SaParams;
use crate::gpu::HostCall;

/// Below this many output floats a call runs on the calling thread.
const PARALLEL_FROM: usize = 1 << 15;

/// Channels the grid covers in row `r` of an example: the kernels run one
/// invocation per vec4, `groups·64` of them per example.
#[inline]
fn covered(row: usize, w4: usize, per_example: usize) -> usize {
    4 * per_example.saturating_sub(row * w4).min(w4)
}

/// One edge's row: act(src_part row + d · W_pos), `act` as the WGSL's.
#[inline]
fn edge_row(act: u32, s: &[f32], d: [f32; 3], w: [&[f32]; 3], out: &mut [f32]) {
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

pub(super) fn edge_offsets(call: &HostCall<'_>) {
    let p: SaParams = call.params(0);
    let count = call.input::<u32>(1);
    let offsets = call.output::<u32>(2);
    let total = (p.batch * p.k) as usize;
    let base = (p.count_offset + p.first * p.k) as usize;
    let mut run = 0u32;
    for (c, slot) in offsets[..total].iter_mut().enumerate() {
        *slot = run;
        run += count[base + c].min(p.slots);
    }
    offsets[total] = run;
    let part = p.part_rows.max(1);
    let parts = (total as u32 * p.slots).div_ceil(part) as usize;
    for (j, slot) in offsets.iter_mut().skip(total + 1).take(parts).enumerate() {
        *slot = run.saturating_sub(j as u32 * part).min(part);
    }
}

pub(super) fn edge_hidden_packed(call: &HostCall<'_>) {
    let p: SaParams = call.params(0);
    let src = call.input::<f32>(1);
    let pos = call.input::<[f32; 4]>(2);
    let centres = call.input::<[f32; 4]>(3);
    let w_pos = call.input::<f32>(4);
    let nbr = call.input::<u32>(5);
    let offsets = call.input::<u32>(7);
    let h = call.output::<f32>(8);
    let [gx, gy, _] = call.workgroups();
    let (k, slots, n) = (p.k as usize, p.slots as usize, p.n as usize);
    let w4 = p.width as usize / 4;
    let w = 4 * w4;
    let examples = p.batch.min(gy) as usize;
    if w == 0 || k * slots == 0 || examples == 0 {
        return;
    }
    let per_example = (k * slots * w4).min(gx as usize * 64);
    let (wx, wy, wz) = (&w_pos[..w], &w_pos[w..2 * w], &w_pos[2 * w..3 * w]);
    let nbr = &nbr[p.nbr_offset as usize..];
    let last_row = (pos.len().min(src.len() / w)).saturating_sub(1);
    let (first, act) = (p.first as usize, p.act);
    // Row r belongs to the last centre whose rows start at or before it (the
    // offsets are ascending; a centre without edges shares its start with the next).
    let starts = &offsets[..examples * k];
    let rows = (offsets[examples * k] as usize).min(h.len() / w);
    let edge = |r: usize, out: &mut [f32]| {
        let c = starts
            .partition_point(|&o| o as usize <= r)
            .saturating_sub(1);
        let s = r - starts[c] as usize;
        let (local, i) = (c / k, c % k);
        let slot = i * slots + s;
        let cols = covered(slot, w4, per_example);
        if cols == 0 {
            return;
        }
        let b = first + local;
        let centre = b * k + i;
        let j = nbr[b * k * slots + slot];
        let row = (b * n + j as usize).min(last_row);
        let (q, o) = (pos[row], centres[centre]);
        let d = [q[0] - o[0], q[1] - o[1], q[2] - o[2]];
        let w3 = [&wx[..cols], &wy[..cols], &wz[..cols]];
        edge_row(act, &src[row * w..row * w + cols], d, w3, &mut out[..cols]);
    };
    let h = &mut h[..rows * w];
    if h.len() >= PARALLEL_FROM {
        h.par_chunks_mut(w)
            .enumerate()
            .with_min_len(64)
            .for_each(|(r, out)| edge(r, out));
    } else {
        h.chunks_mut(w)
            .enumerate()
            .for_each(|(r, out)| edge(r, out));
    }
}

pub(super) fn max_pool_packed(call: &HostCall<'_>) {
    let p: SaParams = call.params(0);
    let h = call.input::<f32>(1);
    let count = call.input::<u32>(2);
    let offsets = call.input::<u32>(3);
    let out = call.output::<f32>(4);
    let [gx, gy, _] = call.workgroups();
    let k = p.k as usize;
    let w4 = p.width as usize / 4;
    let w = 4 * w4;
    let examples = p.batch.min(gy) as usize;
    if w == 0 || k == 0 || examples == 0 {
        return;
    }
    let per_example = (k * w4).min(gx as usize * 64);
    let first = p.first as usize * k;
    let counts = &count[p.count_offset as usize + first..];
    let out = &mut out[first * w..(first + examples * k) * w];
    let pool = |c: usize, o: &mut [f32]| {
        let cols = covered(c % k, w4, per_example);
        if cols == 0 {
            return;
        }
        let o = &mut o[..cols];
        let edges = counts[c].min(p.slots) as usize;
        if edges == 0 {
            o.fill(0.0);
            return;
        }
        let r0 = offsets[c] as usize;
        let rows = &h[r0 * w..(r0 + edges) * w];
        o.copy_from_slice(&rows[..cols]);
        for e in rows.chunks_exact(w).skip(1) {
            for (m, &v) in o.iter_mut().zip(&e[..cols]) {
                *m = m.max(v);
            }
        }
    };
    let work: usize = counts[..examples * k]
        .iter()
        .map(|&v| v as usize)
        .sum::<usize>()
        * w;
    if work >= PARALLEL_FROM {
        out.par_chunks_mut(w)
            .enumerate()
            .with_min_len(16)
            .for_each(|(c, o)| pool(c, o));
    } else {
        out.chunks_mut(w).enumerate().for_each(|(c, o)| pool(c, o));
    }
}
