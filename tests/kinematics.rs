//! Batched FK on the GPU against its CPU twin (f64 chain), on random
//! configurations within the Real limits, at an odd batch size.
//!
//! Tolerance: 2e-5 (metres, and rotation entries). The kernel composes 13
//! f32 poses; each composition rounds at ~6e-8 relative on values ≤ 1, so the
//! chain drifts by a few 1e-7 — 2e-5 leaves margin yet catches any wrong axis,
//! sign or order (those err by ≥ 1e-3).

use avoid_everything::gpu::{counters, Recorder};
use avoid_everything::robot::kinematics::{cpu, pose_rows, GpuRobot, POSE_FLOATS};
use avoid_everything::robot::Robot;
use avoid_everything::testing::{self, Tolerance};
use glam::DMat4;
use rand::Rng;

const TOL: Tolerance = Tolerance {
    abs: 2e-5,
    rel: 0.0,
};

fn random_configs(robot: &Robot, rng: &mut testing::TestRng, batch: usize) -> Vec<f32> {
    let l = &robot.real_limits;
    (0..batch)
        .flat_map(|_| {
            (0..7)
                .map(|j| rng.random_range(l.lower[j]..l.upper[j]) as f32)
                .collect::<Vec<_>>()
        })
        .collect()
}

fn vars_of(robot: &Robot, q: &[f32]) -> Vec<f32> {
    q.chunks(7)
        .flat_map(|c| {
            let mut v = c.to_vec();
            v.extend(robot.locked.iter().map(|&l| l as f32));
            v
        })
        .collect()
}

#[test]
fn fk_frames_and_placed_points_match_the_cpu_twin() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let mut rng = testing::rng(21);
        let batch = 37;
        let q = random_configs(&robot, &mut rng, batch);

        let fk = gr.arm_fk(gpu, batch).unwrap();
        fk.set_configurations(gpu, &q).unwrap();
        let robot_pts = gr.upload_points(gpu, &robot.points.robot, 0.0).unwrap();
        let spheres = gr.upload_spheres(gpu, &robot.spheres.scene).unwrap();
        // Robot points go into slots 0..2048 of a 6272-point cloud per configuration;
        // the rest must stay untouched (poisoned).
        let cloud = testing::poisoned(gpu, "cloud", &[batch, 6272, 4]);
        let sphere_out = testing::poisoned(gpu, "spheres", &[batch, 58, 4]);
        let place_robot = gr.place(gpu, &fk, &robot_pts, &cloud, 0, 6272).unwrap();
        let place_spheres = gr.place(gpu, &fk, &spheres, &sphere_out, 0, 58).unwrap();

        let ((), used) = counters::count(|| {
            let mut rec = Recorder::new(gpu, "fk step");
            fk.record(&mut rec);
            rec.dispatch(&place_robot);
            rec.dispatch(&place_spheres);
            rec.run().unwrap();
        });
        assert_eq!((used.dispatches, used.submits), (3, 1), "{used}");

        let roots = vec![DMat4::IDENTITY; batch];
        let want_frames = cpu::fk_frames(
            &robot,
            &vars_of(&robot, &q),
            &roots,
            robot.base,
            DMat4::IDENTITY,
        );
        testing::assert_close(
            "fk frames",
            &gpu.read(&fk.frames).unwrap(),
            &want_frames,
            TOL,
        );

        // Points: against f64 FK of each configuration directly (not via the twin's frames).
        let got_cloud = gpu.read(&cloud).unwrap();
        let got_spheres = gpu.read(&sphere_out).unwrap();
        let frames_of = robot.points.robot.frames(&robot.chain).unwrap();
        for b in 0..batch {
            let qb: Vec<f64> = q[b * 7..b * 7 + 7].iter().map(|&v| v as f64).collect();
            let poses = robot.fk(&qb).unwrap();
            let mut want = Vec::new();
            for (p, &f) in robot.points.robot.points.iter().zip(&frames_of) {
                let w = poses[f as usize].transform_point3(glam::DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                ));
                want.extend([w.x as f32, w.y as f32, w.z as f32, 0.0]);
            }
            let at = b * 6272 * 4;
            testing::assert_close(
                &format!("robot points, config {b}"),
                &got_cloud[at..at + 2048 * 4],
                &want,
                TOL,
            );
            assert!(
                got_cloud[at + 2048 * 4..at + 6272 * 4]
                    .iter()
                    .all(|v| v.is_nan()),
                "placement wrote outside its slice"
            );
            let mut want = Vec::new();
            for s in &robot.spheres.scene {
                let c = poses[s.frame].transform_point3(s.centre);
                want.extend([c.x as f32, c.y as f32, c.z as f32, s.radius as f32]);
            }
            testing::assert_close(
                &format!("spheres, config {b}"),
                &got_spheres[b * 58 * 4..(b + 1) * 58 * 4],
                &want,
                TOL,
            );
        }
    });
}

#[test]
fn gripper_points_at_target_poses_match_the_arm_at_those_poses() {
    testing::each_device(|| {
        // The gripper placed at FK(q)'s right_gripper pose must coincide with the
        // arm's own hand and fingers at q.
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let mut rng = testing::rng(22);
        let batch = 13;
        let q = random_configs(&robot, &mut rng, batch);
        let targets: Vec<DMat4> = q
            .chunks(7)
            .map(|c| {
                robot
                    .target_pose(&c.iter().map(|&v| v as f64).collect::<Vec<_>>())
                    .unwrap()
            })
            .collect();

        let grip = gr.gripper_fk(gpu, batch).unwrap();
        grip.set_configurations(gpu, &vec![0.0; batch * 7]).unwrap();
        grip.set_roots(gpu, &targets).unwrap();
        let pts = gr.upload_points(gpu, &robot.points.gripper, 2.0).unwrap();
        let out = testing::poisoned(gpu, "gripper", &[batch, 128, 4]);
        let place = gr.place(gpu, &grip, &pts, &out, 0, 128).unwrap();
        // The FK-free path the policy takes: points in the target frame, placed on
        // the poses, into slots 5.. of a stride-140 buffer.
        let poses: Vec<f32> = targets
            .iter()
            .flat_map(|p| pose_rows(*p).concat())
            .collect();
        let gposes = gpu.tensor("poses", &[batch, POSE_FLOATS], &poses).unwrap();
        let at_target = gr
            .upload_points_at_target(gpu, &robot.points.gripper, 2.0)
            .unwrap();
        let rigid = gpu.filled("rigid", &[batch, 140, 4], 9.0f32).unwrap();
        let place_rigid = gr
            .place_on_poses(gpu, &gposes, &at_target, &rigid, 5, 140)
            .unwrap();
        let mut rec = Recorder::new(gpu, "gripper");
        grip.record(&mut rec);
        rec.dispatch(&place);
        rec.dispatch(&place_rigid);
        rec.run().unwrap();

        let got = gpu.read(&out).unwrap();
        let got_rigid = gpu.read(&rigid).unwrap();
        let frames_of = robot.points.gripper.frames(&robot.chain).unwrap();
        for b in 0..batch {
            let qb: Vec<f64> = q[b * 7..b * 7 + 7].iter().map(|&v| v as f64).collect();
            let poses = robot.fk(&qb).unwrap();
            let want: Vec<f32> = robot
                .points
                .gripper
                .points
                .iter()
                .zip(&frames_of)
                .flat_map(|(p, &f)| {
                    let w = poses[f as usize].transform_point3(glam::DVec3::new(
                        p[0] as f64,
                        p[1] as f64,
                        p[2] as f64,
                    ));
                    [w.x as f32, w.y as f32, w.z as f32, 2.0]
                })
                .collect();
            testing::assert_close(
                &format!("gripper points, config {b}"),
                &got[b * 512..(b + 1) * 512],
                &want,
                TOL,
            );
            let row = &got_rigid[b * 560..(b + 1) * 560];
            testing::assert_close(
                &format!("gripper points on the pose, config {b}"),
                &row[20..20 + 512],
                &want,
                TOL,
            );
            assert!(row[..20].iter().chain(&row[532..]).all(|&v| v == 9.0));
        }
        // Frames outside the gripper subtree are never written.
        let frames = gpu.read(&grip.frames).unwrap();
        let link3 = robot.chain.frame("panda_link3").unwrap();
        assert!(frames[link3 * POSE_FLOATS..(link3 + 1) * POSE_FLOATS]
            .iter()
            .all(|&v| v == 0.0));
    });
}

#[test]
fn bad_fk_inputs_are_refused() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let gr = GpuRobot::new(gpu, &robot).unwrap();
        let fk = gr.arm_fk(gpu, 2).unwrap();
        assert!(fk.set_configurations(gpu, &[0.0; 13]).is_err());
        let mut q = [0.0f32; 14];
        q[3] = f32::NAN;
        assert!(fk
            .set_configurations(gpu, &q)
            .unwrap_err()
            .to_string()
            .contains("NaN"));
        assert!(gr.arm_fk(gpu, 0).is_err());
        let pts = gr.upload_points(gpu, &robot.points.robot, 0.0).unwrap();
        let small = gpu.zeros::<f32>("small", &[2, 100, 4]);
        let err = gr.place(gpu, &fk, &pts, &small, 0, 2048).err().unwrap();
        assert!(err.to_string().contains("small"), "{err}");
    });
}
