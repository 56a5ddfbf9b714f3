//! Validity for planning (spec-world §5.2), on the CPU: inside 0.95 × Real
//! limits, no self-collision (buffer 0), and every one of the 58 scene
//! spheres with sdf ≥ r + buffer (5 mm; 2 cm for the conservative expert).
//!
//! Built for the planner's inner loop: the spheres are stored as arrays per
//! frame, each primitive carries a bounding radius so most sphere–primitive
//! pairs are rejected by one distance test, and a check exits at the first
//! violation. Motion validation checks a straight joint-space segment at a
//! fixed resolution.

use glam::DVec3;

use crate::robot::{JointLimits, Robot};
use crate::scene::{Obstacles, Primitive};

/// The data generation buffer (spec-world §5.1).
pub const PLANNING_BUFFER_M: f64 = 0.005;
/// The conservative expert's buffer (DAgger).
pub const CONSERVATIVE_BUFFER_M: f64 = 0.02;
/// Motion validation: at most this joint-space step (max over joints, rad)
/// between checked states (OMPL's default is ≈ 1 % of the space's extent, ≈ 0.12).
pub const MOTION_RESOLUTION_RAD: f64 = 0.05;

struct Bounded {
    prim: Primitive,
    centre: DVec3,
    radius: f64,
}

/// A validity checker for one scene.
pub struct Validity {
    robot: Robot,
    pub limits: JointLimits,
    pub buffer: f64,
    prims: Vec<Bounded>,
    /// Scene spheres as (frame, local centre, radius + buffer).
    spheres: Vec<(usize, DVec3, f64)>,
    self_spheres: Vec<(usize, DVec3, f64)>,
    self_pairs: Vec<(usize, usize)>,
    /// States checked so far (for the benchmark's checks per second).
    pub checks: std::cell::Cell<u64>,
}

impl Validity {
    pub fn new(robot: &Robot, scene: &Obstacles, buffer: f64) -> Self {
        let prims = scene
            .primitives()
            .into_iter()
            .map(|p| {
                let (centre, radius) = match &p {
                    Primitive::Cuboid(c) => {
                        (DVec3::from(c.centre), DVec3::from(c.dims).length() / 2.0)
                    }
                    Primitive::Cylinder(c) => (
                        DVec3::from(c.centre),
                        (c.radius * c.radius + c.height * c.height / 4.0).sqrt(),
                    ),
                };
                Bounded {
                    prim: p,
                    centre,
                    radius,
                }
            })
            .collect();
        let m = &robot.spheres;
        Validity {
            robot: robot.clone(),
            limits: robot.planning_limits(),
            buffer,
            prims,
            spheres: m
                .scene
                .iter()
                .map(|s| (s.frame, s.centre, s.radius + buffer))
                .collect(),
            self_spheres: m
                .self_spheres
                .iter()
                .map(|s| (s.frame, s.centre, s.radius))
                .collect(),
            self_pairs: m
                .self_pairs
                .iter()
                .map(|&(i, j)| (i as usize, j as usize))
                .collect(),
            checks: std::cell::Cell::new(0),
        }
    }

    /// Inside the planning limits and free of scene and self collisions.
    pub fn is_valid(&self, q: &[f64]) -> bool {
        self.checks.set(self.checks.get() + 1);
        if q.len() != self.limits.dof()
            || (0..q.len()).any(|j| !(q[j] >= self.limits.lower[j] && q[j] <= self.limits.upper[j]))
        {
            return false;
        }
        let Ok(frames) = self.robot.fk(q) else {
            return false;
        };
        for &(f, local, r) in &self.spheres {
            let c = frames[f].transform_point3(local);
            for b in &self.prims {
                if c.distance(b.centre) - b.radius >= r {
                    continue;
                }
                if b.prim.sdf(c) < r {
                    return false;
                }
            }
        }
        let world: Vec<(DVec3, f64)> = self
            .self_spheres
            .iter()
            .map(|&(f, local, r)| (frames[f].transform_point3(local), r))
            .collect();
        self.self_pairs.iter().all(|&(i, j)| {
            let (a, b) = (world[i], world[j]);
            a.0.distance(b.0) >= a.1 + b.1
        })
    }

    /// States along the straight segment a → b, at most `resolution` apart in
    /// every joint, endpoints included.
    pub fn interpolate(a: &[f64], b: &[f64], resolution: f64) -> Vec<Vec<f64>> {
        let delta = a
            .iter()
            .zip(b)
            .map(|(x, y)| (y - x).abs())
            .fold(0.0, f64::max);
        let steps = ((delta / resolution).ceil() as usize).max(1);
        (0..=steps)
            .map(|k| {
                let t = k as f64 / steps as f64;
                a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect()
            })
            .collect()
    }

    /// Every state of a → b at `MOTION_RESOLUTION_RAD` valid (tested from the
    /// middle outwards: collisions are likelier away from valid endpoints).
    pub fn motion_valid(&self, a: &[f64], b: &[f64]) -> bool {
        let states = Self::interpolate(a, b, MOTION_RESOLUTION_RAD);
        bisection_order(states.len())
            .into_iter()
            .all(|i| self.is_valid(&states[i]))
    }
}

/// 0..n in bisection order: the ends, the middle, the quarter points, …
fn bisection_order(n: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let mut out = vec![0, n - 1];
    let mut spans = std::collections::VecDeque::from([(0usize, n - 1)]);
    while let Some((lo, hi)) = spans.pop_front() {
        if hi - lo < 2 {
            continue;
        }
        let mid = (lo + hi) / 2;
        out.push(mid);
        spans.push_back((lo, mid));
        spans.push_back((mid, hi));
    }
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::bisection_order;

    #[test]
    fn bisection_visits_every_index_once() {
        for n in [1, 2, 3, 10, 33] {
            let mut v = bisection_order(n);
            v.sort_unstable();
            v.dedup();
            assert_eq!(v, (0..n).collect::<Vec<_>>(), "n = {n}");
        }
    }
}
