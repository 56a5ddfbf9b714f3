//! The control-loop API: the cloud it assembles on the GPU, the step budget
//! (one submit, one readback), the radians/normalisation round trip, and bad input.

use avoid_everything::gpu::counters;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::net::PolicyNet;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::policy::{Observation, Policy};
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::testing::{self, Tolerance};
use glam::{DMat4, DVec3};

#[test]
fn a_step_builds_the_cloud_on_the_gpu_and_returns_radians() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(101);
    let w = MpiFormerWeights::random(MpiFormerConfig::small_on_robot(), &mut rng).unwrap();
    let mut policy = Policy::new(gpu, &w, &robot, 2).unwrap();
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let obstacles = scene.surface_points(512, &mut rng).unwrap();
    let q0 = robot.neutral.clone();
    let mut q1 = robot.neutral.clone();
    q1[0] += 0.3;
    let target = robot.target_pose(&q1).unwrap();
    let obs = [
        Observation {
            q: &q0,
            target,
            obstacle_points: &obstacles,
        },
        Observation {
            q: &q1,
            target,
            obstacle_points: &obstacles,
        },
    ];
    let (out, used) = counters::count(|| policy.step(gpu, &obs).unwrap());
    assert_eq!((used.submits, used.readbacks), (1, 1), "{used}");

    // The cloud: robot points at q, obstacles as given, gripper points at the target.
    let cloud = gpu.read(policy.net.cloud()).unwrap();
    let n = 2048 + 512 + 128;
    for (b, q) in [&q0, &q1].iter().enumerate() {
        let poses = robot.fk(q).unwrap();
        let frames = robot.points.robot.frames(&robot.chain).unwrap();
        let want: Vec<f32> = robot
            .points
            .robot
            .points
            .iter()
            .zip(&frames)
            .flat_map(|(p, &f)| {
                let w = poses[f as usize].transform_point3(DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                ));
                [w.x as f32, w.y as f32, w.z as f32, 0.0]
            })
            .collect();
        testing::assert_close(
            "robot slot",
            &cloud[b * n * 4..(b * n + 2048) * 4],
            &want,
            Tolerance::abs(2e-5),
        );
        let obst: Vec<f32> = obstacles
            .iter()
            .flat_map(|p| [p[0], p[1], p[2], 1.0])
            .collect();
        testing::assert_close(
            "obstacle slot",
            &cloud[(b * n + 2048) * 4..(b * n + 2560) * 4],
            &obst,
            Tolerance::EXACT,
        );
        let grip = robot.gripper_fk(target);
        let gframes = robot.points.gripper.frames(&robot.chain).unwrap();
        let want: Vec<f32> = robot
            .points
            .gripper
            .points
            .iter()
            .zip(&gframes)
            .flat_map(|(p, &f)| {
                let w = grip[f as usize].transform_point3(DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                ));
                [w.x as f32, w.y as f32, w.z as f32, 2.0]
            })
            .collect();
        testing::assert_close(
            "target slot",
            &cloud[(b * n + 2560) * 4..(b + 1) * n * 4],
            &want,
            Tolerance::abs(2e-5),
        );
    }

    // Radians out: next q = unnormalise(clamp(q̃ + Δq̃)), delta = next − q.
    let delta = gpu.read(policy.net.delta()).unwrap();
    for (b, q) in [&q0, &q1].iter().enumerate() {
        let r = &out[b];
        assert_eq!(
            r.delta_normalized,
            delta[b * 7..(b + 1) * 7]
                .iter()
                .map(|&v| v as f64)
                .collect::<Vec<_>>()
        );
        let qn = robot.real_limits.normalize(q).unwrap();
        let next: Vec<f64> = (0..7)
            .map(|j| (qn[j] as f32 as f64 + r.delta_normalized[j]).clamp(-1.0, 1.0))
            .collect();
        let want = robot.real_limits.unnormalize(&next).unwrap();
        for j in 0..7 {
            assert!(
                (r.next_q[j] - want[j]).abs() < 1e-6
                    && (r.delta[j] - (r.next_q[j] - q[j])).abs() < 1e-12
            );
        }
        assert!(robot.real_limits.contains(&r.next_q));
    }
    assert_ne!(
        out[0], out[1],
        "different configurations give different steps"
    );
}

#[test]
fn bad_observations_are_typed_errors() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(102);
    let w = MpiFormerWeights::random(MpiFormerConfig::small_on_robot(), &mut rng).unwrap();
    let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
    let pts = vec![[0.5f32, 0.0, 0.3]; 512];
    let target = robot.target_pose(&robot.neutral).unwrap();
    let q = robot.neutral.clone();
    let ok = Observation {
        q: &q,
        target,
        obstacle_points: &pts,
    };
    assert!(policy.step(gpu, &[ok]).is_ok());
    let few = vec![[0.5f32, 0.0, 0.3]; 100];
    assert!(policy
        .step(
            gpu,
            &[Observation {
                obstacle_points: &few,
                ..ok
            }]
        )
        .unwrap_err()
        .to_string()
        .contains("obstacle points"));
    let mut far = q.clone();
    far[3] = 0.5;
    assert!(policy
        .step(gpu, &[Observation { q: &far, ..ok }])
        .unwrap_err()
        .to_string()
        .contains("outside the joint limits"));
    let nan = [f64::NAN; 7];
    assert!(policy.step(gpu, &[Observation { q: &nan, ..ok }]).is_err());
    let scaled = target * DMat4::from_scale(DVec3::splat(1.1));
    assert!(policy
        .step(
            gpu,
            &[Observation {
                target: scaled,
                ..ok
            }]
        )
        .unwrap_err()
        .to_string()
        .contains("rigid"));
    assert!(policy.step(gpu, &[ok, ok]).is_err());
    let mut bad_pts = pts.clone();
    bad_pts[7][1] = f32::INFINITY;
    assert!(policy
        .step(
            gpu,
            &[Observation {
                obstacle_points: &bad_pts,
                ..ok
            }]
        )
        .unwrap_err()
        .to_string()
        .contains("point 7"));
    // A model whose point counts do not fit the robot is refused up front.
    let other = MpiFormerWeights::random(MpiFormerConfig::small(), &mut rng).unwrap();
    assert!(Policy::new(gpu, &other, &robot, 1)
        .err()
        .unwrap()
        .to_string()
        .contains("robot"));
}

#[test]
fn a_step_at_the_papers_depth_stays_within_66_dispatches() {
    // The count depends on the structure, not the widths: 8 layers as the paper,
    // narrow ones. Per step: FK + 2 placements; point features; FPS + ball
    // query (all levels); 6 per SA layer (its edge offsets, then 5 as before
    // the edges were packed: 63 in all then); tokens; 5 per encoder layer; decoder.
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(103);
    let config = MpiFormerConfig {
        n_layers: 8,
        ..MpiFormerConfig::small_on_robot()
    };
    let w = MpiFormerWeights::random(config, &mut rng).unwrap();
    let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let obstacles = scene.surface_points(512, &mut rng).unwrap();
    let q = robot.neutral.clone();
    let obs = [Observation {
        q: &q,
        target: robot.target_pose(&q).unwrap(),
        obstacle_points: &obstacles,
    }];
    let (_, used) = counters::count(|| policy.step(gpu, &obs).unwrap());
    let planned = 3 + 1 + 2 + 3 * 6 + 1 + 8 * 5 + 1;
    assert_eq!(used.dispatches, planned, "{used}");
    assert!(used.dispatches <= 66 && used.submits == 1, "{used}");
}

#[test]
fn a_forward_that_overflows_is_a_typed_error_never_a_nan_delta() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut rng = testing::rng(103);
    let mut w = MpiFormerWeights::random(MpiFormerConfig::small_on_robot(), &mut rng).unwrap();
    // Finite weights that overflow f32 within two layers (a diverged run).
    for t in w.tensors.values_mut() {
        t.data.iter_mut().for_each(|v| *v *= 1e30);
    }
    let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
    let pts = vec![[0.5f32, 0.0, 0.3]; 512];
    let target = robot.target_pose(&robot.neutral).unwrap();
    let err = policy
        .step(
            gpu,
            &[Observation {
                q: &robot.neutral,
                target,
                obstacle_points: &pts,
            }],
        )
        .expect_err("a NaN Δq must not be returned");
    let msg = err.to_string();
    assert!(msg.contains("not finite") && msg.contains("Δq"), "{msg}");
}
