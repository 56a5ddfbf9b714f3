//! Validity for planning (spec-world §5.2), on the CPU: inside 0.95 × Real
//! limits, no self-collision (buffer 0), and every one of the 58 scene
//! spheres with sdf ≥ r + buffer (5 mm; 2 cm for the conservative expert).
//!
//! Built for the planner's inner loop: primitives keep their world → local
//! rotation (no quaternion per SDF call); spheres are grouped by link, and a
//! sphere bounding each link's spheres is tested first — against each
//! primitive, and against the other link of each self-collision link pair —
//! so most of the 58 × primitives and 1038 self pairs are never looked at;
//! a check exits at the first violation. Motion validation checks a straight
//! joint-space segment at a fixed resolution.

use glam::{DMat3, DMat4, DVec3};

use crate::robot::{JointLimits, Robot, Sphere};
use crate::scene::{Obstacles, Primitive};

/// The data generation buffer (spec-world §5.1).
pub const PLANNING_BUFFER_M: f64 = 0.005;
/// The conservative expert's buffer (DAgger).
pub const CONSERVATIVE_BUFFER_M: f64 = 0.02;
/// Motion validation: at most this joint-space step (max over joints, rad)
/// between checked states. OMPL's default, which the released AIT* used, is
/// ≈ 1 % of the space's extent (≈ 0.12 rad in L2); a coarse step lets stored
/// samples fall into collision between checked states, and every such pair
/// is rejected later, so ours is finer.
pub const MOTION_RESOLUTION_RAD: f64 = 0.02;

/// A primitive in the form its SDF wants: world → local rotation and centre.
enum Shape {
    Cuboid { half: DVec3 },
    Cylinder { radius: f64, half_height: f64 },
}

struct Prim {
    centre: DVec3,
    /// Radius of a sphere around `centre` holding the primitive.
    bound: f64,
    to_local: DMat3,
    shape: Shape,
}

impl Prim {
    fn new(p: &Primitive) -> Self {
        match p {
            Primitive::Cuboid(c) => Prim {
                centre: DVec3::from(c.centre),
                bound: DVec3::from(c.dims).length() / 2.0,
                to_local: c.rotation().transpose(),
                shape: Shape::Cuboid {
                    half: DVec3::from(c.dims) / 2.0,
                },
            },
            Primitive::Cylinder(c) => Prim {
                centre: DVec3::from(c.centre),
                bound: (c.radius * c.radius + c.height * c.height / 4.0).sqrt(),
                to_local: c.rotation().transpose(),
                shape: Shape::Cylinder {
                    radius: c.radius,
                    half_height: c.height / 2.0,
                },
            },
        }
    }

    /// The same SDF as `Primitive::sdf` (1-Lipschitz, exact outside).
    #[inline]
    fn sdf(&self, p: DVec3) -> f64 {
        let u = self.to_local * (p - self.centre);
        match self.shape {
            Shape::Cuboid { half } => {
                let d = u.abs() - half;
                d.max(DVec3::ZERO).length() + d.max_element().min(0.0)
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => {
                let dx = (u.x * u.x + u.y * u.y).sqrt() - radius;
                let dz = u.z.abs() - half_height;
                (dx.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt() + dx.max(dz).min(0.0)
            }
        }
    }
}

/// The spheres of one link and a sphere bounding them all (radii included):
/// if the bound clears an obstacle, every member does, because SDFs are
/// 1-Lipschitz; likewise two disjoint bounds have no colliding member pair.
struct Group {
    frame: usize,
    centre: DVec3,
    radius: f64,
    /// Local centres and radii of the members.
    members: Vec<(DVec3, f64)>,
}

/// Spheres grouped by frame; `inflate` is added to every radius.
fn groups(spheres: &[Sphere], inflate: f64) -> (Vec<Group>, Vec<(usize, usize)>) {
    let mut out: Vec<Group> = Vec::new();
    // (group, member) of every sphere, in the input order.
    let mut slot = Vec::with_capacity(spheres.len());
    for s in spheres {
        let g = match out.iter().position(|g| g.frame == s.frame) {
            Some(g) => g,
            None => {
                out.push(Group {
                    frame: s.frame,
                    centre: DVec3::ZERO,
                    radius: 0.0,
                    members: Vec::new(),
                });
                out.len() - 1
            }
        };
        slot.push((g, out[g].members.len()));
        out[g].members.push((s.centre, s.radius + inflate));
    }
    for g in &mut out {
        let n = g.members.len() as f64;
        g.centre = g.members.iter().map(|m| m.0).sum::<DVec3>() / n;
        g.radius = g
            .members
            .iter()
            .map(|&(c, r)| c.distance(g.centre) + r)
            .fold(0.0, f64::max);
    }
    (out, slot)
}

/// The member pairs between two groups (or within one): for each member of
/// `a`, the members of `b` it is tested against.
struct GroupPair {
    a: usize,
    b: usize,
    members: Vec<(usize, Vec<usize>)>,
}

/// A validity checker for one scene.
pub struct Validity {
    robot: Robot,
    pub limits: JointLimits,
    /// The time parametrisation's limits (rad/s, rad/s²).
    pub velocity_limits: Vec<f64>,
    pub acceleration_limits: Vec<f64>,
    pub buffer: f64,
    /// Step of `motion_valid` (max over joints, rad).
    pub motion_resolution: f64,
    prims: Vec<Prim>,
    /// Scene spheres with the buffer added to their radii.
    scene: Vec<Group>,
    self_groups: Vec<Group>,
    /// Where each self group's members start in a flat array (and the total).
    self_offsets: Vec<usize>,
    self_pairs: Vec<GroupPair>,
    /// States checked so far (for the benchmark's checks per second).
    pub checks: std::cell::Cell<u64>,
}

impl Validity {
    pub fn new(robot: &Robot, scene: &Obstacles, buffer: f64) -> Self {
        let m = &robot.spheres;
        let (self_groups, slot) = groups(&m.self_spheres, 0.0);
        let mut self_pairs: Vec<GroupPair> = Vec::new();
        for &(i, j) in &m.self_pairs {
            let ((ga, ma), (gb, mb)) = (slot[i as usize], slot[j as usize]);
            let (ga, ma, gb, mb) = if ga <= gb {
                (ga, ma, gb, mb)
            } else {
                (gb, mb, ga, ma)
            };
            let pair = match self_pairs.iter().position(|p| p.a == ga && p.b == gb) {
                Some(k) => &mut self_pairs[k],
                None => {
                    self_pairs.push(GroupPair {
                        a: ga,
                        b: gb,
                        members: Vec::new(),
                    });
                    self_pairs.last_mut().expect("just pushed")
                }
            };
            match pair.members.iter_mut().find(|(i, _)| *i == ma) {
                Some((_, js)) => js.push(mb),
                None => pair.members.push((ma, vec![mb])),
            }
        }
        Validity {
            robot: robot.clone(),
            limits: robot.planning_limits(),
            velocity_limits: robot.velocity_limits.clone(),
            acceleration_limits: robot.acceleration_limits.clone(),
            buffer,
            motion_resolution: MOTION_RESOLUTION_RAD,
            prims: scene.primitives().iter().map(Prim::new).collect(),
            scene: groups(&m.scene, buffer).0,
            self_offsets: std::iter::once(0)
                .chain(self_groups.iter().scan(0, |n, g| {
                    *n += g.members.len();
                    Some(*n)
                }))
                .collect(),
            self_groups,
            self_pairs,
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
        self.scene_clear(&frames) && self.self_clear(&frames)
    }

    fn scene_clear(&self, frames: &[DMat4]) -> bool {
        for g in &self.scene {
            let f = &frames[g.frame];
            let centre = f.transform_point3(g.centre);
            for p in &self.prims {
                // Bounding spheres apart, then the group's bound clear.
                if centre.distance(p.centre) - p.bound >= g.radius || p.sdf(centre) >= g.radius {
                    continue;
                }
                for &(c, r) in &g.members {
                    if p.sdf(f.transform_point3(c)) < r {
                        return false;
                    }
                }
            }
        }
        true
    }

    fn self_clear(&self, frames: &[DMat4]) -> bool {
        let place = |g: &Group| frames[g.frame].transform_point3(g.centre);
        // World centres of a group's members, placed once when first needed.
        let mut world = vec![DVec3::ZERO; self.self_offsets[self.self_groups.len()]];
        let mut placed = vec![false; self.self_groups.len()];
        for p in &self.self_pairs {
            let (ga, gb) = (&self.self_groups[p.a], &self.self_groups[p.b]);
            if p.a != p.b && place(ga).distance(place(gb)) >= ga.radius + gb.radius {
                continue;
            }
            for g in [p.a, p.b] {
                if !placed[g] {
                    let grp = &self.self_groups[g];
                    let f = &frames[grp.frame];
                    let at = self.self_offsets[g];
                    for (k, m) in grp.members.iter().enumerate() {
                        world[at + k] = f.transform_point3(m.0);
                    }
                    placed[g] = true;
                }
            }
            let (wa, wb) = (
                &world[self.self_offsets[p.a]..],
                &world[self.self_offsets[p.b]..],
            );
            let centre_b = place(gb);
            let hit = p.members.iter().any(|(i, js)| {
                let (ca, ra) = (wa[*i], ga.members[*i].1);
                // One member against the whole other group first.
                if ca.distance(centre_b) >= ra + gb.radius {
                    return false;
                }
                js.iter().any(|&j| {
                    let r = ra + gb.members[j].1;
                    ca.distance_squared(wb[j]) < r * r
                })
            });
            if hit {
                return false;
            }
        }
        true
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

    /// Every state of a → b at `motion_resolution` valid (tested from the
    /// middle outwards: collisions are likelier away from valid endpoints).
    pub fn motion_valid(&self, a: &[f64], b: &[f64]) -> bool {
        let states = Self::interpolate(a, b, self.motion_resolution);
        bisection_order(states.len())
            .into_iter()
            .all(|i| self.is_valid(&states[i]))
    }
}

/// 0..n in bisection order: the ends, the middle, the quarter points, …
pub(crate) fn bisection_order(n: usize) -> Vec<usize> {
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
