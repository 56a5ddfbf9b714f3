//! The set-abstraction max-pool for training, which keeps each maximum's
//! edge, and its backward, which routes the gradient to that edge alone
//! (`shaders/sa_pool_train.wgsl`), over packed edges: centre r owns the rows
//! `offsets[r] .. offsets[r + 1]` (`ops::sa::packed::edge_offsets`).

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

const SRC: &str = include_str!("../../../shaders/sa_pool_train.wgsl");
const ROWS: &str = include_str!("../../../shaders/sa_packed_rows.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PoolParams {
    rows: u32,
    slots: u32,
    width: u32,
    _pad: u32,
}

/// The tensors of one pool: h [R·S, C] (its first offsets[R] rows packed
/// edges) → out [R, C], arg [R, C] (the winning row); dout → dh.
pub struct PoolTensors<'a> {
    pub h: &'a GpuTensor<f32>,
    /// [R + 1]: where each centre's rows start, then the edge count.
    pub offsets: &'a GpuTensor<u32>,
    pub out: &'a GpuTensor<f32>,
    pub arg: &'a GpuTensor<u32>,
    pub dout: &'a GpuTensor<f32>,
    pub dh: &'a GpuTensor<f32>,
}

pub struct MaxPoolTrain {
    forward: Dispatch,
    backward: Dispatch,
    _params: crate::gpu::Buffer,
}

fn grid(width: usize, rows: usize) -> [u32; 3] {
    [
        groups_for(width, 64),
        rows.min(65_535) as u32,
        rows.div_ceil(65_535) as u32,
    ]
}

impl MaxPoolTrain {
    pub fn new(gpu: &Gpu, rows: usize, slots: usize, width: usize, t: PoolTensors) -> Result<Self> {
        let (e, r) = (rows * slots * width, rows * width);
        if [t.h.len(), t.dh.len()] != [e; 2]
            || [t.out.len(), t.arg.len(), t.dout.len()] != [r; 3]
            || t.offsets.len() < rows + 1
            || e == 0
        {
            return Err(Error::shape(
                "training max-pool",
                format!("h, dh of {rows}·{slots} × {width}; out, arg, dout of {rows} × {width}; {} offsets", rows + 1),
                format!(
                    "h {}, dh {}, out {}, arg {}, dout {}, offsets {}",
                    t.h.len(),
                    t.dh.len(),
                    t.out.len(),
                    t.arg.len(),
                    t.dout.len(),
                    t.offsets.len()
                ),
            ));
        }
        let params = uniform(
            gpu,
            "pool params",
            &PoolParams {
                rows: rows as u32,
                slots: slots as u32,
                width: width as u32,
                _pad: 0,
            },
        );
        const ACCESS: [Access; 7] = [
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Read,
            Access::ReadWrite,
            Access::Uniform,
            Access::Read,
        ];
        let buffers = [
            t.h.buffer(),
            t.out.buffer(),
            t.arg.buffer(),
            t.dout.buffer(),
            t.dh.buffer(),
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
        Ok(MaxPoolTrain {
            forward: bind("max_pool_argmax", grid(width, rows))?,
            backward: bind("max_pool_backward", grid(width, rows * slots))?,
            _params: params,
        })
    }

    pub fn record_forward(&self, rec: &mut Recorder) {
        rec.dispatch(&self.forward);
    }
    pub fn record_backward(&self, rec: &mut Recorder) {
        rec.dispatch(&self.backward);
    }
}

/// The host device's passes: centre rows across rayon's threads, channels
/// contiguous in the inner loops.
mod host {
    use rayon::prelude::*;

    use super::PoolParams;
    use crate::gpu::host::{no_host_kernel, HostFn};
    use crate::gpu::HostCall;
    use crate::ops::host_util::PAR_MIN;

    pub(super) fn host_for(entry: &str) -> HostFn {
        match entry {
            "max_pool_argmax" => argmax,
            "max_pool_backward" => backward,
            _ => no_host_kernel,
        }
    }

    /// Centre r's packed rows, clamped to the `rows_in_h` rows h holds.
    fn rows_of(offsets: &[u32], r: usize, rows_in_h: usize) -> std::ops::Range<usize> {
        let end = (offsets[r + 1] as usize).min(rows_in_h);
        (offsets[r] as usize).min(end)..end
    }

    /// out, arg per (centre, channel): the first row attaining the maximum
    /// (strictly greater replaces, as the WGSL).
    fn argmax(call: &HostCall<'_>) {
        let p: PoolParams = call.params(5);
        let (rows, w) = (p.rows as usize, p.width as usize);
        if rows == 0 || w == 0 {
            return;
        }
        let h = call.input::<f32>(0);
        let offsets = call.input::<u32>(6);
        let out = &mut call.output::<f32>(1)[..rows * w];
        let arg = &mut call.output::<u32>(2)[..rows * w];
        let in_h = h.len() / w;
        let row = |r: usize, o: &mut [f32], a: &mut [u32]| {
            let edges = rows_of(offsets, r, in_h);
            if edges.is_empty() {
                o.fill(0.0);
                a.fill(u32::MAX);
                return;
            }
            o.copy_from_slice(&h[edges.start * w..][..w]);
            a.fill(edges.start as u32);
            for e in edges.start + 1..edges.end {
                let he = &h[e * w..][..w];
                for ((o, a), &v) in o.iter_mut().zip(a.iter_mut()).zip(he) {
                    let better = v > *o;
                    *o = if better { v } else { *o };
                    *a = if better { e as u32 } else { *a };
                }
            }
        };
        let work = offsets[rows] as usize * w;
        if work < PAR_MIN {
            for (r, (o, a)) in out.chunks_mut(w).zip(arg.chunks_mut(w)).enumerate() {
                row(r, o, a);
            }
        } else {
            out.par_chunks_mut(w)
                .zip(arg.par_chunks_mut(w))
                .with_min_len(16)
                .enumerate()
                .for_each(|(r, (o, a))| row(r, o, a));
        }
    }

    /// dh[e, c] = dout[r, c] where row e (of centre r) is the arg-max, else 0.
    fn backward(call: &HostCall<'_>) {
        let p: PoolParams = call.params(5);
        let (rows, slots, w) = (p.rows as usize, p.slots as usize, p.width as usize);
        if rows == 0 || slots == 0 || w == 0 {
            return;
        }
        let arg = &call.output::<u32>(2)[..rows * w];
        let dout = call.input::<f32>(3);
        let offsets = call.input::<u32>(6);
        let dh = call.shared::<f32>(4);
        let in_h = (rows * slots).min(dh.len() / w);
        // The rows past the real edges carry no gradient.
        let real = (offsets[rows] as usize).min(in_h);
        // SAFETY: rows real.. are this call's alone (the centres' rows end at real).
        unsafe { dh.slice(real * w, (in_h - real) * w) }.fill(0.0);
        let centre = |r: usize| {
            let edges = rows_of(offsets, r, real);
            let (a, g) = (&arg[r * w..][..w], &dout[r * w..][..w]);
            // SAFETY: centre r's rows are its own (the offsets ascend).
            let d = unsafe { dh.slice(edges.start * w, edges.len() * w) };
            for (e, de) in edges.zip(d.chunks_mut(w)) {
                let e = e as u32;
                for ((o, &a), &g) in de.iter_mut().zip(a).zip(g) {
                    *o = if a == e { g } else { 0.0 };
                }
            }
        };
        if real * w < PAR_MIN {
            (0..rows).for_each(centre);
        } else {
            (0..rows).into_par_iter().with_min_len(16).for_each(centre);
        }
    }
}

pub mod cpu {
    /// (out, arg) of the max over each centre's packed rows of h [·, width]
    /// (centre r: rows offsets[r] .. offsets[r + 1]), the first maximum
    /// winning; a centre without rows gets 0 and u32::MAX.
    pub fn max_pool_argmax(h: &[f64], offsets: &[u32], width: usize) -> (Vec<f64>, Vec<u32>) {
        let rows = offsets.len() - 1;
        let (mut out, mut arg) = (vec![0.0; rows * width], vec![u32::MAX; rows * width]);
        for r in 0..rows {
            for c in 0..width {
                let mut best: Option<(f64, u32)> = None;
                for e in offsets[r]..offsets[r + 1] {
                    let v = h[e as usize * width + c];
                    if best.is_none_or(|(b, _)| v > b) {
                        best = Some((v, e));
                    }
                }
                if let Some(b) = best {
                    (out[r * width + c], arg[r * width + c]) = b;
                }
            }
        }
        (out, arg)
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(PoolParams, "PoolParams", &[ROWS, SRC], [rows, slots, width]);
    }
}
