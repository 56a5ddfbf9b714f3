//! Batched rollouts on the GPU: the step kernels against their CPU twins, the
//! evaluation rollout against the control-loop API stepped by hand and the
//! CPU collision and reaching checks, and ROPE's stop-at-collision rules.

use avoid_everything::gpu::Recorder;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::mpiformer::MpiFormer;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::policy::{Observation, Policy};
use avoid_everything::robot::kinematics::pose_rows;
use avoid_everything::robot::{JointLimits, Robot};
use avoid_everything::rollout::kernels::{
    self, cpu, Status, StatusMode, StepBuffers, StepShape, NONE,
};
use avoid_everything::rollout::{Rollout, RolloutMode, RolloutProblem};
use avoid_everything::scene::collision::{self, CollisionRule};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::{Cuboid, Obstacles};
use avoid_everything::testing::{self, Tolerance};
use glam::{DMat4, DVec3};
use rand::Rng;

#[test]
fn step_kernels_match_their_cpu_twins() {
    testing::each_device(|| {
        // advance: one f32 add, clamp and affine map per joint (same order as the
        // twin): exact. status: decisions, compared exactly; the reaching inputs
        // are kept well away from the 1 cm / 15° thresholds.
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        // The Panda's 7 joints (as before), then a 6-joint arm (its first six)
        // and an 8-joint one (MAX_DOF: a copy of joint 1 appended).
        let panda = robot.real_limits.clone();
        let arms = [
            panda.clone(),
            JointLimits::new(panda.lower[..6].to_vec(), panda.upper[..6].to_vec()).unwrap(),
            JointLimits::new(
                [&panda.lower[..], &panda.lower[..1]].concat(),
                [&panda.upper[..], &panda.upper[..1]].concat(),
            )
            .unwrap(),
        ];
        for limits in arms {
            let dof = limits.dof();
            let mut rng = testing::rng(141);
            let (batch, n_vars, n_frames, traj_len, target_frame) = (37, 9, 5, 6, 3);
            for mode in [StatusMode::Evaluation, StatusMode::Rope] {
                let qn = testing::uniform(&mut rng, batch * dof, -1.0, 1.0);
                let delta = testing::uniform(&mut rng, batch * dof, -0.3, 0.3);
                let statuses: Vec<Status> = (0..batch)
                    .map(|_| {
                        let mut s = Status::fresh(rng.random_bool(0.7));
                        s.steps = rng.random_range(0..traj_len as u32);
                        if rng.random_bool(0.3) {
                            s.first_reach = rng.random_range(0..=s.steps);
                        }
                        s.scene_hit = rng.random_bool(0.2) as u32;
                        s
                    })
                    .collect();
                let flags: Vec<u32> = (0..2 * batch)
                    .map(|_| rng.random_bool(0.3) as u32)
                    .collect();
                // Targets, and FK frames either on them (reaching) or 5 cm / 40° away.
                let mut frames = vec![0.0f32; batch * n_frames * 12];
                let mut targets = Vec::new();
                let mut reached = Vec::new();
                for b in 0..batch {
                    let t = DMat4::from_rotation_translation(
                        glam::DQuat::from_euler(
                            glam::EulerRot::XYZ,
                            rng.random(),
                            rng.random(),
                            rng.random(),
                        ),
                        DVec3::new(rng.random(), rng.random(), rng.random()),
                    );
                    let near = rng.random_bool(0.5);
                    let f = if near {
                        t * DMat4::from_rotation_z(0.05)
                            * DMat4::from_translation(DVec3::new(0.003, 0.0, 0.0))
                    } else if rng.random_bool(0.5) {
                        t * DMat4::from_translation(DVec3::new(0.05, 0.0, 0.0))
                    } else {
                        t * DMat4::from_rotation_x(0.7)
                    };
                    targets.extend(pose_rows(t).concat());
                    let rows = pose_rows(f).concat();
                    frames[(b * n_frames + target_frame) * 12..][..12].copy_from_slice(&rows);
                    reached.push(near);
                }
                let t = |name: &str, v: &[f32]| gpu.tensor(name, &[v.len()], v).unwrap();
                let (g_delta, g_qn, g_frames, g_targets) = (
                    t("delta", &delta),
                    t("qn", &qn),
                    t("frames", &frames),
                    t("targets", &targets),
                );
                let g_cand = testing::poisoned(gpu, "cand", &[batch * dof]);
                let g_vars = gpu.filled("vars", &[batch * n_vars], 0.25f32).unwrap();
                let g_traj = gpu
                    .filled("traj", &[batch * traj_len * dof], 9.0f32)
                    .unwrap();
                let g_status = gpu.tensor("status", &[batch], &statuses).unwrap();
                let g_flags = gpu.tensor("flags", &[2 * batch], &flags).unwrap();
                let shape = StepShape {
                    batch,
                    mode,
                    n_vars,
                    n_frames,
                    target_frame,
                    traj_len,
                    limits: limits.clone(),
                };
                let bufs = StepBuffers {
                    delta: &g_delta,
                    qn: &g_qn,
                    cand: &g_cand,
                    vars: &g_vars,
                    traj: &g_traj,
                    status: &g_status,
                    frames: &g_frames,
                    targets: &g_targets,
                    flags: &g_flags,
                };
                // Initialise cand for inactive ROPE problems (advance leaves them).
                gpu.write(&g_cand, &qn).unwrap();
                let mut rec = Recorder::new(gpu, "rollout kernels");
                rec.dispatch(&kernels::advance(gpu, &shape, &bufs).unwrap());
                rec.dispatch(&kernels::status(gpu, &shape, &bufs, false).unwrap());
                rec.run().unwrap();
                let (cand, vars, traj, st, qn_after) = (
                    gpu.read(&g_cand).unwrap(),
                    gpu.read(&g_vars).unwrap(),
                    gpu.read(&g_traj).unwrap(),
                    gpu.read(&g_status).unwrap(),
                    gpu.read(&g_qn).unwrap(),
                );
                for b in 0..batch {
                    let r = b * dof..(b + 1) * dof;
                    let what = format!("{mode:?}, {dof} joints, problem {b}");
                    let adv = cpu::advance(
                        &qn[r.clone()],
                        &delta[r.clone()],
                        &limits,
                        &statuses[b],
                        mode,
                    );
                    let want_cand = adv.as_ref().map_or(qn[r.clone()].to_vec(), |a| a.0.clone());
                    testing::assert_close(&what, &cand[r.clone()], &want_cand, Tolerance::EXACT);
                    let slot = (statuses[b].steps as usize + 1).min(traj_len - 1);
                    let traj_row = &traj[(b * traj_len + slot) * dof..][..dof];
                    let vars_row = &vars[b * n_vars..b * n_vars + dof];
                    match &adv {
                        Some((_, rad)) => {
                            testing::assert_close(&what, traj_row, rad, Tolerance::EXACT);
                            testing::assert_close(&what, vars_row, rad, Tolerance::EXACT);
                        }
                        None => assert!(
                            traj_row.iter().all(|&v| v == 9.0)
                                && vars_row.iter().all(|&v| v == 0.25)
                        ),
                    }
                    assert!(
                        vars[b * n_vars + dof..(b + 1) * n_vars]
                            .iter()
                            .all(|&v| v == 0.25),
                        "fingers untouched"
                    );
                    assert_eq!(
                        cpu::reaches(
                            &frames[(b * n_frames + target_frame) * 12..][..12],
                            &targets[b * 12..][..12]
                        ),
                        reached[b]
                    );
                    let want = cpu::status(
                        &statuses[b],
                        reached[b],
                        flags[b] != 0,
                        flags[batch + b] != 0,
                        mode,
                        false,
                        traj_len as u32,
                    );
                    match want {
                        Some((want_st, commit)) => {
                            assert_eq!(st[b], want_st, "{what}");
                            let want_q = if commit {
                                &want_cand[..]
                            } else {
                                &qn[r.clone()]
                            };
                            assert_eq!(&qn_after[r.clone()], want_q, "{what}");
                        }
                        None => {
                            assert_eq!(st[b], statuses[b], "{what}");
                            assert_eq!(&qn_after[r.clone()], &qn[r.clone()], "{what}");
                        }
                    }
                }
            }
        }
    });
}

/// A scene, starts, targets and the obstacle points the policy sees.
type Problems = (Obstacles, Vec<Vec<f64>>, Vec<DMat4>, Vec<[f32; 3]>);

/// Two problems in a cubby: one whose target is its own start (reached at
/// once), one elsewhere.
fn problems(robot: &Robot, rng: &mut testing::TestRng) -> Problems {
    let scene = CubbyParams::sample(rng).obstacles();
    let points = scene.surface_points(512, rng).unwrap();
    let q0 = robot.neutral.clone();
    let mut q1 = robot.neutral.clone();
    q1[0] += 0.4;
    q1[3] += 0.2;
    let targets = vec![
        robot.target_pose(&q0).unwrap(),
        robot
            .target_pose(&robot.neutral.iter().map(|v| v * 0.9).collect::<Vec<_>>())
            .unwrap(),
    ];
    (scene, vec![q0, q1], targets, points)
}

#[test]
fn an_evaluation_rollout_matches_the_control_loop_and_the_cpu_checks() {
    testing::each_device(|| {
        // Trajectories: the rollout keeps q̃ in f32 on the GPU, the control loop
        // re-normalises radians in f64 each step; over 6 steps they agree to 1e-4 rad.
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let mut rng = testing::rng(142);
        let w = MpiFormerWeights::random(MpiFormerConfig::small_on_robot(), &mut rng).unwrap();
        let (scene, starts, targets, points) = problems(&robot, &mut rng);
        let steps = 6;
        let net = MpiFormer::new(gpu, &w, 2).unwrap();
        let mut rollout = Rollout::new(
            gpu,
            net,
            &robot,
            RolloutMode::Evaluation { steps },
            scene.len(),
        )
        .unwrap();
        let probs: Vec<RolloutProblem> = (0..2)
            .map(|i| RolloutProblem {
                start: &starts[i],
                target: targets[i],
                obstacles: &scene,
                obstacle_points: &points,
                skip: false,
            })
            .collect();
        let mut seen = Vec::new();
        let run = rollout.run(gpu, &probs, &mut |s| seen.push(s)).unwrap();
        assert_eq!(seen, (1..=steps).collect::<Vec<_>>());
        assert_eq!(run.steps, steps);

        // The same loop through the control-loop API, one step at a time.
        let mut policy = Policy::new(gpu, &w, &robot, 2).unwrap();
        let mut q = starts.clone();
        let mut want_traj = vec![q.clone()];
        for _ in 0..steps {
            let obs: Vec<Observation> = (0..2)
                .map(|i| Observation {
                    q: &q[i],
                    target: targets[i],
                    obstacle_points: &points,
                })
                .collect();
            let out = policy.step(gpu, &obs).unwrap();
            q = out.into_iter().map(|d| d.next_q).collect();
            want_traj.push(q.clone());
        }
        for (i, o) in run.outcomes.iter().enumerate() {
            assert_eq!(o.trajectory.len(), steps + 1);
            for (t, (state, want)) in o.trajectory.iter().zip(&want_traj).enumerate() {
                let got: Vec<f32> = state.iter().map(|&v| v as f32).collect();
                let want: Vec<f32> = want[i].iter().map(|&v| v as f32).collect();
                testing::assert_close(
                    &format!("problem {i}, state {t}"),
                    &got,
                    &want,
                    Tolerance::abs(1e-4),
                );
            }
            // The status against the CPU checks on the same states.
            let mut first_reach = None;
            let (mut scene_hit, mut self_hit) = (false, false);
            for (t, s) in o.trajectory.iter().enumerate() {
                if first_reach.is_some() {
                    break;
                }
                let c =
                    collision::cpu::check(&robot, &scene, s, CollisionRule::EVALUATION).unwrap();
                scene_hit |= c.scene_collision;
                self_hit |= c.self_collision;
                let f = pose_rows(robot.target_pose(s).unwrap()).concat();
                if cpu::reaches(&f, &pose_rows(targets[i]).concat()) {
                    first_reach = Some(t);
                }
            }
            assert_eq!(o.reached_at(), first_reach, "problem {i}");
            assert_eq!(
                (o.scene_collision(), o.self_collision()),
                (scene_hit, self_hit),
                "problem {i}"
            );
        }
        // Problem 0 starts at its target: reached at the start, its cut trajectory is one state.
        assert_eq!(run.outcomes[0].reached_at(), Some(0));
        assert_eq!(run.outcomes[0].cut().len(), 1);
    });
}

#[test]
fn a_rope_rollout_stops_at_the_first_collision_and_keeps_the_preceding_state() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let mut rng = testing::rng(143);
        let w = MpiFormerWeights::random(MpiFormerConfig::small_on_robot(), &mut rng).unwrap();
        // A block the arm stands inside: every state collides.
        let slab = Obstacles {
            cuboids: vec![Cuboid {
                centre: [0.0, 0.0, 0.5],
                dims: [3.0, 3.0, 1.0],
                quaternion: [1.0, 0.0, 0.0, 0.0],
            }],
            cylinders: vec![],
        };
        let points = slab.surface_points(512, &mut rng).unwrap();
        let start = robot.neutral.clone();
        let target = robot
            .target_pose(&robot.neutral.iter().map(|v| v * 0.8).collect::<Vec<_>>())
            .unwrap();
        let net = MpiFormer::new(gpu, &w, 3).unwrap();
        let mut rollout = Rollout::new(gpu, net, &robot, RolloutMode::ROPE, 1).unwrap();
        let p = |skip| RolloutProblem {
            start: &start,
            target,
            obstacles: &slab,
            obstacle_points: &points,
            skip,
        };
        let run = rollout
            .run(gpu, &[p(false), p(true), p(false)], &mut |_| {})
            .unwrap();
        // Both rolled-out problems collide on step 1: 2/3 > 20 % → early exit.
        assert!(run.early_exit);
        assert_eq!(run.steps, 1);
        for i in [0, 2] {
            let o = &run.outcomes[i];
            assert_eq!(o.first_scene_collision(), Some(1), "problem {i}");
            assert_eq!(o.status.running, 0);
            let colliding = o.colliding.as_ref().unwrap();
            assert_eq!(o.trajectory.len(), 2);
            for (a, b) in o.preceding.iter().zip(&start) {
                assert!((a - b).abs() < 1e-5, "the preceding state is the start");
            }
            for (a, b) in colliding.iter().zip(&o.trajectory[1]) {
                assert!((a - b).abs() < 1e-5, "the colliding state is the step's");
            }
            let c =
                collision::cpu::check(&robot, &slab, colliding, CollisionRule::EVALUATION).unwrap();
            assert!(c.scene_collision);
        }
        // The skipped problem was never rolled out.
        let skipped = &run.outcomes[1];
        assert_eq!(
            (
                skipped.status.steps,
                skipped.status.first_scene,
                skipped.colliding.is_none()
            ),
            (0, NONE, true)
        );
    });
}
