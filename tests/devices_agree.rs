//! The whole pipelines give the same results on the host device as on the
//! WGSL device (lavapipe or a GPU): an evaluation (batched rollouts, status
//! checks, metrics), a training run (clouds, forward, loss, backward, AdamW)
//! and a ROPE round (rollouts until collision, corrections, a mixed update).
//!
//! Tolerances: the two devices sum in different orders (last bits differ),
//! and a closed loop of an untrained policy carries those bits forward, so
//! states are compared to 1e-3 rad over the demo's 70 steps (measured: ~1e-5)
//! and losses to 1e-3 relative (measured: ~1e-6); counts must be equal.

mod common;

use avoid_everything::bench::train::synthetic_data;
use avoid_everything::demo::{self, DemoModel, DemoOptions, DemoPolicy};
use avoid_everything::gpu::Gpu;
use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::robot::Robot;
use avoid_everything::rollout::correct::CorrectOptions;
use avoid_everything::testing;
use avoid_everything::train::rope::{rope, IterationStats, RopeOptions};
use avoid_everything::train::step::{Trainer, TrainerOptions};
use rand::SeedableRng;

fn devices() -> [&'static Gpu; 2] {
    [testing::wgsl(), testing::host()]
}

fn close(what: &str, a: f64, b: f64, rel: f64) {
    assert!(
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-12),
        "{what}: {a} (WGSL) vs {b} (host)"
    );
}

#[test]
fn an_evaluation_agrees_on_both_devices() {
    let opts = DemoOptions {
        per_env: 1,
        policy: DemoPolicy::Untrained(DemoModel::Small),
        pictures: false,
        ..DemoOptions::default()
    };
    let [a, b] = devices().map(|g| demo::run(g, &opts, &mut |_| {}).unwrap());
    let mut worst = 0.0f64;
    for (i, (x, y)) in a
        .evaluation
        .outcomes
        .iter()
        .zip(&b.evaluation.outcomes)
        .enumerate()
    {
        assert_eq!(x.status, y.status, "problem {i}: status");
        assert_eq!(x.trajectory.len(), y.trajectory.len(), "problem {i}: steps");
        for (p, q) in x.trajectory.iter().zip(&y.trajectory) {
            for (u, v) in p.iter().zip(q) {
                worst = worst.max((u - v).abs());
            }
        }
    }
    eprintln!("largest state difference over the demo's rollouts: {worst:e} rad");
    assert!(worst <= 1e-3, "states differ by {worst} rad");
    let (sa, sb) = (a.evaluation.summary(), b.evaluation.summary());
    let rates = |s: &avoid_everything::eval::metrics::Summary| {
        (
            s.success_rate,
            s.reaching_success_rate,
            s.collision_rate,
            s.self_collision_rate,
        )
    };
    assert_eq!(rates(&sa), rates(&sb), "metrics");
    close(
        "mean position error",
        sa.mean_position_error_cm,
        sb.mean_position_error_cm,
        1e-3,
    );
}

#[test]
fn a_training_run_agrees_on_both_devices() {
    let robot = Robot::panda().unwrap();
    let w = MpiFormerWeights::random(
        MpiFormerConfig::small_on_robot(),
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(4),
    )
    .unwrap();
    let losses = devices().map(|gpu| {
        let opts = TrainerOptions {
            batch: 2,
            seed: 9,
            dropout: 0.1,
            ..TrainerOptions::default()
        };
        let data = synthetic_data(&robot).unwrap();
        let mut t =
            Trainer::new(gpu, &robot, &ModelWeights::MpiFormer(w.clone()), data, opts).unwrap();
        (0..3).map(|_| t.step(gpu).unwrap()).collect::<Vec<_>>()
    });
    for (s, (x, y)) in losses[0].iter().zip(&losses[1]).enumerate() {
        close(
            &format!("step {s} point match"),
            x.point_match,
            y.point_match,
            1e-3,
        );
        close(
            &format!("step {s} collision"),
            x.collision,
            y.collision,
            1e-3,
        );
    }
}

#[test]
fn a_rope_round_agrees_on_both_devices() {
    let robot = Robot::panda().unwrap();
    let runs = devices().map(|gpu| {
        let dir = common::TempDir::new(&format!("agree-{}", gpu.is_host()));
        let data = dir.join("data.hdf5");
        synthetic_data(&robot).unwrap().write(&data).unwrap();
        let init = dir.join("init.safetensors");
        testing::slow_random_policy(&init);
        let opts = RopeOptions {
            data,
            out: dir.join("run"),
            init,
            updates: 1,
            max_iterations: 2,
            batch: 4,
            ratio: 0.5,
            rollout_steps: 50,
            correct: CorrectOptions::default(),
            adamw: RopeOptions::rope_adamw(),
            dropout: 0.0,
            seed: 3,
            checkpoint_every: 1,
            validation: None,
            resume: false,
        };
        let stop = std::sync::atomic::AtomicBool::new(false);
        let mut seen: Vec<IterationStats> = Vec::new();
        rope(gpu, &robot, &opts, &stop, |it| seen.push(it.clone())).unwrap();
        seen
    });
    assert_eq!(runs[0].len(), runs[1].len(), "iterations");
    assert!(
        runs[0].iter().any(|it| it.collided > 0),
        "nothing collided: nothing compared"
    );
    for (x, y) in runs[0].iter().zip(&runs[1]) {
        let counts = |i: &IterationStats| {
            (
                i.rolled_out,
                i.reached,
                i.collided,
                i.corrected,
                i.correction_failed,
            )
        };
        assert_eq!(counts(x), counts(y), "iteration {}", x.iteration);
        match (&x.update, &y.update) {
            (Some(u), Some(v)) => close("update loss", u.total, v.total, 1e-3),
            (None, None) => {}
            _ => panic!("one device updated, the other did not: {x:?} / {y:?}"),
        }
    }
}
