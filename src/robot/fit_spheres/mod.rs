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

use std::path::Path;

use glam::{DMat4, DQuat, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};
use crate::robot::chain::rpy_matrix;

mod cover;
mod mesh;
mod shapes;
#[cfg(test)]
mod tests;

pub use mesh::read_stl;

use cover::{rounded, sampled_protrusion};
use shapes::Shape;

/// The default bound on how far a sphere may reach beyond its shape, metres.
pub const DEFAULT_MAX_ERROR: f64 = 0.01;
/// Output resolution of centres and radii, metres.
const RESOLUTION: f64 = 1e-6;
/// Random surface points per shape in the coverage check.
const CHECK_POINTS: usize = 4000;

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
        let links: crate::robot::spheres::LinkSpheres = self
            .links
            .iter()
            .map(|l| {
                let list = l.spheres.iter().map(|s| (s.center, s.radius)).collect();
                (l.link.clone(), list)
            })
            .collect();
        crate::robot::spheres::to_curobo_yaml(&links)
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
