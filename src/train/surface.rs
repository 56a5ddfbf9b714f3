//! Fresh obstacle surface points for every training sample on the GPU
//! (`shaders/surface_points.wgsl`), written into the samples' clouds: the
//! released allocation by surface area (`scene::obstacles::allocate`), then
//! each primitive's surface sampler, with a counter-based RNG so
//! `cpu::surface_points` reproduces the kernel. (The CPU `Obstacles::
//! surface_points` draws the same distribution from a sequential RNG.)

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};
use crate::ops::dropout::HASH;
use crate::scene::collision::GpuScenes;
use crate::scene::obstacles::allocate;
use crate::scene::Obstacles;

const SDF_COMMON: &str = include_str!("../../shaders/sdf_common.wgsl");
const SRC: &str = include_str!("../../shaders/surface_points.wgsl");

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SurfaceParams {
    batch: u32,
    max_prims: u32,
    n_points: u32,
    offset: u32,
    stride: u32,
    seed: u32,
    label: f32,
    _pad: u32,
}

/// Per scene, the first point of each primitive and one past the last
/// (M + 1 entries, padded with the total).
pub fn offsets(scenes: &[&Obstacles], max_prims: usize, n: usize) -> Result<Vec<u32>> {
    let mut out = Vec::with_capacity(scenes.len() * (max_prims + 1));
    for (s, scene) in scenes.iter().enumerate() {
        let prims = scene.primitives();
        if prims.is_empty() || prims.len() > max_prims {
            return Err(Error::invalid(
                "scene",
                format!(
                    "scene {s} has {} primitives (1 to {max_prims} expected)",
                    prims.len()
                ),
            ));
        }
        let areas: Vec<f64> = prims.iter().map(|p| p.surface_area()).collect();
        let mut at = 0u32;
        out.push(0);
        for c in allocate(&areas, n) {
            at += c as u32;
            out.push(at);
        }
        out.extend(std::iter::repeat_n(at, max_prims - prims.len()));
    }
    Ok(out)
}

/// Samples `n` points per scene of `scenes` into `cloud` (vec4 elements
/// `offset + b·stride + i`, w = `label`).
pub struct SurfacePoints {
    pub n: usize,
    offsets: GpuTensor<u32>,
    params: crate::gpu::Buffer,
    template: SurfaceParams,
    dispatch: Dispatch,
}

impl SurfacePoints {
    pub fn new(
        gpu: &Gpu,
        scenes: &GpuScenes,
        n: usize,
        cloud: &GpuTensor<f32>,
        offset: usize,
        stride: usize,
        label: f32,
    ) -> Result<Self> {
        let b = scenes.n_scenes;
        if cloud.len() < (offset + (b - 1) * stride + n) * 4 || (b > 1 && stride < n) {
            return Err(Error::shape(
                "surface points output",
                format!("{b} × {n} vec4 at offset {offset}, stride {stride}"),
                cloud.len() / 4,
            ));
        }
        let offsets = gpu.zeros::<u32>("surface offsets", &[b * (scenes.max_prims + 1)]);
        let template = SurfaceParams {
            batch: b as u32,
            max_prims: scenes.max_prims as u32,
            n_points: n as u32,
            offset: offset as u32,
            stride: stride as u32,
            seed: 0,
            label,
            _pad: 0,
        };
        let params = uniform(gpu, "surface params", &template);
        let k = gpu.kernel(&KernelDesc::plain(
            "surface_points",
            &[HASH, SDF_COMMON, SRC],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::surface_points,
        ))?;
        let dispatch = k.dispatch(
            gpu,
            "surface_points",
            &[
                scenes.prims.buffer(),
                offsets.buffer(),
                cloud.buffer(),
                &params,
            ],
            [groups_for(n, 64), b as u32, 1],
        )?;
        Ok(SurfacePoints {
            n,
            offsets,
            params,
            template,
            dispatch,
        })
    }

    /// The allocation for the scenes now in the `GpuScenes` (same order).
    pub fn set_scenes(&self, gpu: &Gpu, scenes: &[&Obstacles]) -> Result<()> {
        let m = self.template.max_prims as usize;
        gpu.write(&self.offsets, &offsets(scenes, m, self.n)?)
    }

    /// Records a draw with `seed` (written at once: one draw per submit).
    pub fn record(&self, gpu: &Gpu, rec: &mut Recorder, seed: u32) {
        let p = SurfaceParams {
            seed,
            ..self.template
        };
        gpu.write_uniform(&self.params, &p);
        rec.dispatch(&self.dispatch);
    }
}

/// `surface_points` on the host device: the kernel's f32 math in its order,
/// the same hash (bit-exact), rayon over the scenes.
mod host {
    use rayon::prelude::*;

    use super::SurfaceParams;
    use crate::gpu::HostCall;
    use crate::ops::dropout::cpu::hash;

    /// Words of one `Primitive` (sdf_common.wgsl): centre, size, inv0..2, info.
    const PRIM: usize = 24;
    // The f32 the WGSL literal 3.14159265358979 rounds to.
    const PI: f32 = std::f32::consts::PI;

    fn uniform01(seed: u32, i: u32) -> f32 {
        (hash(seed, i) >> 8) as f32 / 16777216.0
    }

    pub(super) fn surface_points(call: &HostCall<'_>) {
        let p: SurfaceParams = call.params(3);
        let prims = call.input::<f32>(0);
        let kinds = call.input::<u32>(0);
        let offsets = call.input::<u32>(1);
        let out = call.shared::<[f32; 4]>(2);
        let [gx, gy, _] = call.workgroups();
        let n = (p.n_points as usize).min(gx as usize * 64);
        let batch = (p.batch as usize).min(gy as usize);
        let mp = p.max_prims as usize;
        let row = |b: usize| {
            let start = p.offset as usize + b * p.stride as usize;
            // SAFETY: rows b·stride … b·stride + n are disjoint (stride ≥ n when B > 1, checked in `new`).
            let dst = unsafe { out.slice(start, n) };
            let o = b * (mp + 1);
            let mut m = 0usize;
            for (i, dst) in dst.iter_mut().enumerate() {
                // The WGSL's search from 0 stops at the first m whose end exceeds i;
                // every end passed for a smaller i is passed for this one, so resume.
                while m + 1 < mp && offsets[o + m + 1] as usize <= i {
                    m += 1;
                }
                let q = &prims[(b * mp + m) * PRIM..(b * mp + m + 1) * PRIM];
                let base =
                    ((b as u32).wrapping_mul(p.n_points).wrapping_add(i as u32)).wrapping_mul(8);
                let u0 = uniform01(p.seed, base);
                let u1 = uniform01(p.seed, base.wrapping_add(1));
                let u2 = uniform01(p.seed, base.wrapping_add(2));
                let u3 = uniform01(p.seed, base.wrapping_add(3));
                let u4 = uniform01(p.seed, base.wrapping_add(4));
                let u = if kinds[(b * mp + m) * PRIM + 20] == 1 {
                    let h = [q[4], q[5], q[6]];
                    let mut u = [
                        (2.0 * u0 - 1.0) * h[0],
                        (2.0 * u1 - 1.0) * h[1],
                        (2.0 * u2 - 1.0) * h[2],
                    ];
                    let w = [h[1] * h[2], h[0] * h[2], h[0] * h[1]];
                    let pick = u3 * (w[0] + w[1] + w[2]);
                    let sign = if u4 < 0.5 { 1.0 } else { -1.0 };
                    if pick < w[0] {
                        u[0] = sign * h[0];
                    } else if pick < w[0] + w[1] {
                        u[1] = sign * h[1];
                    } else {
                        u[2] = sign * h[2];
                    }
                    u
                } else {
                    let (r, a) = (q[4], q[5]);
                    let cap = PI * r * r;
                    let total = 2.0 * PI * r * (2.0 * a) + 2.0 * cap;
                    let pick = u3 * total;
                    let angle = (2.0 * u0 - 1.0) * PI;
                    let (sin, cos) = angle.sin_cos();
                    if pick < cap || pick >= total - cap {
                        let z = if pick < cap { -a } else { a };
                        let rho = u1 * r;
                        [rho * cos, rho * sin, z]
                    } else {
                        [r * cos, r * sin, (2.0 * u2 - 1.0) * a]
                    }
                };
                // to_world(q, u) + centre.
                let world = |k: usize| u[0] * q[8 + k] + u[1] * q[12 + k] + u[2] * q[16 + k] + q[k];
                *dst = [world(0), world(1), world(2), p.label];
            }
        };
        if batch * n >= 8192 {
            (0..batch).into_par_iter().for_each(row);
        } else {
            (0..batch).for_each(row);
        }
    }
}

pub mod cpu {
    use glam::DVec3;

    use crate::error::Result;
    use crate::ops::dropout::cpu::uniform01;
    use crate::scene::{Obstacles, Primitive};

    /// The kernel's points for scene `b` of a batch (n per scene), in f64.
    pub fn surface_points(scene: &Obstacles, b: usize, n: usize, seed: u32) -> Result<Vec<DVec3>> {
        let prims = scene.primitives();
        let off = super::offsets(&[scene], prims.len(), n)?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let m = (0..prims.len())
                .take_while(|&m| off[m + 1] as usize <= i)
                .count()
                .min(prims.len() - 1);
            let base = ((b * n + i) * 8) as u32;
            let u: Vec<f64> = (0..5).map(|k| uniform01(seed, base + k)).collect();
            let p = match &prims[m] {
                Primitive::Cuboid(c) => {
                    let h = DVec3::from(c.dims) / 2.0;
                    let mut v =
                        DVec3::new(2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0, 2.0 * u[2] - 1.0) * h;
                    let w = [h.y * h.z, h.x * h.z, h.x * h.y];
                    let pick = u[3] * (w[0] + w[1] + w[2]);
                    let sign = if u[4] < 0.5 { 1.0 } else { -1.0 };
                    if pick < w[0] {
                        v.x = sign * h.x;
                    } else if pick < w[0] + w[1] {
                        v.y = sign * h.y;
                    } else {
                        v.z = sign * h.z;
                    }
                    c.rotation() * v + DVec3::from(c.centre)
                }
                Primitive::Cylinder(c) => {
                    use std::f64::consts::PI;
                    let (r, a) = (c.radius, c.height / 2.0);
                    let cap = PI * r * r;
                    let total = 2.0 * PI * r * c.height + 2.0 * cap;
                    let pick = u[3] * total;
                    let angle = (2.0 * u[0] - 1.0) * PI;
                    let v = if pick < cap || pick >= total - cap {
                        let z = if pick < cap { -a } else { a };
                        let rho = u[1] * r;
                        DVec3::new(rho * angle.cos(), rho * angle.sin(), z)
                    } else {
                        DVec3::new(r * angle.cos(), r * angle.sin(), (2.0 * u[2] - 1.0) * a)
                    };
                    c.rotation() * v + DVec3::from(c.centre)
                }
            };
            out.push(p);
        }
        Ok(out)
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
            SurfaceParams,
            "SurfaceParams",
            &[HASH, SDF_COMMON, SRC],
            [batch, max_prims, n_points, offset, stride, seed, label]
        );
    }
}
