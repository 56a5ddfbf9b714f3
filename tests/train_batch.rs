//! Training batches: the state sampler's epochs, the joint inputs (noise,
//! clamping, edge-padded supervision), and the GPU clouds against the CPU
//! robot model — robot points at the noisy q, gripper points at the target,
//! obstacle points on the sample's own scene.

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::gpu::Recorder;
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::{generate_set, EnvKind, EnvOptions};
use avoid_everything::testing;
use avoid_everything::train::batch::{sample_inputs, StateSampler, TrainingBatch, INPUT_NOISE_RAD};
use glam::DVec3;
use rand::SeedableRng;

fn expert_set(robot: &Robot) -> ExpertSet {
    let mut set = ExpertSet::default();
    for (env, seed) in [(EnvKind::Cubby, 3), (EnvKind::Tabletop, 4)] {
        let p = generate_set(robot, env, seed, 1, &EnvOptions::default(), &|| {})
            .unwrap()
            .remove(0);
        let goal = p.goal.clone().unwrap();
        let t: Vec<Vec<f64>> = (0..5)
            .map(|k| {
                let a = k as f64 / 4.0;
                p.start
                    .iter()
                    .zip(&goal)
                    .map(|(s, g)| s + a * (g - s))
                    .collect()
            })
            .collect();
        set.trajectories.push(t);
        set.obstacles.push(p.obstacles.clone());
        set.env.push(Some(env));
    }
    set
}

#[test]
fn the_sampler_visits_every_state_once_per_epoch() {
    let robot = Robot::panda().unwrap();
    let set = expert_set(&robot);
    let mut s = StateSampler::new(&set, 1).unwrap();
    assert_eq!(s.len(), 10);
    let mut first = s.next(10);
    assert_eq!(s.epoch, 0);
    first.sort_unstable();
    let all: Vec<(usize, usize)> = (0..2).flat_map(|p| (0..5).map(move |t| (p, t))).collect();
    assert_eq!(first, all);
    let mut second = s.next(10);
    assert_eq!(s.epoch, 1);
    second.sort_unstable();
    assert_eq!(second, all);
    assert!(StateSampler::new(&ExpertSet::default(), 1).is_err());
    // A restored state continues exactly, across the epoch boundary too.
    s.next(7);
    let saved = s.state();
    let mut t = StateSampler::new(&set, 99).unwrap();
    t.restore(&saved).unwrap();
    assert_eq!(t.next(15), s.next(15));
    assert_eq!(t.epoch, s.epoch);
    let mut bad = saved.clone();
    bad.order[0] = bad.order[1];
    assert!(t.restore(&bad).is_err(), "a repeated index is not an order");
}

#[test]
fn joint_inputs_carry_the_released_noise_and_edge_padding() {
    let robot = Robot::panda().unwrap();
    let set = expert_set(&robot);
    let t = &set.trajectories[0];
    let limits = &robot.real_limits;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let n = 4000;
    let (mut sum, mut sq) = (0.0, 0.0);
    for _ in 0..n {
        let x = sample_inputs(&robot, t, 2, INPUT_NOISE_RAD, &mut rng).unwrap();
        let d = x.noisy[0] - t[2][0];
        sum += d;
        sq += d * d;
    }
    let (mean, std) = (
        sum / n as f64,
        (sq / n as f64 - (sum / n as f64).powi(2)).sqrt(),
    );
    assert!(
        mean.abs() < 0.002 && (std - 0.015).abs() < 0.0015,
        "mean {mean}, std {std}"
    );
    // The last state supervises itself; supervision is never noised.
    let x = sample_inputs(&robot, t, 4, INPUT_NOISE_RAD, &mut rng).unwrap();
    assert_eq!(x.supervision, limits.normalize(&t[4]).unwrap());
    assert_eq!(x.target, robot.target_pose(&t[4]).unwrap());
    let x = sample_inputs(&robot, t, 1, 0.0, &mut rng).unwrap();
    assert_eq!(x.q, limits.normalize(&t[1]).unwrap());
}

#[test]
fn gpu_batches_hold_the_right_clouds_and_joints() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let set = expert_set(&robot);
        let states = [(0, 0), (0, 4), (1, 2)];
        let max_prims = set
            .obstacles
            .iter()
            .map(|o| o.primitives().len())
            .max()
            .unwrap();
        let batch = TrainingBatch::new(gpu, &robot, 3, max_prims, 4096).unwrap();
        batch
            .load(
                gpu,
                &robot,
                &set,
                &states,
                INPUT_NOISE_RAD,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(9),
            )
            .unwrap();
        let mut rec = Recorder::new(gpu, "batch");
        batch.record(gpu, &mut rec, 4);
        rec.run().unwrap();
        let cloud = gpu.read(&batch.cloud).unwrap();
        let (q, sup) = (
            gpu.read(&batch.q).unwrap(),
            gpu.read(&batch.target).unwrap(),
        );
        // The same draws on the CPU.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let (nr, ng) = (robot.points.robot.len(), robot.points.gripper.len());
        let stride = nr + 4096 + ng;
        let robot_frames = robot.points.robot.frames(&robot.chain).unwrap();
        let grip_frames = robot.points.gripper.frames(&robot.chain).unwrap();
        let at = |b: usize, i: usize| {
            let e = (b * stride + i) * 4;
            (
                DVec3::new(cloud[e] as f64, cloud[e + 1] as f64, cloud[e + 2] as f64),
                cloud[e + 3],
            )
        };
        for (b, &(p, t)) in states.iter().enumerate() {
            let x =
                sample_inputs(&robot, &set.trajectories[p], t, INPUT_NOISE_RAD, &mut rng).unwrap();
            let (qn, sn, pose, noisy) = (x.q, x.supervision, x.target, x.noisy);
            for j in 0..7 {
                assert!((q[b * 7 + j] as f64 - qn[j]).abs() < 1e-6, "q[{b}, {j}]");
                assert!(
                    (sup[b * 7 + j] as f64 - sn[j]).abs() < 1e-6,
                    "supervision[{b}, {j}]"
                );
            }
            let frames = robot.fk(&noisy).unwrap();
            for (i, local) in robot.points.robot.points.iter().enumerate() {
                let want = frames[robot_frames[i] as usize].transform_point3(DVec3::new(
                    local[0] as f64,
                    local[1] as f64,
                    local[2] as f64,
                ));
                let (got, label) = at(b, i);
                assert!(
                    got.distance(want) < 1e-4 && label == 0.0,
                    "sample {b} robot point {i}"
                );
            }
            let grip = robot.gripper_fk(glam::DMat4::IDENTITY);
            for (i, local) in robot.points.gripper.points.iter().enumerate() {
                let l = DVec3::new(local[0] as f64, local[1] as f64, local[2] as f64);
                let want = pose.transform_point3(grip[grip_frames[i] as usize].transform_point3(l));
                let (got, label) = at(b, nr + 4096 + i);
                assert!(
                    got.distance(want) < 1e-4 && label == 2.0,
                    "sample {b} gripper point {i}"
                );
            }
            let prims = set.obstacles[p].primitives();
            for i in 0..4096 {
                let (got, label) = at(b, nr + i);
                let d = prims
                    .iter()
                    .map(|q| q.sdf(got).abs())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    d < 1e-4 && label == 1.0,
                    "sample {b} obstacle point {i}: {d} m off"
                );
            }
        }
    });
}
