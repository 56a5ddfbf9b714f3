//! ROPE's correction on the GPU: the hinge loss and its FK-Jacobian gradient
//! against the f64 CPU loss and its finite differences; corrections that end
//! collision-free with 1 mm clearance; the give-up rule; the Adam variant.

use avoid_everything::robot::Robot;
use avoid_everything::rollout::correct::{cpu, CorrectOptions, Correction, Corrector, Optimizer};
use avoid_everything::scene::collision::{self, CollisionRule};
use avoid_everything::scene::env::cubby::CubbyParams;
use avoid_everything::scene::{Cuboid, Obstacles};
use avoid_everything::testing;
use rand::Rng;

/// Configurations near `scene` whose hinge loss lies in (lo, hi).
fn colliding(
    robot: &Robot,
    scene: &Obstacles,
    rng: &mut testing::TestRng,
    n: usize,
    lo: f64,
    hi: f64,
) -> Vec<Vec<f64>> {
    let l = &robot.real_limits;
    let mut out = Vec::new();
    for _ in 0..20000 {
        let q: Vec<f64> = (0..7)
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
    assert_eq!(
        out.len(),
        n,
        "found too few configurations with loss in ({lo}, {hi})"
    );
    out
}

#[test]
fn the_loss_and_its_gradient_match_the_cpu_and_finite_differences() {
    testing::each_device(|| {
        // Loss: f32 FK and SDF against f64, 1e-4 abs per config of a few spheres.
        // Gradient: central differences of the f64 loss (h = 1e-6) against the
        // analytic f32 Jacobian: 2e-3 abs + 2 % — the hinge is piecewise linear, so
        // a sphere crossing its margin inside ±h is the only other source of error.
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let mut rng = testing::rng(161);
        let scene = CubbyParams::sample(&mut rng).obstacles();
        let configs = colliding(&robot, &scene, &mut rng, 6, 0.02, 0.4);
        let scenes = vec![&scene; configs.len()];
        let mut c = Corrector::new(
            gpu,
            &robot,
            8,
            scene.primitives().len(),
            CorrectOptions::default(),
        )
        .unwrap();
        let got = c.loss_and_gradient(gpu, &configs, &scenes).unwrap();
        let mut checked = 0;
        for (q, (loss, grad)) in configs.iter().zip(&got) {
            let want = cpu::hinge_loss(&robot, &scene, q, 0.001).unwrap();
            assert!((loss - want).abs() < 1e-4, "loss {loss} vs {want}");
            for j in 0..7 {
                let h = 1e-6;
                let at = |d: f64| {
                    let mut x = q.clone();
                    x[j] += d;
                    cpu::hinge_loss(&robot, &scene, &x, 0.001).unwrap()
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                assert!(
                    (grad[j] - fd).abs() < 2e-3 + 0.02 * fd.abs(),
                    "joint {j}: {} vs {fd} (q {q:?})",
                    grad[j]
                );
                checked += (fd.abs() > 1e-3) as usize;
            }
        }
        assert!(
            checked > 10,
            "the check must cover real gradients, not zeros"
        );
    });
}

#[test]
fn corrections_end_clear_of_the_scene_by_a_millimetre() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let mut rng = testing::rng(162);
        let scene = CubbyParams::sample(&mut rng).obstacles();
        // Shallow collisions, as a policy step produces: the released code's
        // joint success needs Σ loss ≤ 0.5 per config throughout.
        let configs = colliding(&robot, &scene, &mut rng, 3, 0.002, 0.05);
        let scenes = vec![&scene; configs.len()];
        for optimizer in [
            Optimizer::FreshAdam { lr: 1e-3 },
            Optimizer::Adam {
                lr: 1e-3,
                weight_decay: 0.0,
            },
        ] {
            let opts = CorrectOptions {
                optimizer,
                ..CorrectOptions::default()
            };
            let mut c = Corrector::new(gpu, &robot, 4, scene.primitives().len(), opts).unwrap();
            match c.correct(gpu, &configs, &scenes).unwrap() {
                Correction::Succeeded {
                    configs: fixed,
                    iterations,
                } => {
                    assert!(iterations > 0);
                    for (q, q0) in fixed.iter().zip(&configs) {
                        let check =
                            collision::cpu::check(&robot, &scene, q, CollisionRule::EVALUATION)
                                .unwrap();
                        assert!(!check.scene_collision, "{optimizer:?}: still colliding");
                        assert!(
                            check.scene_clearance >= 0.001 - 2e-6,
                            "{optimizer:?}: clearance {}",
                            check.scene_clearance
                        );
                        assert!(robot.real_limits.contains(q));
                        // The released optimiser moves at most 1 mrad per joint per iteration.
                        if let Optimizer::FreshAdam { .. } = optimizer {
                            for j in 0..7 {
                                assert!((q[j] - q0[j]).abs() <= 1e-3 * iterations as f64 + 1e-5);
                            }
                        }
                    }
                }
                other => panic!("{optimizer:?}: {other:?}"),
            }
        }
    });
}

#[test]
fn a_deep_collision_gives_up_at_once() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let block = Obstacles {
            cuboids: vec![Cuboid {
                centre: [0.0, 0.0, 0.5],
                dims: [3.0, 3.0, 1.0],
                quaternion: [1.0, 0.0, 0.0, 0.0],
            }],
            cylinders: vec![],
        };
        let mut c = Corrector::new(gpu, &robot, 2, 1, CorrectOptions::default()).unwrap();
        let r = c
            .correct(gpu, std::slice::from_ref(&robot.neutral), &[&block])
            .unwrap();
        match r {
            Correction::GaveUp { loss, iteration } => {
                assert_eq!(iteration, 0);
                assert!(loss > 0.5);
            }
            other => panic!("{other:?}"),
        }
        // Bad input is refused.
        assert!(c.correct(gpu, &[], &[]).is_err());
    });
}

#[test]
fn the_update_kernel_matches_its_twin_for_both_optimisers() {
    testing::each_device(|| {
        // f32 state against f64 over 4 steps of 1e-3: 2e-6 rad. Gradients of mixed
        // sign and scale, some zero; configurations near the limits to exercise
        // the clamp.
        use avoid_everything::rollout::correct::cpu::{update, AdamState};
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let mut rng = testing::rng(163);
        let l = &robot.real_limits;
        let batch = 5;
        let configs: Vec<Vec<f64>> = (0..batch)
            .map(|b| {
                (0..7)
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
        let steps: Vec<Vec<[f64; 7]>> = (0..4)
            .map(|_| {
                (0..batch)
                    .map(|_| {
                        let mut g = [0.0; 7];
                        for v in g.iter_mut() {
                            *v = if rng.random_bool(0.15) {
                                0.0
                            } else {
                                rng.random_range(-1.0..1.0) * 10f64.powi(rng.random_range(-3..2))
                            };
                        }
                        g
                    })
                    .collect()
            })
            .collect();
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
            let mut c = Corrector::new(gpu, &robot, batch, 1, opts).unwrap();
            let got = c.update_steps(gpu, &configs, &steps).unwrap();
            for b in 0..batch {
                let mut state = AdamState::default();
                let mut s = configs[b].clone();
                for (k, grads) in steps.iter().enumerate() {
                    s = update(&s, &grads[b], &mut state, optimizer, l);
                    for j in 0..7 {
                        assert!(
                            (got[k][b][j] - s[j]).abs() < 2e-6,
                            "{optimizer:?}, config {b}, step {k}, joint {j}: {} vs {}",
                            got[k][b][j],
                            s[j]
                        );
                    }
                }
            }
        }
    });
}
