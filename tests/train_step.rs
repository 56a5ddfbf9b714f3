//! The whole training step on the GPU learns: steps on one fixed batch cut
//! its loss (the overfitting check: every part of the step — clouds,
//! forward, loss, backward, optimiser — must be right for it to fall), and a
//! model that does not fit the robot's point sets is refused.

use avoid_everything::bench::train::synthetic_data;
use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::robot::Robot;
use avoid_everything::testing;
use avoid_everything::train::adamw::AdamWOptions;
use avoid_everything::train::batch::{StateSampler, INPUT_NOISE_RAD};
use avoid_everything::train::step::{Trainer, TrainerOptions};
use rand::SeedableRng;

#[test]
fn steps_on_a_fixed_batch_cut_its_loss() {
    let w = MpiFormerWeights::random(
        MpiFormerConfig::small_on_robot(),
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(3),
    )
    .unwrap();
    fixed_batch_loss_falls(ModelWeights::MpiFormer(w));
}

#[test]
fn mpinets_steps_on_a_fixed_batch_cut_its_loss() {
    let w = MpiNetsWeights::random(
        MpiNetsConfig::small_on_robot(),
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(3),
    )
    .unwrap();
    fixed_batch_loss_falls(ModelWeights::MpiNets(w));
}

fn fixed_batch_loss_falls(w: ModelWeights) {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let mut data = synthetic_data(&robot).unwrap();
    data = data.select(&[0]);
    let opts = AdamWOptions {
        min_lr: 3e-4,
        max_lr: 3e-4,
        warmup_steps: 0,
        ..AdamWOptions::default()
    };
    let opts = TrainerOptions {
        batch: 2,
        adamw: opts,
        seed: 7,
        dropout: 0.0,
        ..TrainerOptions::default()
    };
    let mut t = Trainer::new(gpu, &robot, &w, data, opts).unwrap();
    let probe = [(0, 3), (0, 6)];
    let before = t.loss_on(gpu, &probe).unwrap();
    assert!(
        before.point_match > 0.0 && before.total.is_finite(),
        "{before:?}"
    );
    let mut losses = Vec::new();
    for _ in 0..8 {
        losses.push(t.step_on(gpu, &probe).unwrap().total);
    }
    let after = t.loss_on(gpu, &probe).unwrap();
    eprintln!(
        "fixed batch: {} → {} ({losses:?})",
        before.total, after.total
    );
    assert!(
        after.total < 0.7 * before.total,
        "loss on fixed states {} → {} (training losses {losses:?})",
        before.total,
        after.total
    );
    assert_eq!(t.optimizer.steps, 8);
}

#[test]
fn a_model_that_does_not_fit_the_robot_is_refused() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let data = synthetic_data(&robot).unwrap();
    let w = MpiFormerWeights::random(
        MpiFormerConfig::small(),
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(3),
    )
    .unwrap();
    let err = Trainer::new(
        gpu,
        &robot,
        &ModelWeights::MpiFormer(w),
        data,
        TrainerOptions::default(),
    )
    .err()
    .expect("refused");
    assert!(err.to_string().contains("point sets"), "{err}");
}

/// `input_noise` reaches the step: with it off, a step's loss (taken before
/// its update) equals the noise-free loss on the states it drew; with the
/// released noise it does not.
#[test]
fn the_input_noise_setting_decides_whether_a_step_sees_noisy_states() {
    let gpu = testing::gpu();
    let robot = Robot::panda().unwrap();
    let w = ModelWeights::MpiFormer(
        MpiFormerWeights::random(
            MpiFormerConfig::small_on_robot(),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(5),
        )
        .unwrap(),
    );
    let data = synthetic_data(&robot).unwrap();
    let first_step_and_clean_loss = |noise: f64| {
        let opts = TrainerOptions {
            batch: 2,
            seed: 4,
            dropout: 0.0,
            input_noise: noise,
            ..TrainerOptions::default()
        };
        let mut t = Trainer::new(gpu, &robot, &w, data.clone(), opts).unwrap();
        // The states the first step draws: a fresh sampler with the run's seed.
        let states = StateSampler::new(&t.data, 4).unwrap().next(2);
        let clean = t.loss_on(gpu, &states).unwrap().total;
        (t.step(gpu).unwrap().total, clean)
    };
    let relative = |(a, b): (f64, f64)| (a - b).abs() / b.abs();
    let off = relative(first_step_and_clean_loss(0.0));
    assert!(
        off <= 1e-6,
        "noise off: the step saw other inputs ({off:e})"
    );
    let on = relative(first_step_and_clean_loss(INPUT_NOISE_RAD));
    assert!(
        on > 1e-5,
        "the released noise changed the loss by only {on:e}"
    );
}
