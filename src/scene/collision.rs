//! Scenes on the GPU and batched collision checks (`shaders/sdf.wgsl`):
//! signed distances of points (or spheres) to the primitives of their scene,
//! and the composite check FK → spheres → scene and self clearance → flags.

use bytemuck::{Pod, Zeroable};
use glam::DVec3;

use crate::error::{Error, Result};
use crate::gpu::reduce::{row_min, Comparison};
use crate::gpu::{
    groups_for, strided_span, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Readback,
    Recorder,
};
use crate::robot::kinematics::{FkStep, GpuRobot};
use crate::robot::self_collision::SelfPairs;
use crate::scene::{Obstacles, Primitive};

const SDF_COMMON: &str = include_str!("../../shaders/sdf_common.wgsl");
const SDF: &str = include_str!("../../shaders/sdf.wgsl");

/// The `Primitive` struct of sdf.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct GpuPrimitive {
    centre: [f32; 4],
    size: [f32; 4],
    inv: [[f32; 4]; 3],
    info: [u32; 4],
}

impl GpuPrimitive {
    pub fn of(p: &Primitive) -> Self {
        let (centre, size, rot, kind) = match p {
            Primitive::Cuboid(c) => (
                c.centre,
                [c.dims[0] / 2.0, c.dims[1] / 2.0, c.dims[2] / 2.0],
                c.rotation(),
                1,
            ),
            Primitive::Cylinder(c) => (c.centre, [c.radius, c.height / 2.0, 0.0], c.rotation(), 2),
        };
        // Rows of Rᵀ are the columns of R.
        let col = |i: usize| {
            let c = rot.col(i);
            [c.x as f32, c.y as f32, c.z as f32, 0.0]
        };
        GpuPrimitive {
            centre: [centre[0] as f32, centre[1] as f32, centre[2] as f32, 0.0],
            size: [size[0] as f32, size[1] as f32, size[2] as f32, 0.0],
            inv: [col(0), col(1), col(2)],
            info: [kind, 0, 0, 0],
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct SdfParams {
    batch: u32,
    n_points: u32,
    max_prims: u32,
    configs_per_scene: u32,
    point_offset: u32,
    point_stride: u32,
    _pad: [u32; 2],
}

/// `n_scenes` scenes of at most `max_prims` primitives each, padded.
pub struct GpuScenes {
    pub n_scenes: usize,
    pub max_prims: usize,
    pub prims: GpuTensor<GpuPrimitive>,
}

impl GpuScenes {
    pub fn new(gpu: &Gpu, n_scenes: usize, max_prims: usize) -> Result<Self> {
        if n_scenes == 0 || max_prims == 0 {
            return Err(Error::invalid(
                "scene buffer",
                "needs at least one scene and one primitive slot",
            ));
        }
        Ok(GpuScenes {
            n_scenes,
            max_prims,
            prims: gpu.zeros("scene primitives", &[n_scenes, max_prims]),
        })
    }

    /// Uploads `scenes` (one per slot; zero-volume primitives dropped, the rest padded).
    pub fn set(&self, gpu: &Gpu, scenes: &[&Obstacles]) -> Result<()> {
        if scenes.len() != self.n_scenes {
            return Err(Error::shape("scenes", self.n_scenes, scenes.len()));
        }
        let mut flat = vec![GpuPrimitive::default(); self.n_scenes * self.max_prims];
        for (s, scene) in scenes.iter().enumerate() {
            scene.validate()?;
            let prims = scene.primitives();
            if prims.len() > self.max_prims {
                return Err(Error::invalid(
                    "scene",
                    format!(
                        "scene {s} has {} primitives; the buffer holds {}",
                        prims.len(),
                        self.max_prims
                    ),
                ));
            }
            for (m, p) in prims.iter().enumerate() {
                flat[s * self.max_prims + m] = GpuPrimitive::of(p);
            }
        }
        gpu.write(&self.prims, &flat)
    }

    /// Binds `out[b, i] = sdf_scene(b / configs_per_scene)(point) − point.w` for
    /// `batch` × `n_points` vec4 points at `offset + b·stride + i` of `points`.
    #[allow(clippy::too_many_arguments)]
    pub fn points_sdf(
        &self,
        gpu: &Gpu,
        points: &GpuTensor<f32>,
        batch: usize,
        n_points: usize,
        offset: usize,
        stride: usize,
        out: &GpuTensor<f32>,
    ) -> Result<Dispatch> {
        let configs_per_scene = batch.div_ceil(self.n_scenes);
        if !batch.is_multiple_of(self.n_scenes) {
            return Err(Error::invalid(
                "SDF batch",
                format!(
                    "{batch} configurations do not split evenly over {} scenes",
                    self.n_scenes
                ),
            ));
        }
        if points.len() < 4 * strided_span(batch, n_points, offset, stride)
            || out.len() < batch * n_points
        {
            return Err(Error::shape(
                "SDF buffers",
                format!("{batch} × {n_points} points"),
                format!("{} floats in, {} out", points.len(), out.len()),
            ));
        }
        let kernel = gpu.kernel(&KernelDesc::plain(
            "points_sdf",
            &[SDF_COMMON, SDF],
            &[
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host_points_sdf,
        ))?;
        let params = uniform(
            gpu,
            "sdf params",
            &SdfParams {
                batch: batch as u32,
                n_points: n_points as u32,
                max_prims: self.max_prims as u32,
                configs_per_scene: configs_per_scene as u32,
                point_offset: offset as u32,
                point_stride: stride as u32,
                _pad: [0; 2],
            },
        );
        kernel.dispatch(
            gpu,
            "points_sdf",
            &[self.prims.buffer(), points.buffer(), out.buffer(), &params],
            [groups_for(n_points, 64), batch as u32, 1],
        )
    }
}

/// Far distance of sdf_common.wgsl (no primitive).
const FAR: f32 = 3.4e38;

/// points_sdf on the host: the same clearances as sdf.wgsl, a configuration's
/// row at a time, primitives outer and points inner (one branch per primitive,
/// not per point; the minimum does not depend on the order).
fn host_points_sdf(call: &crate::gpu::HostCall<'_>) {
    use rayon::prelude::*;
    let p: SdfParams = call.params(3);
    let words = call.input::<u32>(0);
    let points = call.input::<[f32; 4]>(1);
    let out = call.output::<f32>(2);
    let [gx, gy, _] = call.workgroups();
    let batch = (p.batch as usize).min(gy as usize);
    let n = p.n_points as usize;
    let n_run = n.min(gx as usize * 64);
    let mp = p.max_prims as usize;
    let cps = p.configs_per_scene.max(1) as usize;
    if batch == 0 || n_run == 0 {
        return;
    }
    let prim_words = std::mem::size_of::<GpuPrimitive>() / 4;
    let n_prims = words.len() / prim_words;
    let prims: &[GpuPrimitive] = bytemuck::cast_slice(&words[..n_prims * prim_words]);
    let (off, stride) = (p.point_offset as usize, p.point_stride as usize);
    let row = |b: usize, o: &mut [f32]| {
        let o = &mut o[..n_run];
        let pts = &points[off + b * stride..][..n_run];
        o.fill(FAR);
        let base = (b / cps) * mp;
        for q in &prims[base..base + mp] {
            match q.info[0] {
                0 => {}
                1 => sdf_row(o, pts, q, cuboid),
                _ => sdf_row(o, pts, q, cylinder),
            }
        }
        for (v, pt) in o.iter_mut().zip(pts) {
            if *v < FAR {
                *v -= pt[3];
            }
        }
    };
    let out = &mut out[..batch * n];
    // ~40 flops per point and primitive.
    if batch * n_run * mp * 40 < 50_000 || batch == 1 {
        for (b, o) in out.chunks_mut(n).enumerate() {
            row(b, o);
        }
    } else {
        let min_len = (4096 / (n_run * mp).max(1)).max(1);
        out.par_chunks_mut(n)
            .with_min_len(min_len)
            .enumerate()
            .for_each(|(b, o)| row(b, o));
    }
}

/// best[i] = min(best[i], sdf(q, pts[i])) with `local` the primitive's distance in its frame.
#[inline(always)]
fn sdf_row(
    best: &mut [f32],
    pts: &[[f32; 4]],
    q: &GpuPrimitive,
    local: impl Fn([f32; 3], &[f32; 4]) -> f32,
) {
    let [cx, cy, cz, _] = q.centre;
    let [a, b, c] = q.inv;
    for (o, x) in best.iter_mut().zip(pts) {
        let d = [x[0] - cx, x[1] - cy, x[2] - cz];
        let u = [
            a[0] * d[0] + a[1] * d[1] + a[2] * d[2],
            b[0] * d[0] + b[1] * d[1] + b[2] * d[2],
            c[0] * d[0] + c[1] * d[1] + c[2] * d[2],
        ];
        *o = o.min(local(u, &q.size));
    }
}

/// Cuboid of half extents `h`: ‖max(e, 0)‖ + min(max(e), 0), e = |u| − h.
#[inline(always)]
fn cuboid(u: [f32; 3], h: &[f32; 4]) -> f32 {
    let e = [u[0].abs() - h[0], u[1].abs() - h[1], u[2].abs() - h[2]];
    let m = [e[0].max(0.0), e[1].max(0.0), e[2].max(0.0)];
    (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt() + e[0].max(e[1].max(e[2])).min(0.0)
}

/// Cylinder along local z, (radius, half height) = h.xy.
#[inline(always)]
fn cylinder(u: [f32; 3], h: &[f32; 4]) -> f32 {
    let e = [(u[0] * u[0] + u[1] * u[1]).sqrt() - h[0], u[2].abs() - h[1]];
    let m = [e[0].max(0.0), e[1].max(0.0)];
    (m[0] * m[0] + m[1] * m[1]).sqrt() + e[0].max(e[1]).min(0.0)
}

pub mod cpu {
    use super::*;
    use crate::robot::Robot;

    /// The whole check on the CPU in f64: the reference for `CollisionCheck`.
    pub fn check(
        robot: &Robot,
        scene: &Obstacles,
        q: &[f64],
        rule: CollisionRule,
    ) -> Result<CollisionResult> {
        let poses = robot.fk(q)?;
        let place = |s: &crate::robot::Sphere| poses[s.frame].transform_point3(s.centre);
        let prims = scene.primitives();
        let scene_clearance = robot
            .spheres
            .scene
            .iter()
            .map(|s| {
                prims
                    .iter()
                    .map(|p| p.sdf(place(s)))
                    .fold(f64::INFINITY, f64::min)
                    - s.radius
            })
            .fold(f64::INFINITY, f64::min);
        let ss = &robot.spheres.self_spheres;
        let self_clearance = robot
            .spheres
            .self_pairs
            .iter()
            .map(|&(i, j)| {
                let (a, b) = (&ss[i as usize], &ss[j as usize]);
                (place(a) - place(b)).length() - a.radius - b.radius
            })
            .fold(f64::INFINITY, f64::min);
        let scene_collision = if rule.scene_strict {
            scene_clearance < rule.scene_buffer as f64
        } else {
            scene_clearance <= rule.scene_buffer as f64
        };
        Ok(CollisionResult {
            scene_clearance: scene_clearance.min(3.4e38) as f32,
            scene_collision,
            self_clearance: self_clearance.min(3.4e38) as f32,
            self_collision: self_clearance < rule.self_buffer as f64,
        })
    }

    /// The twin of `points_sdf` for one scene and points (xyz, w): clearance per point.
    pub fn points_sdf(scene: &Obstacles, points: &[[f32; 4]]) -> Vec<f32> {
        let prims = scene.primitives();
        points
            .iter()
            .map(|p| {
                let x = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let d = prims.iter().map(|q| q.sdf(x)).fold(f64::INFINITY, f64::min);
                if d.is_finite() {
                    (d - p[3] as f64) as f32
                } else {
                    3.4e38
                }
            })
            .collect()
    }
}

/// What a collision check reports per configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionResult {
    /// min over scene spheres of sdf − r (m).
    pub scene_clearance: f32,
    pub scene_collision: bool,
    /// min over tested self pairs of ‖cᵢ − cⱼ‖ − rᵢ − rⱼ (m).
    pub self_clearance: f32,
    pub self_collision: bool,
}

/// The rule a check applies (spec-world §1.10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionRule {
    /// Scene collision if clearance < buffer (strict) or ≤ buffer.
    pub scene_buffer: f32,
    pub scene_strict: bool,
    /// Self collision if clearance < buffer (always strict, as the official checker).
    pub self_buffer: f32,
}

impl CollisionRule {
    /// Data generation, IK and the planner: sdf < r + 5 mm, self buffer 0.
    pub const PLANNING: CollisionRule = CollisionRule {
        scene_buffer: 0.005,
        scene_strict: true,
        self_buffer: 0.0,
    };
    /// Evaluation and ROPE: sdf ≤ r, margin 0.
    pub const EVALUATION: CollisionRule = CollisionRule {
        scene_buffer: 0.0,
        scene_strict: false,
        self_buffer: 0.0,
    };
}

/// A batched collision check for `batch` configurations against `n_scenes`
/// scenes, recorded as one step: FK, sphere placement, scene SDF, self
/// clearance and the two row minima (7 dispatches, one submit), then one
/// readback each of the minima and the flags.
pub struct CollisionCheck {
    pub batch: usize,
    pub fk: FkStep,
    pub scenes: GpuScenes,
    /// [2, batch]: scene clearance minima, then self clearance minima.
    pub mins: GpuTensor<f32>,
    /// [2, batch]: scene flags, then self flags (1 = collision).
    pub flags: GpuTensor<u32>,
    dispatches: Vec<Dispatch>,
    _buffers: (
        GpuTensor<f32>,
        GpuTensor<f32>,
        GpuTensor<f32>,
        GpuTensor<f32>,
    ),
    _uploads: (
        crate::robot::kinematics::GpuPointSet,
        crate::robot::kinematics::GpuPointSet,
        SelfPairs,
    ),
    readback: Readback,
}

impl CollisionCheck {
    pub fn new(
        gpu: &Gpu,
        robot: &GpuRobot,
        batch: usize,
        n_scenes: usize,
        max_prims: usize,
        rule: CollisionRule,
    ) -> Result<Self> {
        let r = robot.robot();
        let fk = robot.arm_fk(gpu, batch)?;
        let scenes = GpuScenes::new(gpu, n_scenes, max_prims)?;
        let scene_local = robot.upload_spheres(gpu, &r.spheres.scene)?;
        let self_local = robot.upload_spheres(gpu, &r.spheres.self_spheres)?;
        let pairs = SelfPairs::new(gpu, &r.spheres)?;
        let (ns, nself) = (scene_local.len(), self_local.len());
        let scene_world = gpu.zeros::<f32>("scene spheres", &[batch, ns, 4]);
        let self_world = gpu.zeros::<f32>("self spheres", &[batch, nself, 4]);
        let scene_clear = gpu.zeros::<f32>("scene clearance", &[batch, ns]);
        let self_clear = gpu.zeros::<f32>("self clearance", &[batch, nself]);
        let mins = gpu.zeros::<f32>("collision minima", &[2, batch]);
        let flags = gpu.zeros::<u32>("collision flags", &[2, batch]);
        let scene_cmp = if rule.scene_strict {
            Comparison::Below
        } else {
            Comparison::AtOrBelow
        };
        let dispatches = vec![
            robot.place(gpu, &fk, &scene_local, &scene_world, 0, ns)?,
            robot.place(gpu, &fk, &self_local, &self_world, 0, nself)?,
            scenes.points_sdf(gpu, &scene_world, batch, ns, 0, ns, &scene_clear)?,
            pairs.clearance(gpu, &self_world, batch, 0, nself, &self_clear)?,
            row_min(
                gpu,
                &scene_clear,
                batch,
                ns,
                rule.scene_buffer,
                scene_cmp,
                &mins,
                &flags,
                0,
            )?,
            row_min(
                gpu,
                &self_clear,
                batch,
                nself,
                rule.self_buffer,
                Comparison::Below,
                &mins,
                &flags,
                batch,
            )?,
        ];
        Ok(CollisionCheck {
            batch,
            fk,
            scenes,
            mins,
            flags,
            dispatches,
            _buffers: (scene_world, self_world, scene_clear, self_clear),
            _uploads: (scene_local, self_local, pairs),
            readback: Readback::new(),
        })
    }

    /// Records the whole check (FK included) into `rec`.
    pub fn record(&self, rec: &mut Recorder) {
        self.fk.record(rec);
        for d in &self.dispatches {
            rec.dispatch(d);
        }
    }

    /// Checks `batch` configurations (radians, flat): one upload, one submit,
    /// one readback.
    pub fn check(&mut self, gpu: &Gpu, q: &[f32]) -> Result<Vec<CollisionResult>> {
        self.fk.set_configurations(gpu, q)?;
        let mut rec = Recorder::new(gpu, "collision check");
        self.record(&mut rec);
        let mins = rec.read(&self.mins);
        let flags = rec.read(&self.flags);
        let out = rec.run_and_read(&mut self.readback)?;
        let (mins, flags) = (out.get(&mins), out.get(&flags));
        let b = self.batch;
        Ok((0..b)
            .map(|i| CollisionResult {
                scene_clearance: mins[i],
                scene_collision: flags[i] != 0,
                self_clearance: mins[b + i],
                self_collision: flags[b + i] != 0,
            })
            .collect())
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(GpuPrimitive, "Primitive", &[SDF_COMMON, SDF], [centre, size, inv => ["inv0", "inv1", "inv2"], info]);
        assert_mirrors_wgsl!(
            SdfParams,
            "SdfParams",
            &[SDF_COMMON, SDF],
            [
                batch,
                n_points,
                max_prims,
                configs_per_scene,
                point_offset,
                point_stride
            ]
        );
    }
}
