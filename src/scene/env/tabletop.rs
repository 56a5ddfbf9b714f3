//! The Avoid Everything tabletop (spec-world §4.2): a front table with 3–14
//! boxes and cylinders, a clear mount table under the robot; start and target
//! 1–12 cm above the table or an object, approaching from the upper side.

use glam::{DMat3, DMat4, DVec3, EulerRot};
use rand::Rng;

use crate::error::Result;
use crate::robot::Robot;
use crate::scene::env::candidates::{check_candidate, Candidate};
use crate::scene::env::EnvOptions;
use crate::scene::problem::Problem;
use crate::scene::{Cuboid, Cylinder, Obstacles, Primitive};

/// N(c, (0.55·d)²) clipped to [c − d, c + d].
fn clipped_normal(rng: &mut impl Rng, c: f64, d: f64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
    (c + 0.55 * d * n).clamp(c - d, c + d)
}

/// The table top the objects and poses sit on.
#[derive(Clone, Copy, Debug)]
pub struct TableTop {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub height: f64,
}

/// Samples tables and objects; `None` if the result breaks the validity rules.
pub fn sample_scene(rng: &mut impl Rng) -> Option<(Obstacles, TableTop)> {
    let h = if rng.random::<f64>() < 0.65 {
        rng.random_range(0.0..0.4)
    } else {
        0.0
    };
    let x_min = clipped_normal(rng, 0.3, 0.15);
    let x_max = clipped_normal(rng, 1.05, 0.15);
    let y_max = clipped_normal(rng, 0.72, 0.22);
    let y_min = clipped_normal(rng, -0.77, 0.18);
    let front = Cuboid::axis_aligned(
        [
            (x_min + x_max) / 2.0,
            (y_min + y_max) / 2.0,
            (h - 0.02) / 2.0,
        ],
        [x_max - x_min, y_max - y_min, h + 0.02],
    );
    let cx = rng.random_range(-0.02..0.02);
    let cy = rng.random_range(-0.02..0.02);
    let m = 2.0 * (x_min - cx);
    let xdim = (m + rng.random_range(-0.03..0.03)).min(m);
    let mount = Cuboid::axis_aligned([cx, cy, -0.01], [xdim, rng.random_range(0.5..0.7), 0.02]);
    let mut scene = Obstacles {
        cuboids: vec![front, mount],
        cylinders: vec![],
    };
    let top = TableTop {
        x: (x_min, x_max),
        y: (y_min, y_max),
        height: h,
    };

    let count = rng.random_range(3..15);
    let mut objects: Vec<Primitive> = Vec::new();
    for _ in 0..10 * count {
        if objects.len() >= count {
            break;
        }
        let c = DVec3::new(
            rng.random_range(x_min..x_max),
            rng.random_range(y_min..y_max),
            h,
        );
        let gap = objects.iter().map(|o| o.sdf(c)).fold(1000.0f64, f64::min);
        if gap <= 0.05 {
            continue;
        }
        let (s_min, s_max) = (0.05, gap.min(0.15));
        if rng.random::<f64>() < 0.3 {
            let radius = rng.random_range(s_min..s_max);
            let height = rng.random_range(0.05..0.35);
            objects.push(Primitive::Cylinder(Cylinder::upright(
                [c.x, c.y, h + height / 2.0],
                radius,
                height,
            )));
        } else {
            let (dx, dy, dz) = (
                rng.random_range(s_min..s_max),
                rng.random_range(s_min..s_max),
                rng.random_range(0.05..0.35),
            );
            let yaw: f64 = rng.random_range(0.0..std::f64::consts::FRAC_PI_2);
            objects.push(Primitive::Cuboid(Cuboid {
                centre: [c.x, c.y, h + dz / 2.0],
                dims: [dx, dy, dz],
                quaternion: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
            }));
        }
    }
    for o in objects {
        match o {
            Primitive::Cuboid(c) => scene.cuboids.push(c),
            Primitive::Cylinder(c) => scene.cylinders.push(c),
        }
    }
    let valid = scene
        .cuboids
        .iter()
        .all(|c| c.dims.iter().all(|&d| d >= 0.0))
        && scene.cuboids.len() < 40
        && scene.cylinders.len() < 40;
    valid.then_some((scene, top))
}

/// The top surface height under (x, y): the table, or the last object within
/// 1 cm of the table point.
fn surface_height(scene: &Obstacles, top: &TableTop, p: DVec3) -> f64 {
    let mut z = top.height;
    for o in scene.primitives().iter().skip(2) {
        if o.sdf(p) <= 0.01 {
            z = match o {
                Primitive::Cuboid(c) => c.centre[2] + c.dims[2] / 2.0,
                Primitive::Cylinder(c) => c.centre[2] + c.height / 2.0,
            };
        }
    }
    z
}

/// A pose above the table and its IK (closest to NEUTRAL among all valid).
pub fn table_candidate(
    robot: &Robot,
    scene: &Obstacles,
    top: &TableTop,
    rng: &mut impl Rng,
    opts: &EnvOptions,
) -> Result<Option<Candidate>> {
    use std::f64::consts::{FRAC_PI_2, PI};
    for _ in 0..opts.pose_samples {
        let mut p = DVec3::new(
            rng.random_range(top.x.0..top.x.1),
            rng.random_range(top.y.0..top.y.1),
            top.height,
        );
        p.z = surface_height(scene, top, p) + 0.01 + 0.11 * (1.0 - rng.random::<f64>().sqrt());
        let roll = PI + rng.random_range(-FRAC_PI_2..FRAC_PI_2);
        let pitch = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
        let yaw = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
        let r = DMat3::from_euler(EulerRot::ZYX, yaw, pitch, roll);
        let pose = DMat4::from_mat3_translation(r, p);
        if let Some(c) = check_candidate(
            robot,
            scene,
            pose,
            opts.ik_retries,
            Some(&robot.neutral),
            rng,
        )? {
            return Ok(Some(c));
        }
    }
    Ok(None)
}

/// The demo pair of a table: two candidates, or `None`.
pub fn demo_pair(
    robot: &Robot,
    scene: &Obstacles,
    top: &TableTop,
    rng: &mut impl Rng,
    opts: &EnvOptions,
) -> Result<Option<(Candidate, Candidate)>> {
    let Some(start) = table_candidate(robot, scene, top, rng, opts)? else {
        return Ok(None);
    };
    let Some(goal) = table_candidate(robot, scene, top, rng, opts)? else {
        return Ok(None);
    };
    Ok(Some((start, goal)))
}

/// One tabletop problem, or `None` if this table yields no valid pair.
pub fn generate(robot: &Robot, rng: &mut impl Rng, opts: &EnvOptions) -> Result<Option<Problem>> {
    let Some((scene, top)) = sample_scene(rng) else {
        return Ok(None);
    };
    Ok(demo_pair(robot, &scene, &top, rng, opts)?
        .map(|(start, goal)| Problem::new(scene, start.q, goal.pose, Some(goal.q))))
}
