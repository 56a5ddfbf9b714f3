//! Self-collision clearance on the GPU (`shaders/self_collision.wgsl`): for each
//! self-collision sphere, its clearance to the spheres it is tested against.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, strided_span, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc};
use crate::robot::SphereModel;

const SRC: &str = include_str!("../../shaders/self_collision.wgsl");

/// The sphere pairs as a CSR partner list, uploaded once.
pub struct SelfPairs {
    pub n_spheres: usize,
    start: GpuTensor<u32>,
    partners: GpuTensor<u32>,
}

/// Both directions of every tested pair: partners of i, in increasing order.
pub fn partner_lists(model: &SphereModel) -> (Vec<u32>, Vec<u32>) {
    let n = model.self_spheres.len();
    let mut lists = vec![Vec::new(); n];
    for &(i, j) in &model.self_pairs {
        lists[i as usize].push(j);
        lists[j as usize].push(i);
    }
    let mut start = vec![0u32];
    let mut partners = Vec::new();
    for mut l in lists {
        l.sort_unstable();
        partners.extend(l);
        start.push(partners.len() as u32);
    }
    (start, partners)
}

impl SelfPairs {
    pub fn new(gpu: &Gpu, model: &SphereModel) -> Result<Self> {
        let (start, partners) = partner_lists(model);
        let n_partners = partners.len().max(1);
        let partners = if partners.is_empty() {
            vec![0]
        } else {
            partners
        };
        Ok(SelfPairs {
            n_spheres: model.self_spheres.len(),
            start: gpu.tensor("self partner start", &[start.len()], &start)?,
            partners: gpu.tensor("self partners", &[n_partners], &partners)?,
        })
    }

    /// Binds the clearance kernel: `spheres` holds placed self spheres (vec4),
    /// configuration b's at `offset + b·stride`; `out` is [batch, n_spheres].
    pub fn clearance(
        &self,
        gpu: &Gpu,
        spheres: &GpuTensor<f32>,
        batch: usize,
        offset: usize,
        stride: usize,
        out: &GpuTensor<f32>,
    ) -> Result<Dispatch> {
        let n = self.n_spheres;
        if spheres.len() < 4 * strided_span(batch, n, offset, stride) || out.len() < batch * n {
            return Err(Error::shape(
                "self-collision buffers",
                format!("{batch} configurations of {n} spheres"),
                format!("{} floats in, {} out", spheres.len(), out.len()),
            ));
        }
        let kernel = gpu.kernel(&KernelDesc::plain(
            "self_clearance",
            &[SRC],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host_self_clearance,
        ))?;
        let params = uniform(
            gpu,
            "self params",
            &[batch as u32, n as u32, offset as u32, stride as u32],
        );
        kernel.dispatch(
            gpu,
            "self_clearance",
            &[
                spheres.buffer(),
                self.start.buffer(),
                self.partners.buffer(),
                out.buffer(),
                &params,
            ],
            [groups_for(n, 64), batch as u32, 1],
        )
    }
}

/// Configurations per rayon task at least.
const SELF_CHUNK: usize = 8;

/// self_clearance on the host: out[b·n + i] = min over partners j of
/// ‖c_i − c_j‖ − r_i − r_j (3.4e38 without partners), for i < n, b < batch.
fn host_self_clearance(call: &crate::gpu::HostCall<'_>) {
    use rayon::prelude::*;
    let [batch, n, offset, stride] = call.params::<[u32; 4]>(4).map(|v| v as usize);
    let spheres = call.input::<[f32; 4]>(0);
    let start = call.input::<u32>(1);
    let partners = call.input::<u32>(2);
    let out = call.output::<f32>(3);
    let [gx, gy, _] = call.workgroups();
    let batch = batch.min(gy as usize);
    let n_run = n.min(gx as usize * 64);
    if batch == 0 || n_run == 0 {
        return;
    }
    let start = &start[..n_run + 1];
    let row = |b: usize, o: &mut [f32]| {
        let s = &spheres[offset + b * stride..];
        for (i, o) in o[..n_run].iter_mut().enumerate() {
            let c = s[i];
            let mut best = 3.4e38f32;
            for &k in &partners[start[i] as usize..start[i + 1] as usize] {
                let t = s[k as usize];
                let (dx, dy, dz) = (c[0] - t[0], c[1] - t[1], c[2] - t[2]);
                best = best.min((dx * dx + dy * dy + dz * dz).sqrt() - c[3] - t[3]);
            }
            *o = best;
        }
    };
    let out = &mut out[..batch * n];
    // ~10 flops per partner pair.
    let work = batch * start[n_run] as usize * 10;
    if work < 50_000 || batch == 1 {
        for (b, o) in out.chunks_mut(n).enumerate() {
            row(b, o);
        }
    } else {
        out.par_chunks_mut(n)
            .with_min_len(SELF_CHUNK)
            .enumerate()
            .for_each(|(b, o)| row(b, o));
    }
}

pub mod cpu {
    /// The twin of `self_clearance` for one configuration's placed spheres (xyz, r).
    pub fn self_clearance(spheres: &[[f32; 4]], start: &[u32], partners: &[u32]) -> Vec<f32> {
        (0..spheres.len())
            .map(|i| {
                let s = spheres[i];
                (start[i]..start[i + 1]).fold(3.4e38f32, |best, k| {
                    let t = spheres[partners[k as usize] as usize];
                    let d = ((s[0] - t[0]) as f64)
                        .hypot((s[1] - t[1]) as f64)
                        .hypot((s[2] - t[2]) as f64);
                    best.min((d - s[3] as f64 - t[3] as f64) as f32)
                })
            })
            .collect()
    }
}
