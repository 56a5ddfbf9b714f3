//! Primitive SDFs: CPU against parry3d (an independent implementation), the
//! WGSL kernel against the CPU twin; surface sampling and point allocation.

use avoid_everything::gpu::Recorder;
use avoid_everything::scene::collision::{cpu, GpuScenes};
use avoid_everything::scene::obstacles::allocate;
use avoid_everything::scene::{Cuboid, Cylinder, Obstacles, Primitive};
use avoid_everything::testing::{self, TestRng, Tolerance};
use glam::DVec3;
use parry3d::query::PointQuery;
use rand::Rng;

fn random_quat(rng: &mut TestRng) -> [f64; 4] {
    let v: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    v.map(|x| x / n)
}

fn random_cuboid(rng: &mut TestRng) -> Cuboid {
    Cuboid {
        centre: std::array::from_fn(|_| rng.random_range(-0.8..0.8)),
        dims: std::array::from_fn(|_| rng.random_range(0.02..0.6)),
        quaternion: random_quat(rng),
    }
}

fn random_cylinder(rng: &mut TestRng) -> Cylinder {
    Cylinder {
        centre: std::array::from_fn(|_| rng.random_range(-0.8..0.8)),
        radius: rng.random_range(0.02..0.3),
        height: rng.random_range(0.02..0.6),
        quaternion: random_quat(rng),
    }
}

fn parry_pose(centre: [f64; 3], q: [f64; 4]) -> parry3d::math::Pose {
    let rot = glam::Quat::from_xyzw(q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32).normalize();
    parry3d::math::Pose::from_parts(
        glam::Vec3::new(centre[0] as f32, centre[1] as f32, centre[2] as f32),
        rot,
    )
}

/// Signed distance by parry: distance to the projection, negative inside.
fn parry_sdf(p: &Primitive, x: DVec3) -> f64 {
    let pt = glam::Vec3::new(x.x as f32, x.y as f32, x.z as f32);
    let proj = match p {
        Primitive::Cuboid(c) => {
            let shape = parry3d::shape::Cuboid::new(
                glam::Vec3::new(c.dims[0] as f32, c.dims[1] as f32, c.dims[2] as f32) / 2.0,
            );
            shape.project_point(&parry_pose(c.centre, c.quaternion), pt, false)
        }
        Primitive::Cylinder(c) => {
            // parry's cylinder axis is local y; ours is local z: rotate y onto z.
            let shape = parry3d::shape::Cylinder::new(c.height as f32 / 2.0, c.radius as f32);
            let ours = glam::Quat::from_xyzw(
                c.quaternion[1] as f32,
                c.quaternion[2] as f32,
                c.quaternion[3] as f32,
                c.quaternion[0] as f32,
            )
            .normalize();
            let pose = parry3d::math::Pose::from_parts(
                glam::Vec3::new(c.centre[0] as f32, c.centre[1] as f32, c.centre[2] as f32),
                ours * glam::Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
            );
            shape.project_point(&pose, pt, false)
        }
    };
    let d = (proj.point - pt).length() as f64;
    if proj.is_inside {
        -d
    } else {
        d
    }
}

#[test]
fn cpu_sdf_agrees_with_parry3d_inside_and_out() {
    let mut rng = testing::rng(31);
    let mut inside = 0;
    for i in 0..400 {
        let prim = if i % 2 == 0 {
            Primitive::Cuboid(random_cuboid(&mut rng))
        } else {
            Primitive::Cylinder(random_cylinder(&mut rng))
        };
        let c = DVec3::from(prim.centre());
        for k in 0..20 {
            // Half the points near the centre, so the inside is exercised too.
            let reach = if k % 2 == 0 { 0.1 } else { 0.5 };
            let x = c + DVec3::new(
                rng.random_range(-reach..reach),
                rng.random_range(-reach..reach),
                rng.random_range(-reach..reach),
            );
            let ours = prim.sdf(x);
            let theirs = parry_sdf(&prim, x);
            inside += (ours < 0.0) as usize;
            // parry computes in f32: 2e-5 m covers its rounding.
            assert!(
                (ours - theirs).abs() < 2e-5,
                "{prim:?} at {x:?}: ours {ours}, parry {theirs}"
            );
        }
    }
    assert!(
        inside > 1000,
        "the sample must exercise the inside too ({inside})"
    );
}

#[test]
fn signs_and_known_values() {
    let c = Cuboid::axis_aligned([1.0, 0.0, 0.0], [0.2, 0.4, 0.6]);
    assert!((c.sdf(DVec3::new(1.0, 0.0, 0.0)) + 0.1).abs() < 1e-12);
    assert!((c.sdf(DVec3::new(1.3, 0.0, 0.0)) - 0.2).abs() < 1e-12);
    assert!((c.sdf(DVec3::new(1.4, 0.5, 0.0)) - (0.3f64.hypot(0.3))).abs() < 1e-12);
    let y = Cylinder::upright([0.0, 0.0, 0.5], 0.1, 0.4);
    assert!((y.sdf(DVec3::new(0.0, 0.0, 0.5)) + 0.1).abs() < 1e-12);
    assert!((y.sdf(DVec3::new(0.3, 0.0, 0.5)) - 0.2).abs() < 1e-12);
    assert!((y.sdf(DVec3::new(0.0, 0.0, 0.8)) - 0.1).abs() < 1e-12);
    // An all-zero quaternion (padding rows) is the identity, not NaN.
    let pad = Cuboid {
        centre: [0.0; 3],
        dims: [0.0; 3],
        quaternion: [0.0; 4],
    };
    assert!(pad.is_zero_volume() && pad.sdf(DVec3::X).is_finite());
    let scene = Obstacles {
        cuboids: vec![pad, c],
        cylinders: vec![y],
    };
    assert_eq!(scene.primitives().len(), 2);
    assert!(Obstacles::default().sdf(DVec3::ZERO).is_infinite());
}

#[test]
fn surface_samples_lie_on_the_surface_and_allocation_sums() {
    let mut rng = testing::rng(32);
    for _ in 0..50 {
        for prim in [
            Primitive::Cuboid(random_cuboid(&mut rng)),
            Primitive::Cylinder(random_cylinder(&mut rng)),
        ] {
            for _ in 0..50 {
                let x = prim.sample_surface(&mut rng);
                assert!(prim.sdf(x).abs() < 1e-9, "{prim:?}: {}", prim.sdf(x));
            }
        }
    }
    for areas in [vec![1.0, 1.0, 1.0], vec![5.0, 0.01, 0.3], vec![2.0]] {
        let counts = allocate(&areas, 4096);
        assert_eq!(counts.iter().sum::<usize>(), 4096, "{areas:?} → {counts:?}");
    }
    // Three equal areas round to 1365 each; the deficit of 1 goes to the smallest (the first).
    assert_eq!(allocate(&[1.0, 1.0, 1.0], 4096), vec![1366, 1365, 1365]);
    let scene = Obstacles {
        cuboids: vec![random_cuboid(&mut rng), random_cuboid(&mut rng)],
        cylinders: vec![random_cylinder(&mut rng)],
    };
    let pts = scene.surface_points(4096, &mut rng).unwrap();
    assert_eq!(pts.len(), 4096);
    // Each point lies on some primitive's surface (it may be inside another one).
    let prims = scene.primitives();
    assert!(pts.iter().all(|p| prims.iter().any(|q| q
        .sdf(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .abs()
        < 1e-5)));
    assert!(Obstacles::default().surface_points(10, &mut rng).is_err());
}

#[test]
fn gpu_points_sdf_matches_the_cpu_twin() {
    testing::each_device(|| {
        // Tolerance 1e-5 m: the kernel works in f32 on a ~1 m scene.
        let gpu = testing::gpu();
        let mut rng = testing::rng(33);
        let (n_scenes, per_scene, n_points, max_prims) = (3, 2, 301, 9);
        let scenes: Vec<Obstacles> = (0..n_scenes)
            .map(|s| Obstacles {
                cuboids: (0..3 + s)
                    .map(|_| random_cuboid(&mut rng))
                    .chain([Cuboid {
                        centre: [0.0; 3],
                        dims: [0.0; 3],
                        quaternion: [0.0; 4],
                    }])
                    .collect(),
                cylinders: (0..2).map(|_| random_cylinder(&mut rng)).collect(),
            })
            .collect();
        let batch = n_scenes * per_scene;
        let points: Vec<[f32; 4]> = (0..batch * n_points)
            .map(|_| {
                [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.0..0.1),
                ]
            })
            .collect();
        let gs = GpuScenes::new(gpu, n_scenes, max_prims).unwrap();
        gs.set(gpu, &scenes.iter().collect::<Vec<_>>()).unwrap();
        let gp = gpu
            .tensor(
                "points",
                &[batch, n_points, 4],
                bytemuck::cast_slice::<[f32; 4], f32>(&points),
            )
            .unwrap();
        let out = testing::poisoned(gpu, "sdf", &[batch, n_points]);
        let d = gs
            .points_sdf(gpu, &gp, batch, n_points, 0, n_points, &out)
            .unwrap();
        let mut rec = Recorder::new(gpu, "sdf");
        rec.dispatch(&d);
        rec.run().unwrap();
        let got = gpu.read(&out).unwrap();
        let want: Vec<f32> = (0..batch)
            .flat_map(|b| {
                cpu::points_sdf(
                    &scenes[b / per_scene],
                    &points[b * n_points..(b + 1) * n_points],
                )
            })
            .collect();
        testing::assert_close("points_sdf", &got, &want, Tolerance::abs(1e-5));

        // Too many primitives for the buffer, or a NaN, is refused and nothing is written.
        let big = Obstacles {
            cuboids: (0..10).map(|_| random_cuboid(&mut rng)).collect(),
            cylinders: vec![],
        };
        let err = gs.set(gpu, &[&big, &scenes[1], &scenes[2]]).unwrap_err();
        assert!(err.to_string().contains("scene 0"), "{err}");
        let mut nan = scenes[0].clone();
        nan.cuboids[0].centre[1] = f64::NAN;
        assert!(gs.set(gpu, &[&nan, &scenes[1], &scenes[2]]).is_err());
        let mut rec = Recorder::new(gpu, "sdf again");
        rec.dispatch(&d);
        rec.run().unwrap();
        testing::assert_close(
            "points_sdf after refused writes",
            &gpu.read(&out).unwrap(),
            &want,
            Tolerance::abs(1e-5),
        );
    });
}
