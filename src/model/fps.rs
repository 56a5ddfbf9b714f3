//! Furthest point sampling (`shaders/fps.wgsl`), batched per example, and its
//! CPU twin. Start at index 0 by default (deterministic); `FpsStart::Seeded`
//! draws a start per example as the official `random_start=True` does.

use bytemuck::{Pod, Zeroable};
use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};
use crate::gpu::{uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};

const SRC: &str = include_str!("../../shaders/fps.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FpsParams {
    n: u32,
    k: u32,
    batch: u32,
    _pad: u32,
}

/// Where FPS starts in each example.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpsStart {
    /// Index 0 in every example (reproducible; our default).
    First,
    /// floor(U·n) per example from a seeded generator (the official default
    /// draws U on the device; this makes the draw reproducible).
    Seeded(u64),
}

impl FpsStart {
    pub fn starts(self, batch: usize, n: usize) -> Vec<u32> {
        match self {
            FpsStart::First => vec![0; batch],
            FpsStart::Seeded(seed) => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                (0..batch).map(|_| rng.random_range(0..n as u32)).collect()
            }
        }
    }
}

/// Points kept from `n`: ceil(ratio·n) (ratio 0.25: 6272 → 1568 → 392 → 98).
pub fn kept(n: usize, ratio: f64) -> usize {
    (ratio * n as f64).ceil() as usize
}

/// FPS bound to its buffers: `pos` [B, n, 4] → `out` [B, k] local indices.
pub struct Fps {
    pub batch: usize,
    pub n: usize,
    pub k: usize,
    pub starts: GpuTensor<u32>,
    dispatch: Dispatch,
    _scratch: GpuTensor<f32>,
}

impl Fps {
    pub fn new(
        gpu: &Gpu,
        pos: &GpuTensor<f32>,
        batch: usize,
        n: usize,
        k: usize,
        out: &GpuTensor<u32>,
    ) -> Result<Self> {
        if k == 0 || k > n || batch == 0 {
            return Err(Error::invalid(
                "FPS",
                format!("needs 0 < k ≤ n and a batch, got k {k}, n {n}, batch {batch}"),
            ));
        }
        if pos.len() < batch * n * 4 || out.len() < batch * k {
            return Err(Error::shape(
                "FPS buffers",
                format!("{batch}×{n} vec4 positions, {batch}×{k} indices"),
                format!("{} floats, {} indices", pos.len(), out.len()),
            ));
        }
        let kernel = gpu.kernel(&KernelDesc::plain(
            "fps",
            &[SRC],
            &[
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Read,
                Access::Uniform,
            ],
        ))?;
        let scratch = gpu.zeros::<f32>("fps distances", &[batch, n]);
        let starts = gpu.zeros::<u32>("fps starts", &[batch]);
        let params = uniform(
            gpu,
            "fps params",
            &FpsParams {
                n: n as u32,
                k: k as u32,
                batch: batch as u32,
                _pad: 0,
            },
        );
        let dispatch = kernel.dispatch(
            gpu,
            format!("fps {n}→{k}"),
            &[
                pos.buffer(),
                scratch.buffer(),
                out.buffer(),
                starts.buffer(),
                &params,
            ],
            [batch as u32, 1, 1],
        )?;
        Ok(Fps {
            batch,
            n,
            k,
            starts,
            dispatch,
            _scratch: scratch,
        })
    }

    /// Sets where each example starts.
    pub fn set_start(&self, gpu: &Gpu, start: FpsStart) -> Result<()> {
        gpu.write(&self.starts, &start.starts(self.batch, self.n))
    }

    pub fn dispatch(&self) -> &Dispatch {
        &self.dispatch
    }
}

pub mod cpu {
    /// FPS over one example's points (xyz) from `start`: k local indices in selection order.
    pub fn fps(points: &[[f32; 3]], k: usize, start: u32) -> Vec<u32> {
        let mut dist = vec![5e4f32; points.len()];
        let mut out = Vec::with_capacity(k);
        let mut last = start as usize;
        out.push(start);
        for _ in 1..k {
            let c = points[last];
            let (mut bv, mut bi) = (-1.0f32, 0usize);
            for (i, p) in points.iter().enumerate() {
                let e = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                // Same expression order as the kernel's dot(e, e).
                let d = dist[i].min(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                dist[i] = d;
                if d > bv {
                    bv = d;
                    bi = i;
                }
            }
            last = bi;
            out.push(bi as u32);
        }
        out
    }
}
