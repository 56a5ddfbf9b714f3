//! The set-abstraction max-pool for training, which keeps each maximum's
//! edge, and its backward, which routes the gradient to that edge alone
//! (`shaders/sa_pool_train.wgsl`).

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, Recorder, SharedBindings};

const SRC: &str = include_str!("../../../shaders/sa_pool_train.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PoolParams {
    rows: u32,
    slots: u32,
    width: u32,
    _pad: u32,
}

/// The tensors of one pool: h [R·S, C] → out [R, C], arg [R, C]; dout → dh.
pub struct PoolTensors<'a> {
    pub h: &'a GpuTensor<f32>,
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
            || e == 0
        {
            return Err(Error::shape(
                "training max-pool",
                format!("h, dh of {rows}·{slots} × {width}; out, arg, dout of {rows} × {width}"),
                format!(
                    "h {}, dh {}, out {}, arg {}, dout {}",
                    t.h.len(),
                    t.dh.len(),
                    t.out.len(),
                    t.arg.len(),
                    t.dout.len()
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
        const ACCESS: [Access; 6] = [
            Access::Read,
            Access::ReadWrite,
            Access::ReadWrite,
            Access::Read,
            Access::ReadWrite,
            Access::Uniform,
        ];
        let buffers = [
            t.h.buffer(),
            t.out.buffer(),
            t.arg.buffer(),
            t.dout.buffer(),
            t.dh.buffer(),
            &params,
        ];
        let entries = SharedBindings {
            sources: &[SRC],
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

    /// out, arg per (row, channel): the first slot attaining the maximum
    /// (strictly greater replaces, as the WGSL).
    fn argmax(call: &HostCall<'_>) {
        let p: PoolParams = call.params(5);
        let (rows, slots, w) = (p.rows as usize, p.slots as usize, p.width as usize);
        if rows == 0 || slots == 0 || w == 0 {
            return;
        }
        let h = call.input::<f32>(0);
        let out = &mut call.output::<f32>(1)[..rows * w];
        let arg = &mut call.output::<u32>(2)[..rows * w];
        let row = |r: usize, o: &mut [f32], a: &mut [u32]| {
            let base = r * slots * w;
            o.copy_from_slice(&h[base..base + w]);
            a.fill(0);
            for s in 1..slots {
                let hs = &h[base + s * w..][..w];
                for ((o, a), &v) in o.iter_mut().zip(a.iter_mut()).zip(hs) {
                    let better = v > *o;
                    *o = if better { v } else { *o };
                    *a = if better { s as u32 } else { *a };
                }
            }
        };
        if rows * slots * w < PAR_MIN {
            for (r, (o, a)) in out.chunks_mut(w).zip(arg.chunks_mut(w)).enumerate() {
                row(r, o, a);
            }
        } else {
            out.par_chunks_mut(w)
                .zip(arg.par_chunks_mut(w))
                .with_min_len((4096 / (slots * w)).max(1))
                .enumerate()
                .for_each(|(r, (o, a))| row(r, o, a));
        }
    }

    /// dh[r·S + s, c] = dout[r, c] where s is the arg-max, else 0.
    fn backward(call: &HostCall<'_>) {
        let p: PoolParams = call.params(5);
        let (rows, slots, w) = (p.rows as usize, p.slots as usize, p.width as usize);
        if rows == 0 || slots == 0 || w == 0 {
            return;
        }
        let arg = &call.output::<u32>(2)[..rows * w];
        let dout = call.input::<f32>(3);
        let dh = &mut call.output::<f32>(4)[..rows * slots * w];
        let row = |r: usize, d: &mut [f32]| {
            let (a, g) = (&arg[r * w..][..w], &dout[r * w..][..w]);
            for (s, ds) in d.chunks_mut(w).enumerate() {
                let s = s as u32;
                for ((o, &a), &g) in ds.iter_mut().zip(a).zip(g) {
                    *o = if a == s { g } else { 0.0 };
                }
            }
        };
        if rows * slots * w < PAR_MIN {
            dh.chunks_mut(slots * w)
                .enumerate()
                .for_each(|(r, d)| row(r, d));
        } else {
            dh.par_chunks_mut(slots * w)
                .with_min_len((4096 / (slots * w)).max(1))
                .enumerate()
                .for_each(|(r, d)| row(r, d));
        }
    }
}

pub mod cpu {
    /// (out, arg) of the max over S slots per row, the first maximum winning.
    pub fn max_pool_argmax(h: &[f64], slots: usize, width: usize) -> (Vec<f64>, Vec<u32>) {
        let rows = h.len() / (slots * width);
        let (mut out, mut arg) = (vec![0.0; rows * width], vec![0u32; rows * width]);
        for r in 0..rows {
            for c in 0..width {
                let mut best = (h[r * slots * width + c], 0u32);
                for s in 1..slots {
                    let v = h[(r * slots + s) * width + c];
                    if v > best.0 {
                        best = (v, s as u32);
                    }
                }
                (out[r * width + c], arg[r * width + c]) = best;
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
        assert_mirrors_wgsl!(PoolParams, "PoolParams", &[SRC], [rows, slots, width]);
    }
}
