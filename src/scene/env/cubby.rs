//! The Avoid Everything cubby (spec-world §4.1): a two-by-two shelf with a
//! floor, rotated up to ±10° about its centre; start and target in different
//! pockets, the gripper approaching horizontally within ±45° of +x.

use glam::{DMat3, DMat4, DVec3};
use rand::Rng;

use crate::error::Result;
use crate::robot::Robot;
use crate::scene::env::candidates::{check_candidate, pose_from_axes, Candidate};
use crate::scene::env::EnvOptions;
use crate::scene::problem::Problem;
use crate::scene::{Cuboid, Obstacles};

/// The random parameters of one cubby.
#[derive(Clone, Copy, Debug)]
pub struct CubbyParams {
    pub left: f64,
    pub right: f64,
    pub bottom: f64,
    pub front: f64,
    pub back: f64,
    pub top: f64,
    pub mid_h_z: f64,
    pub mid_v_y: f64,
    pub thickness: f64,
    pub yaw: f64,
}

impl CubbyParams {
    pub fn sample(rng: &mut impl Rng) -> Self {
        let front = rng.random_range(0.45..0.65);
        CubbyParams {
            left: rng.random_range(0.6..0.8),
            right: rng.random_range(-0.8..-0.6),
            bottom: rng.random_range(0.1..0.3),
            front,
            back: front + rng.random_range(0.15..0.55),
            top: rng.random_range(0.6..0.8),
            mid_h_z: rng.random_range(0.35..0.55),
            mid_v_y: rng.random_range(-0.1..0.1),
            thickness: rng.random_range(0.01..0.03),
            yaw: rng.random_range(-std::f64::consts::PI / 18.0..std::f64::consts::PI / 18.0),
        }
    }

    fn pivot(&self) -> DVec3 {
        DVec3::new(
            (self.front + self.back) / 2.0,
            (self.left + self.right) / 2.0,
            (self.top + self.bottom) / 2.0,
        )
    }

    /// The pivot transform T(c)·Rz(yaw)·T(−c) applied to an axis-aligned box.
    fn rotated(&self, centre: [f64; 3], dims: [f64; 3]) -> Cuboid {
        let c = self.pivot();
        let r = DMat3::from_rotation_z(self.yaw);
        let moved = r * (DVec3::from(centre) - c) + c;
        let half = self.yaw / 2.0;
        Cuboid {
            centre: moved.to_array(),
            dims,
            quaternion: [half.cos(), 0.0, 0.0, half.sin()],
        }
    }

    /// Floor, back wall, bottom and top shelves, right and left walls, centre
    /// wall and middle shelf, in the official order.
    pub fn obstacles(&self) -> Obstacles {
        let (f, b, l, r, t) = (self.front, self.back, self.left, self.right, self.thickness);
        let (xm, ym, zm) = ((f + b) / 2.0, (l + r) / 2.0, (self.top + self.bottom) / 2.0);
        let wall_h = self.top - self.bottom + t;
        let mut cuboids = vec![
            self.rotated([0.0, 0.0, -0.01], [2.0, 2.0, 0.0045]),
            self.rotated([b, ym, self.top / 2.0], [t, l - r, self.top]),
            self.rotated([xm, ym, self.bottom], [b - f, l - r, t]),
            self.rotated([xm, ym, self.top], [b - f, l - r, t]),
            self.rotated([xm, r, zm], [b - f, t, wall_h]),
            self.rotated([xm, l, zm], [b - f, t, wall_h]),
        ];
        if self.mid_v_y.abs() > 1e-9 {
            cuboids.push(self.rotated([xm, self.mid_v_y, zm], [b - f, t, wall_h]));
        }
        if self.mid_h_z.abs() > 1e-9 {
            cuboids.push(self.rotated([xm, ym, self.mid_h_z], [b - f, l - r, t]));
        }
        Obstacles {
            cuboids,
            cylinders: vec![],
        }
    }

    /// The four pockets (full depth; divider and wall centre planes), rotated.
    pub fn pockets(&self) -> [Cuboid; 4] {
        let (f, b) = (self.front, self.back);
        let xm = (f + b) / 2.0;
        let pocket = |y0: f64, y1: f64, z0: f64, z1: f64| {
            self.rotated(
                [xm, (y0 + y1) / 2.0, (z0 + z1) / 2.0],
                [b - f, (y1 - y0).abs(), (z1 - z0).abs()],
            )
        };
        let (mv, mh) = (self.mid_v_y, self.mid_h_z);
        [
            pocket(mv, self.left, mh, self.top),
            pocket(self.right, mv, mh, self.top),
            pocket(mv, self.left, self.bottom, mh),
            pocket(self.right, mv, self.bottom, mh),
        ]
    }
}

/// A pose in a pocket and its IK: 100 points, approach z = (cos θ, sin θ, 0)
/// with θ ~ U(±45°) in the world frame, x = (0, 0, −1).
pub fn pocket_candidate(
    robot: &Robot,
    scene: &Obstacles,
    pocket: &Cuboid,
    rng: &mut impl Rng,
    opts: &EnvOptions,
) -> Result<Option<Candidate>> {
    for _ in 0..opts.pose_samples {
        let p = pocket.sample_volume(rng);
        let theta: f64 =
            rng.random_range(-std::f64::consts::FRAC_PI_4..std::f64::consts::FRAC_PI_4);
        let z = DVec3::new(theta.cos(), theta.sin(), 0.0);
        let x = DVec3::new(0.0, 0.0, -1.0);
        let pose: DMat4 = pose_from_axes(p, x, z.cross(x), z);
        if let Some(c) = check_candidate(robot, scene, pose, opts.ik_retries, None, rng)? {
            return Ok(Some(c));
        }
    }
    Ok(None)
}

/// The demo pair of a cubby: a start in one pocket and a goal in a different
/// one (pockets shuffled), or `None` if this cubby yields none.
pub fn demo_pair(
    robot: &Robot,
    params: &CubbyParams,
    scene: &Obstacles,
    rng: &mut impl Rng,
    opts: &EnvOptions,
) -> Result<Option<(Candidate, Candidate)>> {
    let pockets = params.pockets();
    let mut order = [0usize, 1, 2, 3];
    for i in (1..4).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    for (k, &start_pocket) in order.iter().enumerate() {
        let Some(start) = pocket_candidate(robot, scene, &pockets[start_pocket], rng, opts)? else {
            continue;
        };
        for &goal_pocket in order.iter().skip(k + 1).chain(order.iter().take(k)) {
            if let Some(goal) = pocket_candidate(robot, scene, &pockets[goal_pocket], rng, opts)? {
                return Ok(Some((start, goal)));
            }
        }
        return Ok(None);
    }
    Ok(None)
}

/// One cubby problem, or `None` if this cubby yields no valid pair.
pub fn generate(robot: &Robot, rng: &mut impl Rng, opts: &EnvOptions) -> Result<Option<Problem>> {
    let params = CubbyParams::sample(rng);
    let scene = params.obstacles();
    Ok(demo_pair(robot, &params, &scene, rng, opts)?
        .map(|(start, goal)| Problem::new(scene, start.q, goal.pose, Some(goal.q))))
}
