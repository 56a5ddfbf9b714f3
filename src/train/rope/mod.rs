//! `avoid rope`: ROPE fine-tuning end to end (paper Algorithm 1, with the
//! intended semantics of spec-models §6 rather than the released defects).
//!
//! Each iteration: b expert states are drawn as in pretraining (input noise
//! 0.015 rad); the latest policy rolls out from them
//! (`RolloutMode::Rope`: ≤ 50 steps, stop at reaching or the first scene
//! collision, early exit past r·b collisions; states whose expert next state
//! already reaches are not rolled out); every colliding state is corrected on
//! the GPU (`rollout::correct`, groups of K that succeed together) into an
//! example (the state before the collision → its corrected next state). The
//! b expert examples go to the expert buffer, the corrections to the
//! correction buffer (`buffers`); whenever both hold enough, one update on
//! K = ⌊r·b⌋ corrections + b − K expert examples. The learning-rate warm-up
//! counts updates (the optimiser's steps). The rollout policy is rebuilt
//! from the trained weights after every update, so it is always the latest.
//!
//! On purpose unlike the released code: rollouts run the policy in
//! inference form (BatchNorm running statistics, no dropout); a failed
//! correction loses only its group, not the whole step. A resumed run
//! continues weights, optimiser, schedule and sampler; its buffers start
//! empty (they are not checkpointed).

pub mod buffers;

use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::eval::Summary;
use crate::fsutil::write_atomic;
use crate::gpu::Gpu;
use crate::model::any::NetWeights;
use crate::observe::fully_observed;
use crate::robot::Robot;
use crate::rollout::correct::{CorrectOptions, Corrector};
use crate::rollout::rope_round::{rope_round, RopeStart};
use crate::rollout::{Rollout, RolloutMode};
use crate::train::adamw::AdamWOptions;
use crate::train::batch::{Example, INPUT_NOISE_RAD};
use crate::train::loss::LossTerms;
use crate::train::run::{
    append_log, checkpoint, load_weights, open_run_dir, restore_optimizer, ValidationOptions,
    ValidationRow, OPTIMIZER, WEIGHTS,
};
use crate::train::step::{Trainer, TrainerOptions};
use crate::train::validate::Validation;
use buffers::Buffers;

#[derive(Clone, Debug)]
pub struct RopeOptions {
    /// Expert trajectories (the pretraining data).
    pub data: PathBuf,
    pub out: PathBuf,
    /// The pretrained weights a fresh run starts from.
    pub init: PathBuf,
    /// Total updates (optimiser steps) of the run.
    pub updates: u64,
    /// Stop after this many iterations even if the updates are not done (a
    /// policy that rarely collides makes few corrections).
    pub max_iterations: u64,
    /// b: states rolled out per iteration and examples per update.
    pub batch: usize,
    /// r: the share of corrections in each update (Appendix J; 0.2).
    pub ratio: f64,
    pub rollout_steps: usize,
    pub correct: CorrectOptions,
    pub adamw: AdamWOptions,
    pub dropout: f64,
    pub seed: u64,
    pub checkpoint_every: u64,
    pub validation: Option<ValidationOptions>,
    pub resume: bool,
}

impl RopeOptions {
    /// rope.yaml's optimiser: AdamW (0.9, 0.95), decay 1e-4, warm-up 1e-5 → 7e-5 over 5000 updates.
    pub fn rope_adamw() -> AdamWOptions {
        AdamWOptions {
            max_lr: 7e-5,
            ..AdamWOptions::default()
        }
    }
}

/// What one iteration did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct IterationStats {
    pub iteration: u64,
    pub rolled_out: usize,
    pub skipped_reaching: usize,
    pub reached: usize,
    pub collided: usize,
    pub corrected: usize,
    pub correction_failed: usize,
    pub early_exit: bool,
    pub corrections_buffered: usize,
    pub expert_buffered: usize,
    /// The update's loss terms, when the buffers allowed one.
    pub update: Option<LossTerms>,
    pub step: u64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RopeSummary {
    pub iterations: u64,
    pub updates: u64,
    pub resumed_at: Option<u64>,
    pub rolled_out: usize,
    pub collided: usize,
    pub corrected: usize,
    pub correction_failed: usize,
    pub seconds: f64,
    pub weights: PathBuf,
    pub interrupted: bool,
    pub validations: Vec<ValidationRow>,
}

const LOG: &str = "rope.csv";
const VAL_LOG: &str = "val.csv";

fn log_err(dir: &std::path::Path, name: &str) -> impl Fn(std::io::Error) -> Error {
    let path = dir.join(name);
    move |e| Error::io(&path, e)
}

/// Runs (or resumes) ROPE in `opts.out`; `progress` sees each iteration.
pub fn rope(
    gpu: &Gpu,
    robot: &Robot,
    opts: &RopeOptions,
    stop: &std::sync::atomic::AtomicBool,
    mut progress: impl FnMut(&IterationStats),
) -> Result<RopeSummary> {
    let dir = &opts.out;
    let (_lock, existing) = open_run_dir(dir, opts.resume)?;
    if opts.batch == 0 || opts.checkpoint_every == 0 || opts.rollout_steps == 0 {
        return Err(Error::invalid(
            "--batch / --checkpoint-every / --rollout-steps",
            "must be at least 1",
        ));
    }
    if !(0.0..1.0).contains(&opts.ratio) || opts.ratio == 0.0 {
        return Err(Error::invalid(
            "--ratio",
            format!("{} is not in (0, 1)", opts.ratio),
        ));
    }
    let data = ExpertSet::read(&opts.data, robot)?;
    let weights = load_weights(&if existing {
        dir.join(WEIGHTS)
    } else {
        opts.init.clone()
    })?;
    let model_robot = crate::observe::robot_for(robot, weights.robot_points())?;
    let trainer_opts = TrainerOptions {
        batch: opts.batch,
        adamw: opts.adamw.clone(),
        seed: opts.seed,
        dropout: opts.dropout,
        ..TrainerOptions::default()
    };
    let mut t = Trainer::new(gpu, &model_robot, &weights, data, trainer_opts)?;
    let resumed_at = if existing {
        restore_optimizer(gpu, &mut t, &dir.join(OPTIMIZER))?;
        Some(t.optimizer.steps)
    } else {
        None
    };
    let validation = match &opts.validation {
        Some(v) => Some((
            v.every,
            Validation::load(&v.problems, robot, v.count, v.batch, opts.seed)?,
        )),
        None => None,
    };
    let info = serde_json::json!({
        "data": opts.data, "init": opts.init, "updates": opts.updates, "batch": opts.batch,
        "ratio": opts.ratio, "rollout_steps": opts.rollout_steps, "seed": opts.seed,
        "dropout": opts.dropout, "correct": format!("{:?}", opts.correct),
        "adamw": format!("{:?}", opts.adamw),
    });
    write_atomic(
        &dir.join("rope.json"),
        serde_json::to_string_pretty(&info)
            .expect("json")
            .as_bytes(),
    )?;
    let mut log = append_log(
        &dir.join(LOG),
        Some("iteration,step,rolled_out,skipped_reaching,reached,collided,corrected,correction_failed,early_exit,corrections_buffered,expert_buffered,lr,point_match,collision,total,seconds"),
    )?;
    let mut val_log = append_log(
        &dir.join(VAL_LOG),
        Some("step,problems,success_rate,reaching_success_rate,collision_rate,mean_position_error_cm,mean_orientation_error_deg"),
    )?;
    let mut validations = Vec::new();
    let mut validate = |t: &Trainer, validations: &mut Vec<ValidationRow>| -> Result<()> {
        if let Some((_, v)) = &validation {
            let s: Summary = v.run(gpu, &t.model.weights(gpu)?, robot)?;
            writeln!(
                val_log,
                "{},{},{:.3},{:.3},{:.3},{:.4},{:.4}",
                t.optimizer.steps,
                s.problems,
                s.success_rate,
                s.reaching_success_rate,
                s.collision_rate,
                s.mean_position_error_cm,
                s.mean_orientation_error_deg
            )
            .map_err(log_err(dir, VAL_LOG))?;
            val_log.flush().map_err(log_err(dir, VAL_LOG))?;
            validations.push(ValidationRow {
                step: t.optimizer.steps,
                summary: s,
            });
        }
        Ok(())
    };
    if resumed_at.is_none() {
        validate(&t, &mut validations)?;
    }
    let val_every = validation.as_ref().map_or(0, |(e, _)| *e);

    let b = opts.batch;
    let mode = RolloutMode::Rope {
        max_steps: opts.rollout_steps,
        hard_negative_ratio: opts.ratio,
    };
    let mut buffers = Buffers::new(b, opts.ratio, 100 * b);
    let max_prims = crate::scene::max_primitives_of(&t.data.obstacles);
    let mut corrector = Corrector::new(gpu, &model_robot, buffers.k, max_prims, opts.correct)?;
    let n_obstacles = weights.obstacle_points();
    let mut points: HashMap<usize, Vec<[f32; 3]>> = HashMap::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0x0e0e);
    let began = Instant::now();
    let mut summary = RopeSummary {
        iterations: 0,
        updates: 0,
        resumed_at,
        rolled_out: 0,
        collided: 0,
        corrected: 0,
        correction_failed: 0,
        seconds: 0.0,
        weights: dir.join(WEIGHTS),
        interrupted: false,
        validations: Vec::new(),
    };
    // The rollout engine of the latest weights (rebuilt after each update).
    let mut rollout: Option<Rollout<Box<dyn crate::model::net::PolicyNet>>> = None;
    while t.optimizer.steps < opts.updates && summary.iterations < opts.max_iterations {
        summary.iterations += 1;
        let mut it = IterationStats {
            iteration: summary.iterations,
            ..IterationStats::default()
        };
        // 1. b expert states, noisy as in pretraining.
        let states = t.sampler.next(b);
        let examples: Vec<Example> = states
            .iter()
            .map(|&(p, s)| Example::expert(&t.robot, &t.data, p, s, INPUT_NOISE_RAD, &mut rng))
            .collect::<Result<_>>()?;
        // 2. Roll the latest policy out from them.
        if rollout.is_none() {
            let net = t.model.weights(gpu)?.build(gpu, b)?;
            rollout = Some(Rollout::new(gpu, net, &model_robot, mode, max_prims)?);
        }
        let engine = rollout.as_mut().expect("built");
        let mut targets = Vec::with_capacity(b);
        for e in &examples {
            let trajectory = &t.data.trajectories[e.problem];
            targets.push(t.robot.target_pose(&trajectory[trajectory.len() - 1])?);
            if let std::collections::hash_map::Entry::Vacant(slot) = points.entry(e.problem) {
                slot.insert(fully_observed(
                    &t.data.obstacles[e.problem],
                    opts.seed,
                    e.problem,
                    n_obstacles,
                )?);
            }
        }
        let starts: Vec<RopeStart> = examples
            .iter()
            .zip(&targets)
            .map(|(e, &target)| RopeStart {
                state: &e.state,
                expert_next: &e.next,
                target,
                obstacles: &t.data.obstacles[e.problem],
                obstacle_points: &points[&e.problem],
            })
            .collect();
        // 3. … and correct the colliding states, in groups that succeed together.
        let (fixed, round) = rope_round(
            gpu,
            engine,
            &mut corrector,
            &model_robot,
            &starts,
            buffers.k,
        )?;
        it.skipped_reaching = round.skipped_reaching;
        it.rolled_out = round.rolled_out;
        it.early_exit = round.early_exit;
        it.reached = round.reached;
        it.collided = round.collided;
        it.correction_failed = round.corrections_failed();
        let corrected: Vec<Example> = fixed
            .into_iter()
            .map(|c| Example {
                problem: examples[c.start].problem,
                state: c.state,
                next: c.next,
            })
            .collect();
        it.corrected = corrected.len();
        buffers.add_corrections(corrected);
        buffers.add_expert(examples);
        // 4. One update on K corrections + b − K expert examples, if both buffers allow.
        let lr = t.optimizer.learning_rate();
        if let Some(mixed) = buffers.take_batch() {
            it.update = Some(t.step_on_examples(gpu, &mixed)?);
            rollout = None;
            summary.updates += 1;
        }
        it.corrections_buffered = buffers.corrections.len();
        it.expert_buffered = buffers.expert.len();
        it.step = t.optimizer.steps;
        summary.rolled_out += it.rolled_out;
        summary.collided += it.collided;
        summary.corrected += it.corrected;
        summary.correction_failed += it.correction_failed;
        let u = it.update;
        let (pm, col, tot) = u.map_or((String::new(), String::new(), String::new()), |u| {
            (
                format!("{:e}", u.point_match),
                format!("{:e}", u.collision),
                format!("{:e}", u.total),
            )
        });
        writeln!(
            log,
            "{},{},{},{},{},{},{},{},{},{},{},{lr:e},{pm},{col},{tot},{:.3}",
            it.iteration,
            it.step,
            it.rolled_out,
            it.skipped_reaching,
            it.reached,
            it.collided,
            it.corrected,
            it.correction_failed,
            it.early_exit as u8,
            it.corrections_buffered,
            it.expert_buffered,
            began.elapsed().as_secs_f64()
        )
        .map_err(log_err(dir, LOG))?;
        progress(&it);
        summary.interrupted = stop.load(std::sync::atomic::Ordering::Relaxed);
        let updated = it.update.is_some();
        let step = t.optimizer.steps;
        let end = step >= opts.updates || summary.iterations >= opts.max_iterations;
        if updated && val_every > 0 && step % val_every == 0 && !end {
            validate(&t, &mut validations)?;
        }
        if (updated && step % opts.checkpoint_every == 0) || end || summary.interrupted {
            log.flush().map_err(log_err(dir, LOG))?;
            checkpoint(gpu, &t, dir)?;
        }
        if summary.interrupted {
            break;
        }
    }
    if !summary.interrupted {
        validate(&t, &mut validations)?;
    }
    log.flush().map_err(log_err(dir, LOG))?;
    if !dir.join(WEIGHTS).exists() {
        checkpoint(gpu, &t, dir)?;
    }
    summary.seconds = began.elapsed().as_secs_f64();
    summary.validations = validations;
    Ok(summary)
}
