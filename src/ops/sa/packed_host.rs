//! The packed edge kernels on the host device: the same `SaParams` and
//! bindings as `shaders/sa_offsets.wgsl`, `sa_edges_packed.wgsl` and
//! `sa_pool_packed.wgsl`, edge rows (or pooled centres) split across rayon's threads.

use rayon::prelude::*;

use super::host::{covered, edge_row, PARALLEL_FROM};
use super::SaParams;
use crate::gpu::HostCall;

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
