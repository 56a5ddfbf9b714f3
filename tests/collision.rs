//! Batched collision checks on the GPU against their CPU twins: self
//! clearance, row minima, and the whole FK → spheres → SDF → flags step.
//! Clearance tolerance 3e-5 m (f32 FK plus f32 SDF, both ~1e-6 in practice).

use avoid_everything::gpu::reduce::{self, Comparison};
use avoid_everything::gpu::{counters, Recorder};
use avoid_everything::robot::kinematics::GpuRobot;
use avoid_everything::robot::self_collision::{self, partner_lists, SelfPairs};
use avoid_everything::robot::Robot;
use avoid_everything::scene::collision::{cpu, CollisionCheck, CollisionRule};
use avoid_everything::scene::{Cuboid, Cylinder, Obstacles};
use avoid_everything::testing::{self, Tolerance};
use rand::Rng;

fn configs(robot: &Robot, rng: &mut testing::TestRng, n: usize) -> Vec<f32> {
    let l = &robot.real_limits;
    (0..n * 7)
        .map(|i| rng.random_range(l.lower[i % 7]..l.upper[i % 7]) as f32)
        .collect()
}

#[test]
fn row_min_matches_the_cpu_twin_for_both_comparisons() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let mut rng = testing::rng(41);
        let (rows, len) = (133, 57);
        let mut values = testing::uniform(&mut rng, rows * len, -0.5, 1.0);
        values[5 * len + 3] = 0.25; // a row whose minimum equals the threshold
        for v in &mut values[5 * len..6 * len] {
            *v = v.max(0.25);
        }
        let gv = gpu.tensor("values", &[rows, len], &values).unwrap();
        for cmp in [Comparison::Below, Comparison::AtOrBelow] {
            let mins = testing::poisoned(gpu, "mins", &[rows + 7]);
            let flags = gpu.filled::<u32>("flags", &[rows + 7], 77).unwrap();
            let d = reduce::row_min(gpu, &gv, rows, len, 0.25, cmp, &mins, &flags, 7).unwrap();
            let mut rec = Recorder::new(gpu, "row_min");
            rec.dispatch(&d);
            rec.run().unwrap();
            let (want_mins, want_flags) = reduce::cpu::row_min(&values, rows, len, 0.25, cmp);
            testing::assert_close(
                "row mins",
                &gpu.read(&mins).unwrap()[7..],
                &want_mins,
                Tolerance::EXACT,
            );
            let got_flags = gpu.read(&flags).unwrap();
            assert_eq!(&got_flags[7..], &want_flags[..]);
            assert_eq!(&got_flags[..7], &[77; 7], "wrote before its offset");
            assert_eq!(want_flags[5], (cmp == Comparison::AtOrBelow) as u32);
        }
    });
}

#[test]
fn self_clearance_matches_the_cpu_twin() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let mut rng = testing::rng(42);
        let batch = 29;
        let q = configs(&robot, &mut rng, batch);
        let fk = gr.arm_fk(gpu, batch).unwrap();
        fk.set_configurations(gpu, &q).unwrap();
        let local = gr.upload_spheres(gpu, &robot.spheres.self_spheres).unwrap();
        let n = local.len();
        let world = gpu.zeros::<f32>("self spheres", &[batch, n, 4]);
        let out = testing::poisoned(gpu, "self clearance", &[batch, n]);
        let pairs = SelfPairs::new(gpu, &robot.spheres).unwrap();
        let place = gr.place(gpu, &fk, &local, &world, 0, n).unwrap();
        let clear = pairs.clearance(gpu, &world, batch, 0, n, &out).unwrap();
        let mut rec = Recorder::new(gpu, "self");
        fk.record(&mut rec);
        rec.dispatch(&place);
        rec.dispatch(&clear);
        rec.run().unwrap();
        let spheres: Vec<[f32; 4]> =
            bytemuck::cast_slice::<f32, [f32; 4]>(&gpu.read(&world).unwrap()).to_vec();
        let (start, partners) = partner_lists(&robot.spheres);
        let want: Vec<f32> = (0..batch)
            .flat_map(|b| {
                self_collision::cpu::self_clearance(&spheres[b * n..(b + 1) * n], &start, &partners)
            })
            .collect();
        testing::assert_close(
            "self clearance",
            &gpu.read(&out).unwrap(),
            &want,
            Tolerance::abs(1e-6),
        );
    });
}

fn cubby_like(rng: &mut testing::TestRng) -> Obstacles {
    let mut cuboids = vec![Cuboid::axis_aligned([0.0, 0.0, -0.01], [2.0, 2.0, 0.0045])];
    for _ in 0..5 {
        cuboids.push(Cuboid {
            centre: [
                rng.random_range(0.3..0.8),
                rng.random_range(-0.6..0.6),
                rng.random_range(0.0..0.9),
            ],
            dims: [
                rng.random_range(0.05..0.4),
                rng.random_range(0.05..0.4),
                rng.random_range(0.05..0.4),
            ],
            quaternion: {
                let yaw: f64 = rng.random_range(-0.5..0.5);
                [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
            },
        });
    }
    Obstacles {
        cuboids,
        cylinders: vec![Cylinder::upright([0.5, 0.2, 0.3], 0.05, 0.3)],
    }
}

#[test]
fn the_batched_check_matches_the_f64_reference() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let mut rng = testing::rng(43);
        let (n_scenes, per_scene) = (4, 25);
        let batch = n_scenes * per_scene;
        let scenes: Vec<Obstacles> = (0..n_scenes).map(|_| cubby_like(&mut rng)).collect();
        for rule in [CollisionRule::PLANNING, CollisionRule::EVALUATION] {
            let mut check = CollisionCheck::new(gpu, &gr, batch, n_scenes, 12, rule).unwrap();
            check
                .scenes
                .set(gpu, &scenes.iter().collect::<Vec<_>>())
                .unwrap();
            let q = configs(&robot, &mut rng, batch);
            let (results, used) = counters::count(|| check.check(gpu, &q).unwrap());
            assert_eq!(
                (used.dispatches, used.submits, used.readbacks, used.uploads),
                (7, 1, 1, 1),
                "{used}"
            );
            let (mut hits, mut self_hits) = (0, 0);
            for (b, got) in results.iter().enumerate() {
                let qb: Vec<f64> = q[b * 7..b * 7 + 7].iter().map(|&v| v as f64).collect();
                let want = cpu::check(&robot, &scenes[b / per_scene], &qb, rule).unwrap();
                assert!(
                    (got.scene_clearance - want.scene_clearance).abs() < 3e-5,
                    "config {b}: {got:?} vs {want:?}"
                );
                assert!(
                    (got.self_clearance - want.self_clearance).abs() < 3e-5,
                    "config {b}: {got:?} vs {want:?}"
                );
                // Flags agree unless the clearance sits within rounding of the threshold.
                if (want.scene_clearance - rule.scene_buffer).abs() > 1e-4 {
                    assert_eq!(got.scene_collision, want.scene_collision, "config {b}");
                }
                if want.self_clearance.abs() > 1e-4 {
                    assert_eq!(got.self_collision, want.self_collision, "config {b}");
                }
                hits += want.scene_collision as usize;
                self_hits += want.self_collision as usize;
            }
            // Random configurations in a cluttered scene: both outcomes must occur.
            assert!(hits > 0 && hits < batch, "scene collisions {hits}/{batch}");
            assert!(
                self_hits > 0 && self_hits < batch,
                "self collisions {self_hits}/{batch}"
            );
        }
    });
}

#[test]
fn neutral_is_free_and_a_wall_through_the_arm_is_not() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let free = Obstacles {
            cuboids: vec![Cuboid::axis_aligned([0.0, 0.0, -0.02], [2.0, 2.0, 0.02])],
            cylinders: vec![],
        };
        let wall = Obstacles {
            cuboids: vec![Cuboid::axis_aligned([0.3, 0.0, 0.5], [0.05, 1.0, 1.0])],
            cylinders: vec![],
        };
        let mut check = CollisionCheck::new(gpu, &gr, 2, 2, 1, CollisionRule::EVALUATION).unwrap();
        check.scenes.set(gpu, &[&free, &wall]).unwrap();
        let q: Vec<f32> = robot
            .neutral
            .iter()
            .chain(&robot.neutral)
            .map(|&v| v as f32)
            .collect();
        let r = check.check(gpu, &q).unwrap();
        assert!(!r[0].scene_collision && !r[0].self_collision, "{:?}", r[0]);
        assert!(
            r[1].scene_collision && r[1].scene_clearance < -0.05,
            "{:?}",
            r[1]
        );
    });
}
