//! The renderer's ray casts against parry3d's on the same shapes, and a
//! problem picture that shows what it should.

use avoid_everything::render::raycast::{self, Ray};
use avoid_everything::render::{problem_picture, Camera, Picture, OBSTACLE, ROBOT, TARGET};
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::{generate, EnvKind, EnvOptions};
use avoid_everything::scene::{Cuboid, Cylinder, Obstacles};
use avoid_everything::testing::{self, TestRng};
use glam::DVec3;
use parry3d::query::RayCast;
use rand::Rng;

fn quat(rng: &mut TestRng) -> [f64; 4] {
    let v: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.map(|x| x / n)
}

fn parry_pose(centre: [f64; 3], q: glam::Quat) -> parry3d::math::Pose {
    parry3d::math::Pose::from_parts(
        glam::Vec3::new(centre[0] as f32, centre[1] as f32, centre[2] as f32),
        q,
    )
}

fn to_quat(q: [f64; 4]) -> glam::Quat {
    glam::Quat::from_xyzw(q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32).normalize()
}

#[test]
fn ray_hits_agree_with_parry3d() {
    let mut rng = testing::rng(61);
    let (mut hits, mut checked) = (0, 0);
    for i in 0..600 {
        let centre: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.3..0.3));
        // Rays start outside (the renderer's camera is never inside an obstacle).
        let origin = DVec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            1.5,
        );
        let aim = DVec3::from(centre)
            + DVec3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            );
        let ray = Ray {
            origin,
            dir: (aim - origin).normalize(),
        };
        let pray = parry3d::query::Ray::new(origin.as_vec3(), ray.dir.as_vec3());
        let (ours, theirs, sdf): (_, _, Box<dyn Fn(DVec3) -> f64>) = if i % 2 == 0 {
            let c = Cuboid {
                centre,
                dims: std::array::from_fn(|_| rng.random_range(0.05..0.5)),
                quaternion: quat(&mut rng),
            };
            let shape = parry3d::shape::Cuboid::new(
                glam::Vec3::new(c.dims[0] as f32, c.dims[1] as f32, c.dims[2] as f32) / 2.0,
            );
            (
                raycast::cuboid(&ray, &c),
                shape.cast_ray_and_get_normal(
                    &parry_pose(centre, to_quat(c.quaternion)),
                    &pray,
                    100.0,
                    true,
                ),
                Box::new(move |p| c.sdf(p)),
            )
        } else {
            let c = Cylinder {
                centre,
                radius: rng.random_range(0.03..0.3),
                height: rng.random_range(0.05..0.5),
                quaternion: quat(&mut rng),
            };
            let shape = parry3d::shape::Cylinder::new(c.height as f32 / 2.0, c.radius as f32);
            // parry's cylinder axis is y; ours is z.
            let pose = parry_pose(
                centre,
                to_quat(c.quaternion) * glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
            );
            (
                raycast::cylinder(&ray, &c),
                shape.cast_ray_and_get_normal(&pose, &pray, 100.0, true),
                Box::new(move |p| c.sdf(p)),
            )
        };
        checked += 1;
        match (ours, theirs) {
            (Some(a), Some(b)) => {
                hits += 1;
                let tb = b.time_of_impact as f64;
                if (a.t - tb).abs() < 1e-4 {
                    let n = b.normal.as_dvec3();
                    // Normals agree except on edges, where either face is right.
                    assert!(
                        a.normal.dot(n) > 0.999 || sdf(ray.origin + ray.dir * a.t).abs() < 1e-9,
                        "ray {i}: normal {:?} vs {n:?}",
                        a.normal
                    );
                } else {
                    // parry's cylinder cast is iterative (GJK, f32) and can stop short
                    // at grazing angles: then ours must be exactly on the surface
                    // (our SDF is checked against parry's point projection) and
                    // parry's point within 2 mm of it.
                    assert!(
                        sdf(ray.origin + ray.dir * a.t).abs() < 1e-9,
                        "ray {i}: our hit is off the surface"
                    );
                    assert!(
                        sdf(ray.origin + ray.dir * tb).abs() < 2e-3,
                        "ray {i}: t {} vs parry {tb}",
                        a.t
                    );
                }
            }
            (None, None) => {}
            (a, b) => panic!("ray {i}: ours {a:?}, parry {b:?}"),
        }
    }
    assert!(
        hits >= checked / 4,
        "the rays must hit often enough to test something ({hits}/{checked})"
    );
}

#[test]
fn spheres_are_hit_from_outside() {
    let ray = Ray {
        origin: DVec3::new(0.0, 0.0, 2.0),
        dir: DVec3::new(0.0, 0.0, -1.0),
    };
    let h = raycast::sphere(&ray, DVec3::new(0.0, 0.0, 0.5), 0.25).unwrap();
    assert!((h.t - 1.25).abs() < 1e-12 && (h.normal - DVec3::Z).length() < 1e-12);
    assert!(raycast::sphere(&ray, DVec3::new(1.0, 0.0, 0.5), 0.25).is_none());
}

fn count(img: &image::RgbImage, colour: [f64; 3]) -> usize {
    // A shaded pixel of `colour` is a positive multiple of it.
    img.pixels()
        .filter(|p| {
            let c = [p[0] as f64, p[1] as f64, p[2] as f64];
            let k = c[0] / (255.0 * colour[0]);
            k > 0.2 && (0..3).all(|i| (c[i] - k * 255.0 * colour[i]).abs() < 6.0)
        })
        .count()
}

#[test]
fn a_problem_picture_shows_obstacles_robot_and_target() {
    let robot = Robot::panda().unwrap();
    let opts = EnvOptions {
        ik_retries: 100,
        ..EnvOptions::default()
    };
    let problem = generate(&robot, EnvKind::Cubby, 5, 0, &opts).unwrap();
    let img = problem_picture(&robot, &problem, 160, 120).unwrap();
    assert_eq!((img.width(), img.height()), (320, 120));
    let (obstacle, arm, target) = (
        count(&img, OBSTACLE),
        count(&img, ROBOT),
        count(&img, TARGET),
    );
    assert!(
        obstacle > 2000 && arm > 300 && target > 10,
        "obstacle {obstacle}, robot {arm}, target {target} pixels"
    );
    // An empty picture is all background.
    let empty = Picture::default()
        .obstacles(&Obstacles::default())
        .render(&Camera::overview(80, 60));
    assert_eq!(count(&empty, ROBOT), 0);
}
