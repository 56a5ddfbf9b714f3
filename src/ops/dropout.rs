//! Inverted dropout for training (`shaders/dropout.wgsl`): the mask is a
//! pure function of (seed, element), so the backward pass recomputes it, a
//! new seed per step and site gives a new mask, and `cpu::keep` reproduces
//! it bit for bit. Inference never calls it.

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};

const SRC: &str = include_str!("../../shaders/dropout.wgsl");
/// The counter-based hash (shared with the surface sampler and attention).
pub const HASH: &str = crate::gpu::hash::WGSL;
pub use crate::gpu::hash::threshold;

/// The transformer's rate (spec-models §1.2.4).
pub const DROPOUT: f64 = 0.1;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DropParams {
    n: u32,
    seed: u32,
    threshold: u32,
    accumulate: u32,
    scale: f32,
    _pad1: [u32; 3],
}

fn params(n: usize, seed: u32, rate: f64, accumulate: bool) -> DropParams {
    DropParams {
        n: n as u32,
        seed,
        threshold: threshold(rate),
        accumulate: accumulate as u32,
        scale: (1.0 / (1.0 - rate)) as f32,
        _pad1: [0; 3],
    }
}

/// A site's seed for one step: the step's seed mixed with the site's number,
/// so every dropout in a step draws its own mask.
pub fn site_seed(step_seed: u32, site: u32) -> u32 {
    cpu::hash(step_seed, site)
}

/// out = mask ⊙ x / (1 − rate) (or out += that, for a dropped residual
/// branch): the forward on an activation, the backward on its gradient
/// (with the same seed).
pub struct Dropout {
    pub rate: f64,
    n: usize,
    accumulate: bool,
    params: crate::gpu::Buffer,
    dispatch: Dispatch,
}

impl Dropout {
    pub fn new(gpu: &Gpu, rate: f64, x: &GpuTensor<f32>, out: &GpuTensor<f32>) -> Result<Self> {
        Self::build(gpu, rate, x, out, false)
    }

    /// out += mask ⊙ x / (1 − rate).
    pub fn accumulating(
        gpu: &Gpu,
        rate: f64,
        x: &GpuTensor<f32>,
        out: &GpuTensor<f32>,
    ) -> Result<Self> {
        Self::build(gpu, rate, x, out, true)
    }

    fn build(
        gpu: &Gpu,
        rate: f64,
        x: &GpuTensor<f32>,
        out: &GpuTensor<f32>,
        accumulate: bool,
    ) -> Result<Self> {
        if !(0.0..1.0).contains(&rate) || x.len() != out.len() || x.is_empty() {
            return Err(Error::invalid(
                "dropout",
                format!(
                    "rate {rate} (in [0, 1)) over {} → {} values",
                    x.len(),
                    out.len()
                ),
            ));
        }
        let n = x.len();
        let buffer = uniform(gpu, "dropout params", &params(n, 0, rate, accumulate));
        let k = gpu.kernel(&KernelDesc::plain(
            "dropout_apply",
            &[HASH, SRC],
            &[Access::Read, Access::ReadWrite, Access::Uniform],
            host::dropout_apply,
        ))?;
        let groups = n.div_ceil(256);
        let gx = groups.min(65_535);
        let dispatch = k.dispatch(
            gpu,
            "dropout_apply",
            &[x.buffer(), out.buffer(), &buffer],
            [gx as u32, groups.div_ceil(gx) as u32, 1],
        )?;
        Ok(Dropout {
            rate,
            n,
            accumulate,
            params: buffer,
            dispatch,
        })
    }

    /// This step's seed (written at once: one seed per submit).
    pub fn set_seed(&self, gpu: &Gpu, seed: u32) {
        let p = params(self.n, seed, self.rate, self.accumulate);
        gpu.write_uniform(&self.params, &p);
    }

    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.dispatch);
    }
}

/// `dropout_apply` on the host device: the same hash, so the same mask bit
/// for bit; rayon over chunks of the elements.
mod host {
    use rayon::prelude::*;

    use super::DropParams;
    use crate::gpu::HostCall;

    const CHUNK: usize = 1 << 14;

    pub(super) fn dropout_apply(call: &HostCall<'_>) {
        let p: DropParams = call.params(2);
        let [gx, gy, _] = call.workgroups();
        let n = (p.n as usize).min(gx as usize * gy as usize * 256);
        let x = &call.input::<f32>(0)[..n];
        let out = &mut call.output::<f32>(1)[..n];
        let (seed, threshold, scale, acc) = (p.seed, p.threshold, p.scale, p.accumulate != 0);
        let kept = move |i: usize, v: f32| {
            if super::cpu::hash(seed, i as u32) >= threshold {
                v * scale
            } else {
                0.0
            }
        };
        let run = |start: usize, out: &mut [f32], x: &[f32]| {
            let pairs = out.iter_mut().zip(x).enumerate();
            if acc {
                pairs.for_each(|(k, (o, &v))| *o += kept(start + k, v));
            } else {
                pairs.for_each(|(k, (o, &v))| *o = kept(start + k, v));
            }
        };
        if n > CHUNK {
            out.par_chunks_mut(CHUNK)
                .zip(x.par_chunks(CHUNK))
                .enumerate()
                .for_each(|(c, (o, x))| run(c * CHUNK, o, x));
        } else {
            run(0, out, x);
        }
    }
}

/// The hash and the mask on the CPU (`gpu::hash`), under the names the
/// training code uses.
pub mod cpu {
    pub use crate::gpu::hash::{hash, keep, uniform01};
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            DropParams,
            "DropParams",
            &[HASH, SRC],
            [n, seed, threshold, accumulate, scale]
        );
    }
}
