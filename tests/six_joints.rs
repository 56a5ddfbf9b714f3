//! An arm of six joints end to end (issue 22): the Panda with its last joint
//! fixed (`testing::six_joint_panda`) runs a small MπFormer of dof 6 in a
//! rollout, one training step, and ROPE's correction, on the host device and
//! on the WGSL device, with outputs of six joints that agree. The
//! correction's twins also run on an 8-joint arm (`testing::eight_joint_panda`,
//! MAX_DOF), and arms past MAX_DOF are refused.
//!
//! Tolerances are those of the seven-joint tests: states to 1e-3 rad and
//! losses to 1e-3 relative between the devices (tests/devices_agree.rs), the
//! hinge loss to 1e-4 abs against the f64 twin and its gradient to central
//! differences within 2e-3 abs + 2 % (tests/correction.rs), the update to
//! 2e-6 rad against its f64 twin.

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::gpu::Gpu;
use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::mpiformer::MpiFormer;
use avoid_everything::model::mpinets::{MpiNets, MpiNetsConfig, MpiNetsWeights};
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::observe::robot_for;
use avoid_everything::policy::Policy;
use avoid_everything::robot::Robot;
use avoid_everything::rollout::correct::{cpu, CorrectOptions, Correction, Corrector, Optimizer};
use avoid_everything::rollout::{Rollout, RolloutMode, RolloutProblem};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::{Cuboid, Obstacles};
use avoid_everything::testing;
use avoid_everything::train::step::{Trainer, TrainerOptions};
use rand::Rng;

fn devices() -> [&'static Gpu; 2] {
    [testing::wgsl(), testing::host()]
}

fn close(what: &str, a: f64, b: f64, rel: f64) {
    assert!(
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-12),
        "{what}: {a} (WGSL) vs {b} (host)"
    );
}

/// The tiny MπFormer for six joints and the robot as it sees it (every 4th point).
fn model(seed: u64) -> (MpiFormerWeights, Robot) {
    let robot = robot_for(
        &testing::six_joint_panda(),
        testing::tiny_config().robot_points,
    )
    .unwrap();
    let config = MpiFormerConfig {
        dof: 6,
        ..testing::tiny_config()
    };
    let w = MpiFormerWeights::random(config, &mut testing::rng(seed)).unwrap();
    (w, robot)
}

fn block() -> Obstacles {
    Obstacles {
        cuboids: vec![Cuboid {
            centre: [0.55, 0.0, 0.25],
            dims: [0.2, 0.6, 0.5],
            quaternion: [1.0, 0.0, 0.0, 0.0],
        }],
        cylinders: vec![],
    }
}

#[test]
fn the_six_joint_arm_loads_and_a_seven_joint_model_is_refused() {
    let six = testing::six_joint_panda();
    assert_eq!(six.dof(), 6);
    assert_eq!(six.neutral.len(), 6);
    assert!(six.fk(&six.neutral).is_ok());
    let (w, robot) = model(1);
    let seven = MpiFormerWeights::random(testing::tiny_config(), &mut testing::rng(2)).unwrap();
    let gpu = testing::host();
    let err = Policy::new(gpu, &seven, &robot, 1).err().expect("refused");
    assert!(
        err.to_string().contains("6 arm joints") && err.to_string().contains("7 joints"),
        "{err}"
    );
    assert!(Policy::new(gpu, &w, &robot, 1).is_ok());
    // The weights' metadata carries the width; a file cut to another dof is refused by name.
    let bytes = w.to_safetensors().unwrap();
    let back = MpiFormerWeights::from_safetensors(&bytes, None).unwrap();
    assert_eq!(back.config.dof, 6);
    let mut wrong = w.clone();
    wrong.config.dof = 7;
    let err = wrong.validate().unwrap_err().to_string();
    assert!(
        err.contains("feature_embedder.weight") && err.contains("7 joints"),
        "{err}"
    );
}

#[test]
fn arms_past_max_dof_are_refused_with_a_typed_error() {
    use avoid_everything::error::Error;
    use avoid_everything::robot::{check_dof, MAX_DOF};
    assert_eq!(MAX_DOF, 8);
    for dof in 1..=MAX_DOF {
        assert!(check_dof("arm", dof).is_ok(), "{dof}");
    }
    for dof in [0, MAX_DOF + 1, 12] {
        let err = check_dof("arm", dof).unwrap_err();
        assert!(matches!(err, Error::InvalidArgument { .. }), "{err}");
        assert!(err.to_string().contains(&format!("{dof} joints")), "{err}");
    }
    let config = MpiFormerConfig {
        dof: MAX_DOF + 1,
        ..testing::tiny_config()
    };
    assert!(matches!(
        MpiFormerWeights::random(config, &mut testing::rng(1)),
        Err(Error::InvalidArgument { .. })
    ));
    let nets = MpiNetsConfig::small_on_robot().with_dof(MAX_DOF + 1);
    assert!(matches!(
        nets.validate(),
        Err(Error::InvalidArgument { .. })
    ));
    // Old metadata without the field reads as the Panda's seven joints.
    let mut json = serde_json::to_value(testing::tiny_config()).unwrap();
    assert!(json.get("dof").is_none(), "a 7-joint config writes no dof");
    json.as_object_mut().unwrap().remove("dof");
    let back: MpiFormerConfig = serde_json::from_value(json).unwrap();
    assert_eq!(back.dof, 7);
}

#[test]
fn a_rollout_of_six_joints_agrees_on_both_devices() {
    let (w, robot) = model(3);
    let scene = block();
    let points = scene.surface_points(256, &mut testing::rng(4)).unwrap();
    let starts = [robot.neutral.clone(), {
        let mut q = robot.neutral.clone();
        q[0] += 0.3;
        q
    }];
    let target = robot
        .target_pose(&robot.neutral.iter().map(|v| v * 0.9).collect::<Vec<_>>())
        .unwrap();
    let steps = 5;
    let runs = devices().map(|gpu| {
        let net = MpiFormer::new(gpu, &w, 2).unwrap();
        assert_eq!(net.delta.len(), 2 * 6);
        let mut rollout = Rollout::new(
            gpu,
            net,
            &robot,
            RolloutMode::Evaluation { steps },
            scene.len(),
        )
        .unwrap();
        let probs: Vec<RolloutProblem> = starts
            .iter()
            .map(|s| RolloutProblem {
                start: s,
                target,
                obstacles: &scene,
                obstacle_points: &points,
                skip: false,
            })
            .collect();
        rollout.run(gpu, &probs, &mut |_| {}).unwrap()
    });
    let mut worst = 0.0f64;
    for (i, (x, y)) in runs[0].outcomes.iter().zip(&runs[1].outcomes).enumerate() {
        assert_eq!(x.trajectory.len(), steps + 1, "problem {i}");
        assert_eq!(x.status, y.status, "problem {i}: status");
        for (p, q) in x.trajectory.iter().zip(&y.trajectory) {
            assert_eq!((p.len(), q.len()), (6, 6), "six joints per state");
            for (u, v) in p.iter().zip(q) {
                worst = worst.max((u - v).abs());
            }
        }
        assert!(
            x.trajectory.last() != x.trajectory.first(),
            "the policy moved the arm"
        );
    }
    assert!(worst <= 1e-3, "states differ by {worst} rad");

    // The control-loop API gives six joints too.
    for gpu in devices() {
        let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
        let obs = [avoid_everything::policy::Observation {
            q: &starts[0],
            target,
            obstacle_points: &points,
        }];
        let out = policy.step(gpu, &obs).unwrap();
        assert_eq!(out[0].next_q.len(), 6);
        assert_eq!(out[0].delta_normalized.len(), 6);
    }
}

#[test]
fn an_mpinets_forward_of_six_joints_agrees_on_both_devices() {
    let robot = testing::six_joint_panda();
    let config = MpiNetsConfig::small_on_robot().with_dof(6);
    assert_eq!(config.dof(), 6);
    let w = MpiNetsWeights::random(config, &mut testing::rng(5)).unwrap();
    let scene = block();
    let points = scene.surface_points(512, &mut testing::rng(6)).unwrap();
    let target = robot.target_pose(&robot.neutral).unwrap();
    let outs = devices().map(|gpu| {
        let mut policy = Policy::new(gpu, &w, &robot, 1).unwrap();
        let obs = [avoid_everything::policy::Observation {
            q: &robot.neutral,
            target,
            obstacle_points: &points,
        }];
        policy.step(gpu, &obs).unwrap().remove(0).delta_normalized
    });
    assert_eq!(outs[0].len(), 6);
    for (j, (a, b)) in outs[0].iter().zip(&outs[1]).enumerate() {
        assert!((a - b).abs() <= 1e-4, "joint {j}: {a} vs {b}");
    }
    // Built directly, its joint input and output are six wide.
    let net = MpiNets::new(testing::host(), &w, 2).unwrap();
    assert_eq!((net.q.len(), net.delta.len()), (12, 12));
}

#[test]
fn a_training_step_of_six_joints_agrees_on_both_devices() {
    let (w, robot) = model(7);
    // One straight expert path from the neutral pose, beside the block.
    let mut goal = robot.neutral.clone();
    goal[0] += 0.5;
    goal[3] += 0.3;
    let path: Vec<Vec<f64>> = (0..10)
        .map(|k| {
            let a = k as f64 / 9.0;
            robot
                .neutral
                .iter()
                .zip(&goal)
                .map(|(s, g)| s + a * (g - s))
                .collect()
        })
        .collect();
    let data = ExpertSet {
        trajectories: vec![path],
        obstacles: vec![block()],
        env: vec![None],
    };
    let losses = devices().map(|gpu| {
        let opts = TrainerOptions {
            batch: 2,
            seed: 9,
            dropout: 0.0,
            ..TrainerOptions::default()
        };
        let mut t = Trainer::new(
            gpu,
            &robot,
            &ModelWeights::MpiFormer(w.clone()),
            data.clone(),
            opts,
        )
        .unwrap();
        let probe = [(0, 2), (0, 5)];
        let first = t.step_on(gpu, &probe).unwrap();
        let after = t.loss_on(gpu, &probe).unwrap();
        (first, after)
    });
    for (what, x, y) in [
        ("step", losses[0].0, losses[1].0),
        ("after the step", losses[0].1, losses[1].1),
    ] {
        assert!(x.point_match > 0.0 && x.total.is_finite(), "{what}: {x:?}");
        close(
            &format!("{what} point match"),
            x.point_match,
            y.point_match,
            1e-3,
        );
        close(&format!("{what} collision"), x.collision, y.collision, 1e-3);
    }
}

/// Configurations of the six-joint arm near `scene` whose hinge loss lies in (lo, hi).
fn colliding(robot: &Robot, scene: &Obstacles, n: usize, lo: f64, hi: f64) -> Vec<Vec<f64>> {
    let mut rng = testing::rng(171);
    let l = &robot.real_limits;
    let mut out = Vec::new();
    for _ in 0..20000 {
        let q: Vec<f64> = (0..robot.dof())
            .map(|j| rng.random_range(l.lower[j]..l.upper[j]))
            .collect();
        let loss = cpu::hinge_loss(robot, scene, &q, 0.001).unwrap();
        if loss > lo && loss < hi {
            out.push(q);
            if out.len() == n {
                break;
            }
        }
    }
    assert_eq!(out.len(), n, "found too few colliding configurations");
    out
}

#[test]
fn a_correction_of_six_joints_matches_its_twins_on_both_devices() {
    correction_matches_its_twins(&testing::six_joint_panda());
}

#[test]
fn a_correction_of_eight_joints_matches_its_twins_on_both_devices() {
    correction_matches_its_twins(&testing::eight_joint_panda());
}

fn correction_matches_its_twins(robot: &Robot) {
    let dof = robot.dof();
    let scene = CubbyParams::sample(&mut testing::rng(170)).obstacles();
    let configs = colliding(robot, &scene, 4, 0.02, 0.4);
    let scenes = vec![&scene; configs.len()];
    let mut per_device = Vec::new();
    for gpu in devices() {
        let mut c = Corrector::new(
            gpu,
            robot,
            5,
            scene.primitives().len(),
            CorrectOptions::default(),
        )
        .unwrap();
        let got = c.loss_and_gradient(gpu, &configs, &scenes).unwrap();
        let mut checked = 0;
        for (q, (loss, grad)) in configs.iter().zip(&got) {
            assert_eq!(grad.len(), dof);
            let want = cpu::hinge_loss(robot, &scene, q, 0.001).unwrap();
            assert!((loss - want).abs() < 1e-4, "loss {loss} vs {want}");
            for j in 0..dof {
                let h = 1e-6;
                let at = |d: f64| {
                    let mut x = q.clone();
                    x[j] += d;
                    cpu::hinge_loss(robot, &scene, &x, 0.001).unwrap()
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                assert!(
                    (grad[j] - fd).abs() < 2e-3 + 0.02 * fd.abs(),
                    "joint {j}: {} vs {fd}",
                    grad[j]
                );
                checked += (fd.abs() > 1e-3) as usize;
            }
        }
        assert!(checked > 6, "the check must cover real gradients");
        // A correction runs and returns configurations of six joints when it succeeds.
        if let Correction::Succeeded { configs, .. } = c.correct(gpu, &configs, &scenes).unwrap() {
            assert!(configs.iter().all(|q| q.len() == dof));
        }
        per_device.push(got);
    }
    for (i, (a, b)) in per_device[0].iter().zip(&per_device[1]).enumerate() {
        assert!(
            (a.0 - b.0).abs() < 1e-4,
            "config {i}: loss {} vs {}",
            a.0,
            b.0
        );
    }

    // The update kernel against its twin, both optimisers.
    let l = &robot.real_limits;
    let mut rng = testing::rng(172);
    let batch = 3;
    let starts: Vec<Vec<f64>> = (0..batch)
        .map(|b| {
            (0..dof)
                .map(|j| {
                    if b == 0 {
                        l.upper[j] - 1e-4
                    } else {
                        rng.random_range(l.lower[j]..l.upper[j])
                    }
                })
                .collect()
        })
        .collect();
    let steps: Vec<Vec<Vec<f64>>> = (0..3)
        .map(|_| {
            (0..batch)
                .map(|_| (0..dof).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect()
        })
        .collect();
    for gpu in devices() {
        for optimizer in [
            Optimizer::FreshAdam { lr: 1e-3 },
            Optimizer::Adam {
                lr: 1e-3,
                weight_decay: 0.01,
            },
        ] {
            let opts = CorrectOptions {
                optimizer,
                ..CorrectOptions::default()
            };
            let mut c = Corrector::new(gpu, robot, batch, 1, opts).unwrap();
            let got = c.update_steps(gpu, &starts, &steps).unwrap();
            for b in 0..batch {
                let mut state = cpu::AdamState::default();
                let mut s = starts[b].clone();
                for (k, grads) in steps.iter().enumerate() {
                    s = cpu::update(&s, &grads[b], &mut state, optimizer, l);
                    assert_eq!(got[k][b].len(), dof);
                    for j in 0..dof {
                        assert!(
                            (got[k][b][j] - s[j]).abs() < 2e-6,
                            "{optimizer:?}, config {b}, step {k}, joint {j}"
                        );
                    }
                }
            }
        }
    }
}
