//! The collision shapes (sphere, box, cylinder, capsule, mesh) and their
//! geometry: signed distance, surface samples, candidate centres, check points.

use std::path::Path;

use glam::{DVec2, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

use super::cover::cover;
use super::mesh::{mesh_path, read_stl, Mesh};

/// Most surface samples one shape may need (a bound too small for a large
/// shape is refused instead of running for minutes).
const MAX_SAMPLES: usize = 400_000;
/// Most candidate centres per shape (the grid coarsens above this).
const MAX_CANDIDATES: usize = 12_000;

/// A collision shape in its own frame (cylinders and capsules along z,
/// centred).
#[derive(Clone, Debug)]
pub(super) enum Shape {
    Sphere { r: f64 },
    Box { half: DVec3 },
    Cylinder { r: f64, hl: f64 },
    Capsule { r: f64, hl: f64 },
    Mesh(Mesh),
}

impl Shape {
    pub(super) fn from_urdf(g: &urdf_rs::Geometry, urdf_dir: &Path, what: &str) -> Result<Shape> {
        let bad = |message: String| Error::Format {
            what: what.into(),
            message,
        };
        let positive = |v: f64, name: &str| -> Result<f64> {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(bad(format!("{name} {v} is not a positive length")))
            }
        };
        Ok(match g {
            urdf_rs::Geometry::Sphere { radius } => Shape::Sphere {
                r: positive(*radius, "sphere radius")?,
            },
            urdf_rs::Geometry::Box { size } => {
                let [x, y, z] = size.0;
                Shape::Box {
                    half: 0.5
                        * DVec3::new(
                            positive(x, "box size x")?,
                            positive(y, "box size y")?,
                            positive(z, "box size z")?,
                        ),
                }
            }
            urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                r: positive(*radius, "cylinder radius")?,
                hl: 0.5 * positive(*length, "cylinder length")?,
            },
            urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                r: positive(*radius, "capsule radius")?,
                hl: 0.5 * positive(*length, "capsule length")?,
            },
            urdf_rs::Geometry::Mesh { filename, scale } => {
                let scale = match scale {
                    None => DVec3::ONE,
                    Some(s) => DVec3::new(
                        positive(s.0[0], "mesh scale x")?,
                        positive(s.0[1], "mesh scale y")?,
                        positive(s.0[2], "mesh scale z")?,
                    ),
                };
                let path = mesh_path(filename, urdf_dir);
                let tris = read_stl(&path)?
                    .into_iter()
                    .map(|t| t.map(|v| v * scale))
                    .collect();
                Shape::Mesh(Mesh::new(tris))
            }
        })
    }

    /// Refuses a shape whose surface grid at this bound would be huge.
    pub(super) fn check_size(&self, e: f64, what: &str) -> Result<()> {
        let s = sample_spacing(e);
        let n = self.area() / (s * s);
        if n > MAX_SAMPLES as f64 {
            return Err(Error::invalid(
                "max_error",
                format!(
                    "{e:.4} m is too small for {what} (surface {:.3} m² would need ~{n:.0} samples, at most {MAX_SAMPLES})",
                    self.area()
                ),
            ));
        }
        Ok(())
    }

    /// Signed distance: negative inside (minus the depth), exact for the
    /// primitives; for a mesh, the distance to its triangles, negative inside
    /// a closed mesh.
    pub(super) fn sdf(&self, p: DVec3) -> f64 {
        match self {
            Shape::Sphere { r } => p.length() - r,
            Shape::Box { half } => {
                let q = p.abs() - *half;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
            }
            Shape::Cylinder { r, hl } => {
                let d = DVec2::new(p.truncate().length() - r, p.z.abs() - hl);
                d.max(DVec2::ZERO).length() + d.max_element().min(0.0)
            }
            Shape::Capsule { r, hl } => {
                (p - DVec3::new(0.0, 0.0, p.z.clamp(-hl, *hl))).length() - r
            }
            Shape::Mesh(m) => m.sdf(p),
        }
    }

    fn bounds(&self) -> (DVec3, DVec3) {
        let h = match self {
            Shape::Sphere { r } => DVec3::splat(*r),
            Shape::Box { half } => *half,
            Shape::Cylinder { r, hl } => DVec3::new(*r, *r, *hl),
            Shape::Capsule { r, hl } => DVec3::new(*r, *r, hl + r),
            Shape::Mesh(m) => return (m.lo, m.hi),
        };
        (-h, h)
    }

    fn area(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Shape::Sphere { r } => 4.0 * PI * r * r,
            Shape::Box { half: h } => 8.0 * (h.x * h.y + h.y * h.z + h.x * h.z),
            Shape::Cylinder { r, hl } => 2.0 * PI * r * (2.0 * hl) + 2.0 * PI * r * r,
            Shape::Capsule { r, hl } => 2.0 * PI * r * (2.0 * hl) + 4.0 * PI * r * r,
            Shape::Mesh(m) => m.area(),
        }
    }

    /// Spheres (centre, radius) in the shape's frame covering its surface,
    /// each reaching at most `e` beyond it.
    pub(super) fn fit(&self, e: f64) -> Vec<(DVec3, f64)> {
        if let Shape::Sphere { r } = self {
            return vec![(DVec3::ZERO, *r)];
        }
        let delta = 0.25 * e;
        let samples = self.surface_grid(delta);
        let candidates: Vec<(DVec3, f64)> = self
            .candidate_centres(e)
            .into_iter()
            .filter_map(|c| {
                let d = self.sdf(c);
                (d < 0.0).then_some((c, e - d))
            })
            .collect();
        cover(&samples, delta, &candidates, |q| {
            (q, e - self.sdf(q).max(0.0))
        })
    }

    /// Points on (or, clamped, onto) the surface such that every surface
    /// point lies within `delta` of one.
    fn surface_grid(&self, delta: f64) -> Vec<DVec3> {
        use std::f64::consts::{FRAC_PI_2, PI};
        let s = delta * std::f64::consts::SQRT_2 * 0.95;
        let cells = |len: f64| ((len / s).ceil() as usize).max(1);
        let centres = |lo: f64, hi: f64| {
            let n = cells(hi - lo);
            (0..n).map(move |i| lo + (hi - lo) * (i as f64 + 0.5) / n as f64)
        };
        let mut out = Vec::new();
        let side = |r: f64, hl: f64, out: &mut Vec<DVec3>| {
            for phi in centres(0.0, 2.0 * PI * r).map(|a| a / r) {
                for z in centres(-hl, hl) {
                    out.push(DVec3::new(r * phi.cos(), r * phi.sin(), z));
                }
            }
        };
        match self {
            Shape::Sphere { r } | Shape::Capsule { r, .. } => {
                let hl = match self {
                    Shape::Capsule { hl, .. } => *hl,
                    _ => 0.0,
                };
                if hl > 0.0 {
                    side(*r, hl, &mut out);
                }
                // Two caps in latitude bands, each band's rings as long as its widest.
                let bands = cells(FRAC_PI_2 * r);
                for i in 0..bands {
                    let (t0, t1) = (
                        FRAC_PI_2 * i as f64 / bands as f64,
                        FRAC_PI_2 * (i + 1) as f64 / bands as f64,
                    );
                    let t = 0.5 * (t0 + t1);
                    let ring = cells(2.0 * PI * r * t1.sin());
                    for j in 0..ring {
                        let phi = 2.0 * PI * (j as f64 + 0.5) / ring as f64;
                        let u = DVec3::new(t.sin() * phi.cos(), t.sin() * phi.sin(), t.cos());
                        out.push(DVec3::new(0.0, 0.0, hl) + r * u);
                        out.push(DVec3::new(0.0, 0.0, -hl) + r * DVec3::new(u.x, u.y, -u.z));
                    }
                }
            }
            Shape::Box { half: h } => {
                for k in 0..3 {
                    let (u, v) = ((k + 1) % 3, (k + 2) % 3);
                    for a in centres(-h[u], h[u]) {
                        for b in centres(-h[v], h[v]) {
                            for sign in [-1.0, 1.0] {
                                let mut p = DVec3::ZERO;
                                p[k] = sign * h[k];
                                p[u] = a;
                                p[v] = b;
                                out.push(p);
                            }
                        }
                    }
                }
            }
            Shape::Cylinder { r, hl } => {
                side(*r, *hl, &mut out);
                for x in centres(-r, *r) {
                    for y in centres(-r, *r) {
                        let mut q = DVec2::new(x, y);
                        // Cells reaching into the disk, their centres clamped onto it.
                        if q.length() > r + s * std::f64::consts::FRAC_1_SQRT_2 {
                            continue;
                        }
                        if q.length() > *r {
                            q *= r / q.length();
                        }
                        out.push(DVec3::new(q.x, q.y, *hl));
                        out.push(DVec3::new(q.x, q.y, -hl));
                    }
                }
            }
            Shape::Mesh(m) => m.surface_grid(delta, &mut out),
        }
        out
    }

    /// Candidate sphere centres: a grid over the bounds plus the medial
    /// points where the deepest spheres sit.
    fn candidate_centres(&self, e: f64) -> Vec<DVec3> {
        let (lo, hi) = self.bounds();
        let ext = hi - lo;
        let volume = ext.x * ext.y * ext.z;
        let g = (0.5 * e).max((volume / MAX_CANDIDATES as f64).cbrt());
        let n = |len: f64| ((len / g).ceil() as usize).max(1);
        let (nx, ny, nz) = (n(ext.x), n(ext.y), n(ext.z));
        let at = |i: usize, n: usize, k: usize| lo[k] + ext[k] * (i as f64 + 0.5) / n as f64;
        let mut out = Vec::with_capacity(nx * ny * nz);
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    out.push(DVec3::new(at(i, nx, 0), at(j, ny, 1), at(k, nz, 2)));
                }
            }
        }
        let line = |a: f64, b: f64| {
            let m = ((b - a) / (0.5 * g)).ceil().max(1.0) as usize;
            (0..=m).map(move |i| a + (b - a) * i as f64 / m as f64)
        };
        match self {
            Shape::Cylinder { hl, .. } | Shape::Capsule { hl, .. } => {
                out.extend(line(-hl, *hl).map(|z| DVec3::new(0.0, 0.0, z)));
            }
            Shape::Box { half } => {
                // The mid-plane across the thinnest side.
                let k = (0..3)
                    .min_by(|&a, &b| half[a].total_cmp(&half[b]))
                    .unwrap_or(2);
                let (u, v) = ((k + 1) % 3, (k + 2) % 3);
                for a in line(-half[u], half[u]) {
                    for b in line(-half[v], half[v]) {
                        let mut p = DVec3::ZERO;
                        p[u] = a;
                        p[v] = b;
                        out.push(p);
                    }
                }
            }
            _ => {}
        }
        out
    }

    /// Seeded random surface points, with a tenth on the edges (box edges,
    /// cylinder rims, mesh edges) where a cover is hardest.
    pub(super) fn check_points(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<DVec3> {
        use std::f64::consts::PI;
        let unit = |rng: &mut ChaCha8Rng| {
            let z: f64 = rng.random_range(-1.0..=1.0);
            let phi: f64 = rng.random_range(0.0..2.0 * PI);
            let rho = (1.0 - z * z).max(0.0).sqrt();
            DVec3::new(rho * phi.cos(), rho * phi.sin(), z)
        };
        (0..n)
            .map(|i| {
                let edge = i % 10 == 0;
                match self {
                    Shape::Sphere { r } => *r * unit(rng),
                    Shape::Capsule { r, hl } => {
                        let side = 2.0 * hl;
                        let caps = 2.0 * r;
                        if rng.random_range(0.0..side + caps) < side {
                            let phi: f64 = rng.random_range(0.0..2.0 * PI);
                            DVec3::new(r * phi.cos(), r * phi.sin(), rng.random_range(-hl..=*hl))
                        } else {
                            let u = unit(rng);
                            DVec3::new(0.0, 0.0, hl.copysign(u.z)) + *r * u
                        }
                    }
                    Shape::Box { half: h } => {
                        let mut p = DVec3::new(
                            rng.random_range(-h.x..=h.x),
                            rng.random_range(-h.y..=h.y),
                            rng.random_range(-h.z..=h.z),
                        );
                        let k = if edge {
                            // Two coordinates on faces: an edge.
                            let free = rng.random_range(0..3);
                            for a in 0..3 {
                                if a != free {
                                    p[a] = if rng.random::<bool>() { h[a] } else { -h[a] };
                                }
                            }
                            return p;
                        } else {
                            let areas = [h.y * h.z, h.x * h.z, h.x * h.y];
                            let t = rng.random_range(0.0..areas.iter().sum::<f64>());
                            if t < areas[0] {
                                0
                            } else if t < areas[0] + areas[1] {
                                1
                            } else {
                                2
                            }
                        };
                        p[k] = if rng.random::<bool>() { h[k] } else { -h[k] };
                        p
                    }
                    Shape::Cylinder { r, hl } => {
                        let phi: f64 = rng.random_range(0.0..2.0 * PI);
                        let (c, s) = (phi.cos(), phi.sin());
                        let end = if rng.random::<bool>() { *hl } else { -hl };
                        if edge {
                            return DVec3::new(r * c, r * s, end);
                        }
                        if rng.random_range(0.0..2.0 * hl + r) < 2.0 * hl {
                            DVec3::new(r * c, r * s, rng.random_range(-hl..=*hl))
                        } else {
                            let rho = r * rng.random::<f64>().sqrt();
                            DVec3::new(rho * c, rho * s, end)
                        }
                    }
                    Shape::Mesh(m) => m.random_point(rng, edge),
                }
            })
            .collect()
    }
}

/// The surface grid spacing for bound `e`.
fn sample_spacing(e: f64) -> f64 {
    0.25 * e * std::f64::consts::SQRT_2 * 0.95
}
