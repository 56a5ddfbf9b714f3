//! The training loss and optimiser: the f64 twin's gradient against central
//! differences, the GPU kernels against the twins on random batches, AdamW
//! against its closed-form first step and the schedule's anchor points.

#![allow(clippy::needless_range_loop)] // (example, joint) indices read clearer here

use avoid_everything::robot::Robot;
use avoid_everything::scene::{Cuboid, Cylinder, Obstacles};
use avoid_everything::testing;
use avoid_everything::train::adamw::{cpu as adam_cpu, AdamW, AdamWOptions};
use avoid_everything::train::loss::{
    cpu, ClampGradient, LossInput, LossOptions, LossPoints, TrainLoss,
};
use rand::Rng;

/// A batch whose predicted arms touch obstacles: a box on the forearm and a
/// cylinder by the hand at the current configuration, so the hinge is active.
struct Case {
    q: Vec<Vec<f64>>,
    delta: Vec<Vec<f64>>,
    target: Vec<Vec<f64>>,
    scenes: Vec<Obstacles>,
}

fn case(robot: &Robot, n: usize, seed: u64) -> Case {
    let mut rng = testing::rng(seed);
    let limits = &robot.real_limits;
    let mut c = Case {
        q: vec![],
        delta: vec![],
        target: vec![],
        scenes: vec![],
    };
    for b in 0..n {
        let q: Vec<f64> = (0..robot.dof())
            .map(|_| rng.random_range(-0.7..0.7))
            .collect();
        let mut delta: Vec<f64> = (0..robot.dof())
            .map(|_| rng.random_range(-0.05..0.05))
            .collect();
        if b == 1 {
            // Past the limit: the clamp stops this joint's gradient.
            delta[3] = 2.0;
        }
        let target: Vec<f64> = q
            .iter()
            .map(|v| v + rng.random_range(-0.05..0.05))
            .collect();
        let frames = robot.fk(&limits.unnormalize(&q).unwrap()).unwrap();
        let at = |name: &str| {
            let f = robot.chain.frame(name).unwrap();
            frames[f].w_axis.truncate()
        };
        let (elbow, hand) = (at("panda_link5"), at("panda_hand"));
        let mut scene = Obstacles::default();
        scene.cuboids.push(Cuboid {
            centre: (elbow + glam::DVec3::new(0.04, 0.0, 0.0)).to_array(),
            dims: [0.06, 0.2, 0.15],
            quaternion: [0.9659, 0.0, 0.0, 0.2588],
        });
        scene.cylinders.push(Cylinder::upright(
            (hand + glam::DVec3::new(0.0, 0.07, 0.0)).to_array(),
            0.03,
            0.2,
        ));
        c.q.push(q);
        c.delta.push(delta);
        c.target.push(target);
        c.scenes.push(scene);
    }
    c
}

fn inputs(c: &Case) -> Vec<LossInput<'_>> {
    (0..c.q.len())
        .map(|b| LossInput {
            q: &c.q[b],
            delta: &c.delta[b],
            target: &c.target[b],
            scene: &c.scenes[b],
        })
        .collect()
}

#[test]
fn the_twin_gradient_matches_central_differences() {
    let robot = Robot::panda().unwrap();
    let points = LossPoints::of(&robot).unwrap();
    assert_eq!(points.len(), robot.loss_points().len());
    let o = LossOptions::default();
    let mut c = case(&robot, 3, 5);
    let (terms, grads) = cpu::loss_and_grad(&robot, &points, &inputs(&c), &o).unwrap();
    assert!(
        terms.collision > 0.0 && terms.point_match > 0.0,
        "{terms:?}"
    );
    assert_eq!(grads[1][3], 0.0, "a clamped joint passes no gradient");
    let mut checked = 0;
    for b in 0..3 {
        for j in 0..7 {
            // Two step sizes: an L1 or hinge kink inside one step spoils that
            // difference only (thousands of point coordinates, some near 0).
            let g = grads[b][j];
            let fds: Vec<f64> = [1e-6, 1e-7]
                .iter()
                .map(|&h| {
                    let x0 = c.delta[b][j];
                    c.delta[b][j] = x0 + h;
                    let up = cpu::loss(&robot, &points, &inputs(&c), &o).unwrap().total;
                    c.delta[b][j] = x0 - h;
                    let down = cpu::loss(&robot, &points, &inputs(&c), &o).unwrap().total;
                    c.delta[b][j] = x0;
                    (up - down) / (2.0 * h)
                })
                .collect();
            assert!(
                fds.iter()
                    .any(|fd| (g - fd).abs() <= 1e-4 * fd.abs().max(g.abs()) + 1e-7),
                "example {b} joint {j}: analytic {g}, central differences {fds:?}"
            );
            if g.abs() > 1e-4 {
                checked += 1;
            }
        }
    }
    assert!(checked >= 15, "only {checked} non-trivial components");
}

#[test]
fn straight_through_passes_the_clamped_joints_gradient_and_changes_nothing_else() {
    let robot = Robot::panda().unwrap();
    let points = LossPoints::of(&robot).unwrap();
    let c = case(&robot, 3, 5);
    let zero = LossOptions::default();
    let through = LossOptions {
        clamp_gradient: ClampGradient::StraightThrough,
        ..zero
    };
    let (t0, g0) = cpu::loss_and_grad(&robot, &points, &inputs(&c), &zero).unwrap();
    let (t1, g1) = cpu::loss_and_grad(&robot, &points, &inputs(&c), &through).unwrap();
    assert_eq!(t0, t1, "the loss itself is the same");
    assert_eq!(g0[1][3], 0.0);
    assert!(g1[1][3].abs() > 1e-6, "the clamped joint gets {}", g1[1][3]);
    for b in 0..3 {
        for j in 0..7 {
            if (b, j) != (1, 3) {
                assert_eq!(g0[b][j], g1[b][j], "example {b} joint {j}");
            }
        }
    }
}

#[test]
fn the_gpu_loss_matches_the_twin() {
    gpu_loss_matches_the_twin(&Robot::panda().unwrap());
}

#[test]
fn the_gpu_loss_matches_the_twin_for_six_joints() {
    gpu_loss_matches_the_twin(&testing::six_joint_panda());
}

#[test]
fn the_gpu_loss_matches_the_twin_for_eight_joints() {
    gpu_loss_matches_the_twin(&testing::eight_joint_panda());
}

fn gpu_loss_matches_the_twin(robot: &Robot) {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let dof = robot.dof();
        let points = LossPoints::of(robot).unwrap();
        for (n, seed, clamp_gradient) in [
            (1, 11, ClampGradient::Zero),
            (5, 12, ClampGradient::Zero),
            (5, 12, ClampGradient::StraightThrough),
        ] {
            let o = LossOptions {
                clamp_gradient,
                ..LossOptions::default()
            };
            let c = case(robot, n, seed);
            let delta = gpu.zeros::<f32>("delta", &[n, dof]);
            let mut loss = TrainLoss::new(gpu, robot, n, 4, o, &delta).unwrap();
            let (got, grads) = loss.evaluate(gpu, &inputs(&c)).unwrap();
            let (want, want_grads) = cpu::loss_and_grad(robot, &points, &inputs(&c), &o).unwrap();
            for (name, a, b) in [
                ("point match", got.point_match, want.point_match),
                ("collision", got.collision, want.collision),
                ("total", got.total, want.total),
            ] {
                assert!(
                    (a - b).abs() <= 1e-4 * b.abs() + 1e-9,
                    "{name}: GPU {a}, CPU {b}"
                );
            }
            let scale = want_grads
                .iter()
                .flatten()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            for b in 0..n {
                for j in 0..dof {
                    let (a, w) = (grads[b][j], want_grads[b][j]);
                    assert!(
                        (a - w).abs() <= 2e-3 * w.abs() + 1e-4 * scale,
                        "example {b} joint {j}: GPU {a}, CPU {w}"
                    );
                }
            }
        }
    });
}

#[test]
fn a_bad_batch_is_refused() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let robot = Robot::panda().unwrap();
        let delta = gpu.zeros::<f32>("delta", &[2, 7]);
        assert!(TrainLoss::new(gpu, &robot, 3, 4, LossOptions::default(), &delta).is_err());
        let mut loss = TrainLoss::new(gpu, &robot, 2, 4, LossOptions::default(), &delta).unwrap();
        let c = case(&robot, 1, 3);
        let err = loss.evaluate(gpu, &inputs(&c)).unwrap_err();
        assert!(err.to_string().contains("loss batch"), "{err}");
    });
}

#[test]
fn the_schedule_ramps_then_holds() {
    let o = AdamWOptions::default();
    for (step, lr) in [(0, 1e-5), (2500, 3e-5), (5000, 5e-5), (1_000_000, 5e-5)] {
        assert!((o.learning_rate(step) - lr).abs() < 1e-15, "step {step}");
    }
}

#[test]
fn adamw_on_the_gpu_matches_the_twin_and_its_first_step() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let n = 3000;
        let mut rng = testing::rng(21);
        let w0: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let o = AdamWOptions {
            warmup_steps: 3,
            ..AdamWOptions::default()
        };
        let weights = gpu
            .tensor("w", &[n], &w0.iter().map(|&v| v as f32).collect::<Vec<_>>())
            .unwrap();
        let grads = gpu.zeros::<f32>("g", &[n]);
        let mut opt = AdamW::new(gpu, &weights, &grads, o.clone()).unwrap();
        let mut w = w0.clone();
        let mut state = adam_cpu::AdamWState::new(n);
        for step in 0..5 {
            // Norms from ~0.3 (no clipping) to ~30 (clipped to 1).
            let scale = if step % 2 == 0 { 0.5 } else { 0.005 };
            let g: Vec<f64> = (0..n).map(|_| rng.random_range(-scale..scale)).collect();
            gpu.write(&grads, &g.iter().map(|&v| v as f32).collect::<Vec<_>>())
                .unwrap();
            let mut rec = avoid_everything::gpu::Recorder::new(gpu, "adamw");
            opt.record_step(gpu, &mut rec);
            rec.run().unwrap();
            let before = w.clone();
            let norm = adam_cpu::step(&mut w, &g, &mut state, &o);
            if step == 0 {
                // The first step is closed-form: ±lr·(clipped g)/(|clipped g| + eps) after decay.
                assert!(norm > 1.0, "the first gradient is clipped");
                let lr = o.min_lr;
                for i in 0..n {
                    let gi = g[i] / (norm + 1e-6);
                    let want =
                        before[i] * (1.0 - lr * o.weight_decay) - lr * gi / (gi.abs() + o.eps);
                    assert!((w[i] - want).abs() < 1e-12, "first step of weight {i}");
                }
            }
            let got = gpu.read(&weights).unwrap();
            for i in 0..n {
                assert!(
                    (got[i] as f64 - w[i]).abs() <= 2e-7 * w[i].abs().max(1.0),
                    "step {step} weight {i}: GPU {}, CPU {}",
                    got[i],
                    w[i]
                );
            }
        }
        assert_eq!(opt.steps, 5);
        let m = gpu.read(&opt.m[0]).unwrap();
        let m_scale = state.m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 0..n {
            let (a, b) = (m[i] as f64, state.m[i]);
            assert!((a - b).abs() <= 1e-5 * m_scale, "m[{i}]: GPU {a}, CPU {b}");
        }
    });
}

#[test]
fn a_group_of_tensors_steps_as_one_arena_with_a_global_norm() {
    testing::each_device(|| {
        let gpu = testing::gpu();
        let sizes = [300, 7, 2000];
        let mut rng = testing::rng(22);
        let o = AdamWOptions::default();
        let total: usize = sizes.iter().sum();
        let mut w: Vec<f64> = (0..total).map(|_| rng.random_range(-1.0..1.0)).collect();
        let ws: Vec<_> = sizes
            .iter()
            .scan(0, |at, &n| {
                let t = gpu
                    .tensor(
                        "w",
                        &[n],
                        &w[*at..*at + n]
                            .iter()
                            .map(|&v| v as f32)
                            .collect::<Vec<_>>(),
                    )
                    .unwrap();
                *at += n;
                Some(t)
            })
            .collect();
        let gs: Vec<_> = sizes.iter().map(|&n| gpu.zeros::<f32>("g", &[n])).collect();
        let pairs: Vec<_> = ws.iter().zip(&gs).collect();
        let mut opt = AdamW::group(gpu, &pairs, o.clone()).unwrap();
        let mut state = adam_cpu::AdamWState::new(total);
        for _ in 0..3 {
            // Norm ≈ 14: clipped, and only the global norm gives the right factor.
            let g: Vec<f64> = (0..total).map(|_| rng.random_range(-0.5..0.5)).collect();
            let mut at = 0;
            for (t, &n) in gs.iter().zip(&sizes) {
                gpu.write(
                    t,
                    &g[at..at + n].iter().map(|&v| v as f32).collect::<Vec<_>>(),
                )
                .unwrap();
                at += n;
            }
            let mut rec = avoid_everything::gpu::Recorder::new(gpu, "adamw group");
            opt.record_step(gpu, &mut rec);
            rec.run().unwrap();
            assert!(adam_cpu::step(&mut w, &g, &mut state, &o) > 1.0);
        }
        let got: Vec<f32> = ws.iter().flat_map(|t| gpu.read(t).unwrap()).collect();
        for (i, (a, b)) in got.iter().zip(&w).enumerate() {
            assert!(
                (*a as f64 - b).abs() <= 2e-7 * b.abs().max(1.0),
                "weight {i}: GPU {a}, CPU {b}"
            );
        }
        assert!(AdamW::group(gpu, &[], o).is_err());
    });
}
