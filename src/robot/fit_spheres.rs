//! A sphere model fitted to a URDF's `<collision>` geometry (boxes,
//! cylinders, capsules, spheres, STL meshes), in each link's frame, written in
//! cuRobo's `collision_spheres` YAML format.
//!
//! The contract, checked on every fit and reported in [`SphereFit`]:
//! - **cover**: every point of each shape's surface lies inside some sphere of
//!   its link (checked on seeded random surface points, edges and rims
//!   included);
//! - **tight**: no sphere reaches more than `max_error` metres beyond its
//!   shape.
//!
//! How: a sphere centred at a point `x` at depth `d` inside a shape (distance
//! to its boundary) reaches at most `r − d` beyond it, because the ball of
//! radius `d` about `x` lies in the shape, so a ball of radius `d + e` lies in
//! the shape grown by `e`. Every candidate centre (a grid inside the shape,
//! plus its medial points: a cylinder's axis, a box's mid-plane) therefore gets
//! the radius `depth + e`, and a greedy set cover picks candidates until the
//! surface samples are covered. The samples are a grid on the surface whose
//! cells are at most `δ = e/4` from a sample, and a sample counts as covered
//! only `δ` inside a sphere, so the whole surface between samples is covered
//! too. Samples no candidate covers get a sphere of radius `e` on the surface
//! (meshes that are not closed have no inside and are covered that way).
//! Redundant spheres are dropped last. Centres are written to 1 µm, radii
//! rounded up to keep the cover; the fit leaves room for that in the bound.
//!
//! Everything is deterministic: the same URDF and bound give the same bytes.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::robot::chain::rpy_matrix;

/// The default bound on how far a sphere may reach beyond its shape, metres.
pub const DEFAULT_MAX_ERROR: f64 = 0.01;

/// Output resolution of centres and radii, metres.
const RESOLUTION: f64 = 1e-6;
/// Most surface samples one shape may need (a bound too small for a large
/// shape is refused instead of running for minutes).
const MAX_SAMPLES: usize = 400_000;
/// Most candidate centres per shape (the grid coarsens above this).
const MAX_CANDIDATES: usize = 12_000;
/// Random surface points per shape in the coverage check.
const CHECK_POINTS: usize = 4000;
/// Points per sphere in the measured protrusion.
const PROTRUSION_POINTS: usize = 256;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitSphere {
    /// In the link frame, metres.
    pub center: [f64; 3],
    pub radius: f64,
}

#[derive(Clone, Debug)]
pub struct LinkSpheres {
    pub link: String,
    pub spheres: Vec<FitSphere>,
}

/// A fitted sphere model and its checks.
#[derive(Clone, Debug)]
pub struct SphereFit {
    /// The bound asked for.
    pub max_error: f64,
    /// Links with collision geometry, in URDF order.
    pub links: Vec<LinkSpheres>,
    /// Largest `radius − depth(centre)` over the spheres: an upper bound on how
    /// far any sphere reaches beyond its shape (exact for convex shapes).
    pub protrusion_bound: f64,
    /// Largest distance beyond its shape of points sampled on the spheres.
    pub max_protrusion: f64,
    /// Surface points checked for coverage, and how many no sphere held.
    pub coverage_points: usize,
    pub uncovered_points: usize,
    /// Largest `distance to the nearest sphere centre − its radius` over the
    /// checked points (≤ 0: all covered).
    pub worst_gap: f64,
}

impl SphereFit {
    pub fn sphere_count(&self) -> usize {
        self.links.iter().map(|l| l.spheres.len()).sum()
    }

    /// Whether the cover check passed and the protrusion stayed in the bound.
    pub fn holds(&self) -> bool {
        self.uncovered_points == 0
            && self.protrusion_bound <= self.max_error
            && self.max_protrusion <= self.max_error
    }

    /// cuRobo's format: `collision_spheres: {link: [{center: [x, y, z], radius: r}]}`.
    pub fn to_curobo_yaml(&self) -> String {
        let mut out = String::from("collision_spheres:\n");
        for link in &self.links {
            out.push_str(&format!("  {}:\n", yaml_key(&link.link)));
            for s in &link.spheres {
                let [x, y, z] = s.center.map(plain);
                out.push_str(&format!(
                    "    - center: [{x}, {y}, {z}]\n      radius: {}\n",
                    plain(s.radius)
                ));
            }
        }
        out
    }
}

/// A number as YAML writes it back: shortest round-trip form, no `-0`.
fn plain(v: f64) -> f64 {
    if v == 0.0 {
        0.0
    } else {
        v
    }
}

fn yaml_key(name: &str) -> String {
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/'))
        && !name.starts_with(['-', '.']);
    if plain {
        name.to_string()
    } else {
        // A JSON string is a YAML double-quoted scalar.
        serde_json::to_string(name).unwrap_or_else(|_| format!("{name:?}"))
    }
}

/// Fits spheres to every link's collision geometry. Mesh file names are
/// resolved relative to `urdf_dir` (`package://name/rest` as `urdf_dir/rest`).
pub fn fit_spheres(urdf_text: &str, urdf_dir: &Path, max_error: f64) -> Result<SphereFit> {
    if !(max_error.is_finite() && max_error > 10.0 * RESOLUTION) {
        return Err(Error::invalid(
            "max_error",
            format!(
                "{max_error} m: expected a finite bound above {} m",
                10.0 * RESOLUTION
            ),
        ));
    }
    let urdf = urdf_rs::read_from_string(urdf_text).map_err(|e| Error::Format {
        what: "URDF".into(),
        message: e.to_string(),
    })?;
    // Room for the output rounding (centre ≤ 0.87 µm, radius + 2 µm).
    let e = max_error - 3.0 * RESOLUTION;

    // Read every shape before any fitting: a bad mesh fails fast.
    let mut shaped: Vec<(String, Vec<(Shape, DMat4)>)> = Vec::new();
    for link in &urdf.links {
        let mut shapes = Vec::new();
        for (k, c) in link.collision.iter().enumerate() {
            let what = format!("link {:?} collision {k}", link.name);
            let shape = Shape::from_urdf(&c.geometry, urdf_dir, &what)?;
            let (xyz, rpy) = (c.origin.xyz.0, c.origin.rpy.0);
            if xyz.iter().chain(&rpy).any(|v| !v.is_finite()) {
                return Err(Error::Format {
                    what,
                    message: format!("origin xyz {xyz:?} rpy {rpy:?} is not finite"),
                });
            }
            let pose = DMat4::from_rotation_translation(
                DQuat::from_mat3(&rpy_matrix(rpy)),
                DVec3::from(xyz),
            );
            shape.check_size(e, &what)?;
            shapes.push((shape, pose));
        }
        if !shapes.is_empty() {
            shaped.push((link.name.clone(), shapes));
        }
    }

    let mut fit = SphereFit {
        max_error,
        links: Vec::new(),
        protrusion_bound: 0.0,
        max_protrusion: 0.0,
        coverage_points: 0,
        uncovered_points: 0,
        worst_gap: f64::NEG_INFINITY,
    };
    for (li, (name, shapes)) in shaped.iter().enumerate() {
        let mut spheres = Vec::new();
        for (shape, pose) in shapes {
            let inverse = pose.inverse();
            for (c, r) in shape.fit(e) {
                let s = rounded(pose.transform_point3(c), r);
                let local = inverse.transform_point3(DVec3::from(s.center));
                fit.protrusion_bound = fit.protrusion_bound.max(s.radius + shape.sdf(local));
                fit.max_protrusion = fit
                    .max_protrusion
                    .max(sampled_protrusion(shape, local, s.radius));
                spheres.push(s);
            }
        }
        // The cover, on random points of each shape's surface.
        for (si, (shape, pose)) in shapes.iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(((li as u64) << 32) | si as u64);
            for p in shape.check_points(&mut rng, CHECK_POINTS) {
                let p = pose.transform_point3(p);
                let gap = spheres
                    .iter()
                    .map(|s| (p - DVec3::from(s.center)).length() - s.radius)
                    .fold(f64::INFINITY, f64::min);
                fit.coverage_points += 1;
                if gap > 1e-12 {
                    fit.uncovered_points += 1;
                }
                fit.worst_gap = fit.worst_gap.max(gap);
            }
        }
        fit.links.push(LinkSpheres {
            link: name.clone(),
            spheres,
        });
    }
    Ok(fit)
}

fn rounded(c: DVec3, r: f64) -> FitSphere {
    // Divided by an exact 10⁶: the nearest double to the decimal written.
    let scale = 1.0 / RESOLUTION;
    let round = |v: f64| (v * scale).round() / scale;
    FitSphere {
        center: [round(c.x), round(c.y), round(c.z)],
        // Up by at least the centre's move, so nothing covered is lost.
        radius: ((r * scale).ceil() + 1.0) / scale,
    }
}

/// Largest distance beyond `shape` of points spread over the sphere.
fn sampled_protrusion(shape: &Shape, c: DVec3, r: f64) -> f64 {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..PROTRUSION_POINTS)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / PROTRUSION_POINTS as f64;
            let rho = (1.0 - z * z).sqrt();
            let phi = golden * i as f64;
            let u = DVec3::new(rho * phi.cos(), rho * phi.sin(), z);
            shape.sdf(c + r * u).max(0.0)
        })
        .fold(0.0, f64::max)
}

/// A collision shape in its own frame (cylinders and capsules along z,
/// centred).
#[derive(Clone, Debug)]
enum Shape {
    Sphere { r: f64 },
    Box { half: DVec3 },
    Cylinder { r: f64, hl: f64 },
    Capsule { r: f64, hl: f64 },
    Mesh(Mesh),
}

impl Shape {
    fn from_urdf(g: &urdf_rs::Geometry, urdf_dir: &Path, what: &str) -> Result<Shape> {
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
    fn check_size(&self, e: f64, what: &str) -> Result<()> {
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
    fn sdf(&self, p: DVec3) -> f64 {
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
    fn fit(&self, e: f64) -> Vec<(DVec3, f64)> {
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
    fn check_points(&self, rng: &mut ChaCha8Rng, n: usize) -> Vec<DVec3> {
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

/// Greedy set cover of `samples` (each covered once `margin` inside a
/// sphere) by `candidates`; samples left over get `fallback(sample)`. Then
/// spheres whose samples all lie in others are dropped, last picked first.
fn cover(
    samples: &[DVec3],
    margin: f64,
    candidates: &[(DVec3, f64)],
    fallback: impl Fn(DVec3) -> (DVec3, f64),
) -> Vec<(DVec3, f64)> {
    let cell = candidates
        .iter()
        .map(|c| c.1)
        .fold(0.0, f64::max)
        .max(4.0 * margin)
        * 0.5;
    let key = |p: DVec3| {
        let q = (p / cell).floor();
        (q.x as i64, q.y as i64, q.z as i64)
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<u32>> = HashMap::new();
    for (i, &p) in samples.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i as u32);
    }
    let inside = |c: DVec3, r: f64, out: &mut Vec<u32>| {
        out.clear();
        let reach = r - margin;
        if reach <= 0.0 {
            return;
        }
        let (lo, hi) = (key(c - DVec3::splat(reach)), key(c + DVec3::splat(reach)));
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                for z in lo.2..=hi.2 {
                    if let Some(ids) = grid.get(&(x, y, z)) {
                        out.extend(ids.iter().filter(|&&i| {
                            (samples[i as usize] - c).length_squared() <= reach * reach
                        }));
                    }
                }
            }
        }
    };

    let mut covered = vec![false; samples.len()];
    let mut left = samples.len();
    let mut ids = Vec::new();
    let mut heap: BinaryHeap<(usize, Reverse<usize>)> = BinaryHeap::new();
    for (i, &(c, r)) in candidates.iter().enumerate() {
        inside(c, r, &mut ids);
        if !ids.is_empty() {
            heap.push((ids.len(), Reverse(i)));
        }
    }
    let mut chosen: Vec<(DVec3, f64)> = Vec::new();
    while left > 0 {
        let Some((stale, Reverse(i))) = heap.pop() else {
            break;
        };
        let (c, r) = candidates[i];
        inside(c, r, &mut ids);
        let gain = ids.iter().filter(|&&k| !covered[k as usize]).count();
        if gain == 0 {
            continue;
        }
        let next = heap.peek().map_or(0, |t| t.0);
        if gain < stale && gain < next {
            heap.push((gain, Reverse(i)));
            continue;
        }
        for &k in &ids {
            if !covered[k as usize] {
                covered[k as usize] = true;
                left -= 1;
            }
        }
        chosen.push((c, r));
    }
    for (k, &p) in samples.iter().enumerate() {
        if !covered[k] {
            let (c, r) = fallback(p);
            inside(c, r, &mut ids);
            for &j in &ids {
                covered[j as usize] = true;
            }
            covered[k] = true;
            chosen.push((c, r));
        }
    }

    // Drop spheres whose samples others cover too, the last (smallest gain) first.
    let held: Vec<Vec<u32>> = chosen
        .iter()
        .map(|&(c, r)| {
            let mut v = Vec::new();
            inside(c, r, &mut v);
            v
        })
        .collect();
    let mut count = vec![0u32; samples.len()];
    for v in &held {
        for &k in v {
            count[k as usize] += 1;
        }
    }
    let mut keep = vec![true; chosen.len()];
    for i in (0..chosen.len()).rev() {
        // A fallback sphere may hold only its own sample (margin > radius):
        // never dropped then, as `held` is empty.
        if !held[i].is_empty() && held[i].iter().all(|&k| count[k as usize] > 1) {
            keep[i] = false;
            for &k in &held[i] {
                count[k as usize] -= 1;
            }
        }
    }
    chosen
        .into_iter()
        .zip(keep)
        .filter_map(|(s, k)| k.then_some(s))
        .collect()
}

/// Where a URDF mesh file name points.
fn mesh_path(filename: &str, urdf_dir: &Path) -> PathBuf {
    if let Some(rest) = filename.strip_prefix("file://") {
        return PathBuf::from(rest);
    }
    if let Some(rest) = filename.strip_prefix("package://") {
        let rest = rest.split_once('/').map_or(rest, |(_, r)| r);
        return urdf_dir.join(rest);
    }
    urdf_dir.join(filename)
}

/// An STL file's triangles (binary or ASCII).
pub fn read_stl(path: &Path) -> Result<Vec<[DVec3; 3]>> {
    let what = || path.display().to_string();
    let is_stl = path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("stl"));
    if !is_stl {
        return Err(Error::Format {
            what: what(),
            message: "mesh format not supported: expected an STL file (.stl, binary or ASCII)"
                .into(),
        });
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |message: String| Error::Format {
        what: what(),
        message,
    };
    let binary_count = (bytes.len() >= 84)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize)
        .filter(|&n| bytes.len() == 84 + 50 * n);
    let tris: Vec<[DVec3; 3]> = if let Some(n) = binary_count {
        let f = |o: usize| {
            f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as f64
        };
        (0..n)
            .map(|t| {
                let o = 84 + 50 * t + 12;
                [0, 1, 2].map(|v| {
                    let o = o + 12 * v;
                    DVec3::new(f(o), f(o + 4), f(o + 8))
                })
            })
            .collect()
    } else {
        let text = std::str::from_utf8(&bytes)
            .ok()
            .filter(|t| t.trim_start().starts_with("solid"))
            .ok_or_else(|| {
                bad("not an STL file: neither binary (84-byte header and 50 bytes a triangle) nor ASCII (\"solid ...\")".into())
            })?;
        let mut words = text.split_whitespace();
        let mut vertices = Vec::new();
        while let Some(w) = words.next() {
            if w.eq_ignore_ascii_case("vertex") {
                let mut v = [0.0; 3];
                for x in &mut v {
                    *x = words
                        .next()
                        .and_then(|s| s.parse::<f64>().ok())
                        .ok_or_else(|| {
                            bad(format!("vertex {} is not three numbers", vertices.len()))
                        })?;
                }
                vertices.push(DVec3::from(v));
            }
        }
        if vertices.len() % 3 != 0 {
            return Err(bad(format!(
                "{} vertices is not a whole number of triangles",
                vertices.len()
            )));
        }
        vertices.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
    };
    if tris.is_empty() {
        return Err(bad("no triangles".into()));
    }
    if let Some(t) = tris.iter().position(|t| t.iter().any(|v| !v.is_finite())) {
        return Err(bad(format!(
            "triangle {t} has a coordinate that is not finite"
        )));
    }
    Ok(tris)
}

/// A triangle mesh; `closed` when every edge joins exactly two triangles,
/// which gives it an inside.
#[derive(Clone, Debug)]
struct Mesh {
    tris: Vec<[DVec3; 3]>,
    closed: bool,
    lo: DVec3,
    hi: DVec3,
}

impl Mesh {
    fn new(tris: Vec<[DVec3; 3]>) -> Mesh {
        let bits = |v: DVec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
        let mut edges: HashMap<([u64; 3], [u64; 3]), u32> = HashMap::new();
        for t in &tris {
            for k in 0..3 {
                let (a, b) = (bits(t[k]), bits(t[(k + 1) % 3]));
                *edges
                    .entry(if a < b { (a, b) } else { (b, a) })
                    .or_default() += 1;
            }
        }
        let closed = edges.values().all(|&n| n == 2);
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for v in tris.iter().flatten() {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        Mesh {
            tris,
            closed,
            lo,
            hi,
        }
    }

    fn area(&self) -> f64 {
        self.tris
            .iter()
            .map(|t| 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length())
            .sum()
    }

    fn sdf(&self, p: DVec3) -> f64 {
        let d = self
            .tris
            .iter()
            .map(|t| (closest_on_triangle(p, t) - p).length_squared())
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        if self.closed && self.inside(p) {
            -d
        } else {
            d
        }
    }

    /// Majority of three ray parities (a ray through an edge miscounts).
    fn inside(&self, p: DVec3) -> bool {
        let dirs = [
            DVec3::new(0.5773, 0.5774, 0.5775),
            DVec3::new(-0.6234, 0.2345, 0.7458),
            DVec3::new(0.1357, -0.8642, -0.4848),
        ];
        dirs.iter()
            .filter(|d| self.tris.iter().filter(|t| ray_hits(p, **d, t)).count() % 2 == 1)
            .count()
            >= 2
    }

    /// Each triangle split into m² with edges ≤ `delta`; their corners (any
    /// point of a triangle is within its longest edge of each corner).
    fn surface_grid(&self, delta: f64, out: &mut Vec<DVec3>) {
        for [a, b, c] in &self.tris {
            let longest = (*b - *a)
                .length()
                .max((*c - *b).length())
                .max((*a - *c).length());
            let m = ((longest / delta).ceil() as usize).max(1);
            for i in 0..=m {
                for j in 0..=m - i {
                    let (u, v) = (i as f64 / m as f64, j as f64 / m as f64);
                    out.push(*a + u * (*b - *a) + v * (*c - *a));
                }
            }
        }
    }

    fn random_point(&self, rng: &mut ChaCha8Rng, edge: bool) -> DVec3 {
        // Triangles by area (a linear scan: the meshes here are small).
        let areas: Vec<f64> = self
            .tris
            .iter()
            .map(|t| (t[1] - t[0]).cross(t[2] - t[0]).length())
            .collect();
        let mut x = rng.random_range(0.0..areas.iter().sum::<f64>().max(f64::MIN_POSITIVE));
        let t = areas
            .iter()
            .position(|&a| {
                x -= a;
                x < 0.0
            })
            .unwrap_or(self.tris.len() - 1);
        let [a, b, c] = self.tris[t];
        let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
        if edge {
            v = 0.0;
        } else if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        a + u * (b - a) + v * (c - a)
    }
}

/// Möller–Trumbore: does the ray from `o` along `d` cross triangle `t`?
fn ray_hits(o: DVec3, d: DVec3, t: &[DVec3; 3]) -> bool {
    let (e1, e2) = (t[1] - t[0], t[2] - t[0]);
    let h = d.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-14 {
        return false;
    }
    let s = o - t[0];
    let u = s.dot(h) / det;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    e2.dot(q) / det > 0.0
}

/// The point of triangle `t` nearest `p` (Ericson, Real-Time Collision Detection §5.1.5).
fn closest_on_triangle(p: DVec3, t: &[DVec3; 3]) -> DVec3 {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder, removed when dropped (also when the test fails).
    struct Scratch(PathBuf);
    impl Scratch {
        fn new(name: &str) -> Scratch {
            let p = std::env::temp_dir()
                .join(format!("avoid-fit-spheres-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).unwrap();
            Scratch(p)
        }
    }
    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn one_link(collisions: &[&str]) -> String {
        let c: String = collisions
            .iter()
            .map(|c| format!("<collision>{c}</collision>"))
            .collect();
        format!(r#"<robot name="t"><link name="a">{c}</link></robot>"#)
    }

    fn assert_holds(fit: &SphereFit) {
        assert!(fit.coverage_points > 0);
        assert_eq!(fit.uncovered_points, 0, "worst gap {}", fit.worst_gap);
        assert!(fit.worst_gap <= 1e-12, "{}", fit.worst_gap);
        assert!(
            fit.protrusion_bound <= fit.max_error,
            "bound {} > {}",
            fit.protrusion_bound,
            fit.max_error
        );
        assert!(fit.max_protrusion <= fit.protrusion_bound + 1e-12);
        assert!(fit.holds());
    }

    /// The test's own check, not the fit's: `n` seeded points from `point`
    /// (link frame) lie in some sphere; sphere surface points lie within
    /// `max_error` of the shape by the test's own signed distance `sdf`
    /// (link frame).
    fn check_independently(
        fit: &SphereFit,
        seed: u64,
        n: usize,
        point: impl Fn(&mut ChaCha8Rng) -> DVec3,
        sdf: impl Fn(DVec3) -> f64,
    ) {
        let spheres = &fit.links[0].spheres;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..n {
            let p = point(&mut rng);
            let covered = spheres
                .iter()
                .any(|s| (p - DVec3::from(s.center)).length() <= s.radius + 1e-12);
            assert!(covered, "{p} not covered");
        }
        for s in spheres {
            for _ in 0..64 {
                let u = DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
                .normalize_or(DVec3::Z);
                let q = DVec3::from(s.center) + s.radius * u;
                assert!(
                    sdf(q) <= fit.max_error + 1e-12,
                    "sphere {s:?} reaches {}",
                    sdf(q)
                );
            }
        }
    }

    #[test]
    fn a_box_is_covered_within_the_bound() {
        let urdf = one_link(&[r#"<geometry><box size="0.3 0.1 0.05"/></geometry>"#]);
        let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
        assert_holds(&fit);
        let h = DVec3::new(0.15, 0.05, 0.025);
        check_independently(
            &fit,
            1,
            3000,
            |rng| {
                // Face points, then pushed onto the nearest face.
                let p = DVec3::new(
                    rng.random_range(-h.x..h.x),
                    rng.random_range(-h.y..h.y),
                    rng.random_range(-h.z..h.z),
                );
                let k = rng.random_range(0..3);
                let mut q = p;
                q[k] = h[k].copysign(p[k]);
                q
            },
            |p| {
                let q = p.abs() - h;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
            },
        );
        let n = fit.sphere_count();
        assert!(n < 120, "{n} spheres for one box");
    }

    #[test]
    fn a_cylinder_sphere_and_capsule_are_covered_within_the_bound() {
        for (g, max_n) in [
            (r#"<cylinder radius="0.05" length="0.3"/>"#, 120),
            (r#"<sphere radius="0.07"/>"#, 1),
            (r#"<capsule radius="0.04" length="0.2"/>"#, 60),
        ] {
            let urdf = one_link(&[&format!("<geometry>{g}</geometry>")]);
            let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
            assert_holds(&fit);
            assert!(fit.sphere_count() <= max_n, "{g}: {}", fit.sphere_count());
        }
        let urdf = one_link(&[r#"<geometry><cylinder radius="0.05" length="0.3"/></geometry>"#]);
        let fit = fit_spheres(&urdf, Path::new("."), 0.01).unwrap();
        check_independently(
            &fit,
            2,
            3000,
            |rng| {
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                match rng.random_range(0..3) {
                    0 => DVec3::new(
                        0.05 * phi.cos(),
                        0.05 * phi.sin(),
                        rng.random_range(-0.15..0.15),
                    ),
                    1 => DVec3::new(0.05 * phi.cos(), 0.05 * phi.sin(), 0.15),
                    _ => {
                        let r = 0.05 * rng.random::<f64>().sqrt();
                        DVec3::new(r * phi.cos(), r * phi.sin(), -0.15)
                    }
                }
            },
            |p| {
                let d = DVec2::new(p.truncate().length() - 0.05, p.z.abs() - 0.15);
                d.max(DVec2::ZERO).length() + d.max_element().min(0.0)
            },
        );
    }

    #[test]
    fn an_offset_rotated_origin_places_the_spheres_in_the_link_frame() {
        let (xyz, rpy) = (DVec3::new(0.2, -0.1, 0.3), [0.4, -0.7, 1.1]);
        let urdf = one_link(&[&format!(
            r#"<origin xyz="{} {} {}" rpy="{} {} {}"/><geometry><box size="0.12 0.08 0.2"/></geometry>"#,
            xyz.x, xyz.y, xyz.z, rpy[0], rpy[1], rpy[2]
        )]);
        let fit = fit_spheres(&urdf, Path::new("."), 0.015).unwrap();
        assert_holds(&fit);
        // The test's own pose: R = Rz(yaw)·Ry(pitch)·Rx(roll).
        let rot = glam::DMat3::from_rotation_z(rpy[2])
            * glam::DMat3::from_rotation_y(rpy[1])
            * glam::DMat3::from_rotation_x(rpy[0]);
        let h = DVec3::new(0.06, 0.04, 0.1);
        check_independently(
            &fit,
            3,
            3000,
            |rng| {
                let mut q = DVec3::new(
                    rng.random_range(-h.x..h.x),
                    rng.random_range(-h.y..h.y),
                    rng.random_range(-h.z..h.z),
                );
                let k = rng.random_range(0..3);
                q[k] = h[k].copysign(q[k]);
                rot * q + xyz
            },
            |p| {
                let q = (rot.transpose() * (p - xyz)).abs() - h;
                q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
            },
        );
    }

    /// A cube of edge `a` centred at `c`, as 12 outward triangles.
    fn cube(a: f64, c: DVec3) -> Vec<[DVec3; 3]> {
        let v = |i: usize| {
            c + 0.5
                * a
                * DVec3::new(
                    if i & 1 == 1 { 1.0 } else { -1.0 },
                    if i & 2 == 2 { 1.0 } else { -1.0 },
                    if i & 4 == 4 { 1.0 } else { -1.0 },
                )
        };
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        quads
            .iter()
            .flat_map(|q| [[v(q[0]), v(q[1]), v(q[2])], [v(q[0]), v(q[2]), v(q[3])]])
            .collect()
    }

    fn binary_stl(tris: &[[DVec3; 3]]) -> Vec<u8> {
        let mut b = vec![0u8; 80];
        b.extend((tris.len() as u32).to_le_bytes());
        for t in tris {
            b.extend([0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
            for v in t {
                for x in [v.x, v.y, v.z] {
                    b.extend((x as f32).to_le_bytes());
                }
            }
            b.extend([0u8; 2]);
        }
        b
    }

    fn ascii_stl(tris: &[[DVec3; 3]]) -> String {
        let mut s = String::from("solid cube\n");
        for t in tris {
            s.push_str("  facet normal 0 0 0\n    outer loop\n");
            for v in t {
                s.push_str(&format!("      vertex {} {} {}\n", v.x, v.y, v.z));
            }
            s.push_str("    endloop\n  endfacet\n");
        }
        s.push_str("endsolid cube\n");
        s
    }

    #[test]
    fn stl_meshes_binary_and_ascii_are_read_relative_to_the_urdf_and_covered() {
        let dir = Scratch::new("stl");
        let c = DVec3::new(0.01, -0.02, 0.03);
        // Exactly representable in f32, so both files hold the same cube.
        let tris = cube(0.125, DVec3::new(0.0, 0.0, 0.0));
        std::fs::create_dir_all(dir.0.join("meshes")).unwrap();
        std::fs::write(dir.0.join("meshes/cube.stl"), binary_stl(&tris)).unwrap();
        std::fs::write(dir.0.join("meshes/cube_ascii.STL"), ascii_stl(&tris)).unwrap();
        let mut fits = Vec::new();
        for file in ["meshes/cube.stl", "package://robot/meshes/cube_ascii.STL"] {
            let urdf = one_link(&[&format!(
                r#"<origin xyz="{} {} {}"/><geometry><mesh filename="{file}" scale="1 1 2"/></geometry>"#,
                c.x, c.y, c.z
            )]);
            let fit = fit_spheres(&urdf, &dir.0, 0.01).unwrap();
            assert_holds(&fit);
            // The box the scaled cube is: 0.125 × 0.125 × 0.25 about c.
            let h = DVec3::new(0.0625, 0.0625, 0.125);
            check_independently(
                &fit,
                4,
                2000,
                |rng| {
                    let mut q = DVec3::new(
                        rng.random_range(-h.x..h.x),
                        rng.random_range(-h.y..h.y),
                        rng.random_range(-h.z..h.z),
                    );
                    let k = rng.random_range(0..3);
                    q[k] = h[k].copysign(q[k]);
                    q + c
                },
                |p| {
                    let q = (p - c).abs() - h;
                    q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
                },
            );
            fits.push(fit.to_curobo_yaml());
        }
        assert_eq!(
            fits[0], fits[1],
            "binary and ASCII STL of one cube fit alike"
        );

        // An open mesh (the cube less one face) has no inside: covered from its surface.
        std::fs::write(dir.0.join("open.stl"), ascii_stl(&tris[2..])).unwrap();
        let urdf = one_link(&[r#"<geometry><mesh filename="open.stl"/></geometry>"#]);
        let fit = fit_spheres(&urdf, &dir.0, 0.02).unwrap();
        assert_holds(&fit);
    }

    #[test]
    fn a_missing_or_unsupported_mesh_is_a_typed_error_naming_it() {
        let dir = Scratch::new("bad-mesh");
        let fit = |file: &str| {
            let urdf = one_link(&[&format!(
                r#"<geometry><mesh filename="{file}"/></geometry>"#
            )]);
            fit_spheres(&urdf, &dir.0, 0.01)
        };
        match fit("nowhere.stl") {
            Err(Error::Io { path, .. }) => assert!(path.ends_with("nowhere.stl"), "{path:?}"),
            other => panic!("{other:?}"),
        }
        std::fs::write(dir.0.join("arm.dae"), "<COLLADA/>").unwrap();
        match fit("arm.dae") {
            Err(Error::Format { what, message }) => {
                assert!(
                    what.ends_with("arm.dae") && message.contains("STL"),
                    "{what}: {message}"
                )
            }
            other => panic!("{other:?}"),
        }
        std::fs::write(dir.0.join("junk.stl"), [7u8; 100]).unwrap();
        match fit("junk.stl") {
            Err(Error::Format { what, message }) => {
                assert!(
                    what.ends_with("junk.stl") && message.contains("not an STL"),
                    "{message}"
                )
            }
            other => panic!("{other:?}"),
        }
        std::fs::write(
            dir.0.join("short.stl"),
            "solid x\n vertex 0 0 0\n vertex 1 0 0\nendsolid",
        )
        .unwrap();
        assert!(matches!(fit("short.stl"), Err(Error::Format { .. })));
    }

    #[test]
    fn bad_bounds_and_sizes_are_refused() {
        let urdf = one_link(&[r#"<geometry><box size="0.1 0.1 0.1"/></geometry>"#]);
        for e in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                fit_spheres(&urdf, Path::new("."), e),
                Err(Error::InvalidArgument { .. })
            ));
        }
        // A big box at a tiny bound would need millions of samples.
        let big = one_link(&[r#"<geometry><box size="2 2 2"/></geometry>"#]);
        assert!(matches!(
            fit_spheres(&big, Path::new("."), 0.001),
            Err(Error::InvalidArgument { .. })
        ));
        let flat = one_link(&[r#"<geometry><box size="0.1 0 0.1"/></geometry>"#]);
        assert!(matches!(
            fit_spheres(&flat, Path::new("."), 0.01),
            Err(Error::Format { .. })
        ));
    }

    #[test]
    fn the_yaml_is_curobo_format_and_reads_back_exactly() {
        let urdf = r#"<robot name="t"><link name="a"><collision><geometry><cylinder radius="0.03" length="0.1"/></geometry></collision></link>
            <link name="nothing"/>
            <link name="b"><collision><origin xyz="0.1 0 0"/><geometry><sphere radius="0.02"/></geometry></collision></link>
            <joint name="j" type="fixed"><parent link="a"/><child link="nothing"/></joint>
            <joint name="k" type="fixed"><parent link="a"/><child link="b"/></joint></robot>"#;
        let fit = fit_spheres(urdf, Path::new("."), 0.01).unwrap();
        assert_holds(&fit);
        let yaml = fit.to_curobo_yaml();
        assert_eq!(
            yaml,
            fit_spheres(urdf, Path::new("."), 0.01)
                .unwrap()
                .to_curobo_yaml()
        );
        let v: serde_yaml::Value = serde_yaml::from_str(&yaml).unwrap();
        let links = v["collision_spheres"].as_mapping().unwrap();
        assert_eq!(
            links.len(),
            2,
            "links without collision geometry are left out"
        );
        for l in &fit.links {
            let read = links[l.link.as_str()].as_sequence().unwrap();
            assert_eq!(read.len(), l.spheres.len());
            for (r, s) in read.iter().zip(&l.spheres) {
                let c: Vec<f64> = r["center"]
                    .as_sequence()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                assert_eq!(c, s.center.to_vec());
                assert_eq!(r["radius"].as_f64().unwrap(), s.radius);
            }
        }
        assert_eq!(fit.links[1].spheres[0].center, [0.1, 0.0, 0.0]);
    }

    #[test]
    fn the_ur5e_urdf_is_covered_within_the_bound() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/ur5e");
        let text = std::fs::read_to_string(dir.join("ur5e.urdf")).unwrap();
        for e in [0.01, 0.03] {
            let fit = fit_spheres(&text, &dir, e).unwrap();
            assert_holds(&fit);
            assert_eq!(fit.links.len(), 7, "every link but tool0 has geometry");
        }
    }
}
