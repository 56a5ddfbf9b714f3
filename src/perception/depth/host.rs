//! The depth camera kernels on the host device (`shaders/depth*.wgsl` over
//! `sdf_common.wgsl`): per (pixel, camera) as the WGSL, in f32 with its
//! formulas, image rows split across rayon's threads.

use std::cell::RefCell;

use rayon::prelude::*;

use super::{DepthParams, GpuCam};
use crate::gpu::HostCall;
use crate::scene::host_sdf::HostPrimitive as Prim;

const NO_HIT: f32 = 3.4e38;

/// Below this many pixel × object tests a call runs on one thread.
const PAR_MIN: usize = 1 << 14;

/// A primitive seen from one camera: the ray origin in its local frame
/// (the same for every pixel, so computed once per row block).
#[derive(Clone, Copy)]
struct Local {
    inv: [[f32; 3]; 3],
    lo: [f32; 3],
    size: [f32; 3],
    cuboid: bool,
}

thread_local! {
    static LOCALS: RefCell<Vec<Local>> = const { RefCell::new(Vec::new()) };
}

#[inline]
fn dot3(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn xyz(v: &[f32; 4]) -> [f32; 3] {
    [v[0], v[1], v[2]]
}

/// `pixel_ray`: R · ((u − cx)/fx, (v − cy)/fy, 1).
#[inline]
fn pixel_ray(c: &GpuCam, u: u32, v: u32) -> [f32; 3] {
    let d = [
        (u as f32 - c.k[2]) / c.k[0],
        (v as f32 - c.k[3]) / c.k[1],
        1.0,
    ];
    [
        dot3(&xyz(&c.rows[0]), &d),
        dot3(&xyz(&c.rows[1]), &d),
        dot3(&xyz(&c.rows[2]), &d),
    ]
}

#[inline]
fn cam_origin(c: &GpuCam) -> [f32; 3] {
    [c.rows[0][3], c.rows[1][3], c.rows[2][3]]
}

fn local(q: &Prim, o: &[f32; 3]) -> Local {
    let e = [o[0] - q.centre[0], o[1] - q.centre[1], o[2] - q.centre[2]];
    let inv = [xyz(&q.inv[0]), xyz(&q.inv[1]), xyz(&q.inv[2])];
    Local {
        lo: [dot3(&inv[0], &e), dot3(&inv[1], &e), dot3(&inv[2], &e)],
        inv,
        size: xyz(&q.size),
        cuboid: q.info[0] == 1,
    }
}

/// `primitive_hit`: the first s ≥ 0 where o + s·d enters (or leaves) the primitive.
fn primitive_hit(q: &Local, d: &[f32; 3]) -> f32 {
    let lo = &q.lo;
    let ld = [dot3(&q.inv[0], d), dot3(&q.inv[1], d), dot3(&q.inv[2], d)];
    if q.cuboid {
        let mut t0 = -NO_HIT;
        let mut t1 = NO_HIT;
        for i in 0..3 {
            let h = q.size[i];
            if ld[i].abs() < 1e-12 {
                if lo[i].abs() > h {
                    return NO_HIT;
                }
                continue;
            }
            let mut a = (-h - lo[i]) / ld[i];
            let mut b = (h - lo[i]) / ld[i];
            if a > b {
                std::mem::swap(&mut a, &mut b);
            }
            t0 = t0.max(a);
            t1 = t1.min(b);
        }
        if t0 > t1 || t1 < 0.0 {
            return NO_HIT;
        }
        return if t0 >= 0.0 { t0 } else { t1 };
    }
    // Cylinder along local z: the side and the two caps.
    let (r, hh) = (q.size[0], q.size[1]);
    let mut best = NO_HIT;
    let a = ld[0] * ld[0] + ld[1] * ld[1];
    if a > 1e-12 {
        let b = 2.0 * (lo[0] * ld[0] + lo[1] * ld[1]);
        let c = lo[0] * lo[0] + lo[1] * lo[1] - r * r;
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            for sgn in [-sq, sq] {
                let t = (-b + sgn) / (2.0 * a);
                let z = lo[2] + t * ld[2];
                if t >= 0.0 && z.abs() <= hh {
                    best = best.min(t);
                }
            }
        }
    }
    if ld[2].abs() > 1e-12 {
        for z in [-hh, hh] {
            let t = (z - lo[2]) / ld[2];
            let x = lo[0] + t * ld[0];
            let y = lo[1] + t * ld[1];
            if t >= 0.0 && x * x + y * y <= r * r {
                best = best.min(t);
            }
        }
    }
    best
}

/// `sphere_hit`.
#[inline]
fn sphere_hit(s: &[f32; 4], o: &[f32; 3], d: &[f32; 3]) -> f32 {
    let oc = [o[0] - s[0], o[1] - s[1], o[2] - s[2]];
    let a = dot3(d, d);
    let b = dot3(&oc, d);
    let c = dot3(&oc, &oc) - s[3] * s[3];
    let disc = b * b - a * c;
    if disc < 0.0 {
        return NO_HIT;
    }
    let sq = disc.sqrt();
    let t0 = (-b - sq) / a;
    let t1 = (-b + sq) / a;
    if t0 >= 0.0 {
        return t0;
    }
    if t1 >= 0.0 {
        return t1;
    }
    NO_HIT
}

/// Image geometry and what the grid covers.
#[derive(Clone, Copy)]
struct Rows {
    /// Pixels per row, rows per camera.
    w: usize,
    h: usize,
    /// Pixels covered per camera (gid.x < npx), cameras covered.
    npx: usize,
    batch: usize,
}

impl Rows {
    fn new(call: &HostCall<'_>, p: &DepthParams) -> Self {
        let [gx, gy, _] = call.workgroups();
        let (w, h) = (p.width as usize, p.height as usize);
        Rows {
            w,
            h,
            npx: (gx as usize * 64).min(w * h),
            batch: (gy as usize).min(p.batch as usize),
        }
    }

    fn is_empty(&self) -> bool {
        self.npx == 0 || self.batch == 0 || self.w == 0
    }

    /// Global row r → (camera, v, pixels of the row the grid covers).
    fn at(&self, r: usize) -> (usize, usize, usize) {
        let (b, v) = (r / self.h, r % self.h);
        (b, v, self.w.min(self.npx.saturating_sub(v * self.w)))
    }
}

/// Runs `row(b, v, len, out_row)` over the rows of one per-pixel output,
/// on rayon's threads when `work` is big enough (a task takes ≥ 4096 pixels:
/// these kernels are light per pixel).
fn rows_one<A: Send>(
    a: &mut [A],
    g: Rows,
    work: usize,
    row: impl Fn(usize, usize, usize, &mut [A]) + Sync,
) {
    let run = |(r, ra): (usize, &mut [A])| {
        let (b, v, len) = g.at(r);
        if len > 0 {
            row(b, v, len, &mut ra[..len]);
        }
    };
    let a = &mut a[..g.batch * g.h * g.w];
    if work < PAR_MIN {
        a.chunks_mut(g.w).enumerate().for_each(run);
    } else {
        a.par_chunks_mut(g.w)
            .with_min_len((4096 / g.w).max(1))
            .enumerate()
            .for_each(run);
    }
}

/// depth_render: depth and segmentation of each pixel of each view.
pub(super) fn depth_render(call: &HostCall<'_>) {
    let p: DepthParams = call.params(5);
    let cams = call.input::<GpuCam>(0);
    let prims = call.input::<Prim>(1);
    let spheres = call.input::<[f32; 4]>(2);
    let depth = call.output::<f32>(3);
    let seg = call.output::<u32>(4);
    let g = Rows::new(call, &p);
    if g.is_empty() {
        return;
    }
    let (mp, ns) = (p.max_prims as usize, p.n_spheres as usize);
    let work = g.batch * g.npx * (mp + ns);
    let total = g.batch * g.h * g.w;
    let row = |(r, (drow, srow)): (usize, (&mut [f32], &mut [u32]))| {
        let (b, v, len) = g.at(r);
        if len == 0 {
            return;
        }
        let c = &cams[b];
        let o = cam_origin(c);
        let drawn = if c.opts[0] == 1 { ns } else { 0 };
        let balls = &spheres[b * ns..b * ns + drawn];
        LOCALS.with(|l| {
            let locals = &mut *l.borrow_mut();
            locals.clear();
            locals.extend(
                prims[b * mp..(b + 1) * mp]
                    .iter()
                    .filter(|q| q.info[0] != 0)
                    .map(|q| local(q, &o)),
            );
            for (u, (dp, sp)) in drow.iter_mut().zip(srow.iter_mut()).enumerate().take(len) {
                let d = pixel_ray(c, u as u32, v as u32);
                let mut best = NO_HIT;
                let mut kind = 0u32;
                for q in locals.iter() {
                    let t = primitive_hit(q, &d);
                    if t < best {
                        best = t;
                        kind = 1;
                    }
                }
                for s in balls {
                    let t = sphere_hit(s, &o, &d);
                    if t < best {
                        best = t;
                        kind = 2;
                    }
                }
                if best > p.max_depth {
                    best = 0.0;
                    kind = 0;
                }
                *dp = best;
                *sp = kind;
            }
        });
    };
    let (depth, seg) = (&mut depth[..total], &mut seg[..total]);
    if work < PAR_MIN {
        depth
            .chunks_mut(g.w)
            .zip(seg.chunks_mut(g.w))
            .enumerate()
            .for_each(row);
    } else {
        depth
            .par_chunks_mut(g.w)
            .zip(seg.par_chunks_mut(g.w))
            .enumerate()
            .for_each(row);
    }
}

/// depth_points: the world point of each scene pixel inside the bounds, else 0.
pub(super) fn depth_points(call: &HostCall<'_>) {
    let p: DepthParams = call.params(4);
    let cams = call.input::<GpuCam>(0);
    let depth = call.input::<f32>(1);
    let seg = call.input::<u32>(2);
    let points = call.output::<[f32; 4]>(3);
    let g = Rows::new(call, &p);
    if g.is_empty() {
        return;
    }
    let (lo, hi) = (p.lo, p.hi);
    let (w, n) = (g.w, g.w * g.h);
    let run = |b: usize, v: usize, len: usize, prow: &mut [[f32; 4]]| {
        let c = &cams[b];
        let o = cam_origin(c);
        let base = b * n + v * w;
        for (u, out) in prow.iter_mut().enumerate().take(len) {
            let i = base + u;
            let z = depth[i];
            let mut r = [0.0f32; 4];
            if seg[i] == 1 && z > 0.0 && z <= p.max_depth {
                let d = pixel_ray(c, u as u32, v as u32);
                let x = [o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]];
                if (0..3).all(|k| x[k] >= lo[k] && x[k] <= hi[k]) {
                    r = [x[0], x[1], x[2], 1.0];
                }
            }
            *out = r;
        }
    };
    rows_one(points, g, g.batch * g.npx * 4, run);
}

/// depth_mask: drops (zeroes) each point within robot_margin of a robot sphere.
pub(super) fn depth_mask(call: &HostCall<'_>) {
    let p: DepthParams = call.params(2);
    let spheres = call.input::<[f32; 4]>(0);
    let points = call.output::<[f32; 4]>(1);
    let g = Rows::new(call, &p);
    if g.is_empty() {
        return;
    }
    let ns = p.n_spheres as usize;
    let margin = p.robot_margin;
    let run = |b: usize, _v: usize, len: usize, prow: &mut [[f32; 4]]| {
        let balls = &spheres[b * ns..(b + 1) * ns];
        for q in prow.iter_mut().take(len) {
            if q[3] == 0.0 {
                continue;
            }
            let hit = balls.iter().any(|s| {
                let (dx, dy, dz) = (q[0] - s[0], q[1] - s[1], q[2] - s[2]);
                (dx * dx + dy * dy + dz * dz).sqrt() < s[3] + margin
            });
            if hit {
                *q = [0.0; 4];
            }
        }
    };
    rows_one(points, g, g.batch * g.npx * ns.max(1), run);
}
