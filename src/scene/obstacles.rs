//! A scene's obstacles: cuboids and cylinders (file order: cuboids, then
//! cylinders), the scene SDF, and the 4096 obstacle surface points.

use glam::DVec3;
use rand::Rng;

use crate::error::{Error, Result};
use crate::scene::primitives::{Cuboid, Cylinder, Primitive};

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Obstacles {
    pub cuboids: Vec<Cuboid>,
    pub cylinders: Vec<Cylinder>,
}

impl Obstacles {
    /// Non-zero-volume primitives, cuboids first (padding rows are dropped).
    pub fn primitives(&self) -> Vec<Primitive> {
        self.cuboids
            .iter()
            .map(|c| Primitive::Cuboid(*c))
            .chain(self.cylinders.iter().map(|c| Primitive::Cylinder(*c)))
            .filter(|p| !p.is_zero_volume())
            .collect()
    }

    pub fn len(&self) -> usize {
        self.cuboids.len() + self.cylinders.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// min over primitives; +∞ when there are none.
    pub fn sdf(&self, p: DVec3) -> f64 {
        self.primitives()
            .iter()
            .map(|q| q.sdf(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// Refuses non-finite numbers, negative sizes and an all-zero
    /// quaternion on a real primitive (only padding rows, of zero volume,
    /// may hold one: which rotation it meant cannot be known).
    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::invalid("obstacles", what));
        for (i, c) in self.cuboids.iter().enumerate() {
            if c.centre
                .iter()
                .chain(&c.dims)
                .chain(&c.quaternion)
                .any(|v| !v.is_finite())
            {
                return bad(format!("cuboid {i} has a non-finite value"));
            }
            if c.dims.iter().any(|&d| d < 0.0) {
                return bad(format!("cuboid {i} has negative dims {:?}", c.dims));
            }
            if !c.is_zero_volume() && zero_rotation(c.quaternion) {
                return bad(format!("cuboid {i} {ZERO_QUATERNION}"));
            }
        }
        for (i, c) in self.cylinders.iter().enumerate() {
            if c.centre
                .iter()
                .chain(&c.quaternion)
                .chain([&c.radius, &c.height])
                .any(|v| !v.is_finite())
            {
                return bad(format!("cylinder {i} has a non-finite value"));
            }
            if c.radius < 0.0 || c.height < 0.0 {
                return bad(format!("cylinder {i} has negative radius or height"));
            }
            if !c.is_zero_volume() && zero_rotation(c.quaternion) {
                return bad(format!("cylinder {i} {ZERO_QUATERNION}"));
            }
        }
        Ok(())
    }

    /// `n` surface points allocated by area (spec-world §3.4): nᵢ = round(n·Aᵢ/ΣA);
    /// a deficit goes to the primitive with the fewest points, a surplus is taken
    /// from the one with the most. Primitives are written in a shuffled order.
    pub fn surface_points(&self, n: usize, rng: &mut impl Rng) -> Result<Vec<[f32; 3]>> {
        let prims = self.primitives();
        if prims.is_empty() {
            return Err(Error::invalid(
                "obstacles",
                "no non-zero-volume primitive to sample points from",
            ));
        }
        let counts = allocate(
            &prims.iter().map(|p| p.surface_area()).collect::<Vec<_>>(),
            n,
        );
        let mut order: Vec<usize> = (0..prims.len()).collect();
        for i in (1..order.len()).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let mut out = Vec::with_capacity(n);
        for i in order {
            for _ in 0..counts[i] {
                let p = prims[i].sample_surface(rng);
                out.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        Ok(out)
    }
}

/// Points per primitive for areas `a` and `n` points in all.
pub fn allocate(a: &[f64], n: usize) -> Vec<usize> {
    let total: f64 = a.iter().sum();
    let mut counts: Vec<i64> = a
        .iter()
        .map(|ai| (n as f64 * ai / total).round() as i64)
        .collect();
    let sum: i64 = counts.iter().sum();
    let diff = n as i64 - sum;
    if diff > 0 {
        let i = (0..counts.len())
            .min_by_key(|&i| counts[i])
            .expect("non-empty");
        counts[i] += diff;
    } else if diff < 0 {
        let i = (0..counts.len())
            .max_by_key(|&i| counts[i])
            .expect("non-empty");
        counts[i] += diff;
    }
    counts.into_iter().map(|c| c.max(0) as usize).collect()
}

const ZERO_QUATERNION: &str =
    "has the quaternion [0, 0, 0, 0], which is no rotation; give [1, 0, 0, 0] (w, x, y, z) for none";

fn zero_rotation(wxyz: [f64; 4]) -> bool {
    wxyz.iter().map(|v| v * v).sum::<f64>() < 1e-12
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_quaternion_is_refused_on_a_real_primitive_and_allowed_on_padding() {
        let mut box_ = Cuboid::axis_aligned([0.5, 0.0, 0.2], [0.1, 0.2, 0.3]);
        let ok = Obstacles {
            cuboids: vec![box_],
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
        box_.quaternion = [0.0; 4];
        let bad = Obstacles {
            cuboids: vec![box_],
            ..Default::default()
        };
        let err = bad.validate().unwrap_err();
        assert!(
            err.to_string().contains("cuboid 0") && err.to_string().contains("[1, 0, 0, 0]"),
            "{err}"
        );
        // A padding row of the official files: zero volume, zero quaternion.
        let padding = Obstacles {
            cuboids: vec![Cuboid {
                centre: [0.0; 3],
                dims: [0.0; 3],
                quaternion: [0.0; 4],
            }],
            ..Default::default()
        };
        assert!(padding.validate().is_ok());
    }
}
