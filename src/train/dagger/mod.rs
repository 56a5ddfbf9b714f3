//! `avoid dagger`: DAgger and conservative DAgger (paper §5.1.4, Table 3).
//!
//! Each round: the latest policy rolls out (evaluation rollouts, 70 steps)
//! on up to `problems_per_round` training problems; for every rollout that
//! collides with the scene, the expert demonstrates the way to the
//! problem's goal from up to `states_per_trajectory` states the policy
//! visited before the collision (`relabel`); the demonstrations join the
//! training set (same scene, same goal), and the policy is fine-tuned on the
//! aggregate for `steps_per_round` steps. `conservative` plans with the 2 cm
//! buffer and drops states invalid under it or unsolvable. The aggregated
//! set is written to the run directory (`data.hdf5`, the official layout),
//! so DAgger followed by `avoid rope --data RUN/data.hdf5` is the paper's
//! best recipe. A run is not resumable (a finished round's checkpoint and
//! data are, as the inputs of another run).

pub mod relabel;

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::model::any::NetWeights;
use crate::plan::expert::ExpertOptions;
use crate::plan::validity::{CONSERVATIVE_BUFFER_M, PLANNING_BUFFER_M};
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode, RolloutProblem};
use crate::scene::env::problem_rng;
use crate::train::adamw::AdamWOptions;
use crate::train::batch::StateSampler;
use crate::train::run::{
    append_log, checkpoint, load_weights, ValidationOptions, ValidationRow, WEIGHTS,
};
use crate::train::step::{Trainer, TrainerOptions};
use crate::train::validate::Validation;
use relabel::{choose_states, relabel, Query, RelabelStats};

#[derive(Clone, Debug)]
pub struct DaggerOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub init: PathBuf,
    pub rounds: usize,
    pub problems_per_round: usize,
    pub states_per_trajectory: usize,
    pub steps_per_round: u64,
    pub batch: usize,
    pub rollout_batch: usize,
    pub conservative: bool,
    pub expert: ExpertOptions,
    pub adamw: AdamWOptions,
    pub dropout: f64,
    pub seed: u64,
    pub validation: Option<ValidationOptions>,
}

/// One round's counts.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RoundStats {
    pub round: usize,
    pub rollouts: usize,
    pub collided: usize,
    pub relabel: RelabelStats,
    pub trajectories: usize,
    pub mean_loss: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct DaggerSummary {
    pub rounds: Vec<RoundStats>,
    pub steps: u64,
    pub seconds: f64,
    pub weights: PathBuf,
    pub data: PathBuf,
    pub validations: Vec<ValidationRow>,
}

/// Runs DAgger in `opts.out` (a new directory).
pub fn dagger(
    gpu: &Gpu,
    robot: &Robot,
    opts: &DaggerOptions,
    mut progress: impl FnMut(&str),
) -> Result<DaggerSummary> {
    let dir = &opts.out;
    let _lock = crate::fsutil::RunLock::acquire(dir)?;
    if dir.join(WEIGHTS).exists() {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} already holds a run; DAgger runs are not resumed: start from its weights and data.hdf5 in another directory",
                dir.display()
            ),
        ));
    }
    if opts.batch == 0 || opts.rollout_batch == 0 {
        return Err(Error::invalid(
            "--batch / --rollout-batch",
            "must be at least 1",
        ));
    }
    let data = ExpertSet::read(&opts.data, robot)?;
    let original = data.len();
    let weights = load_weights(&opts.init)?;
    let model_robot = crate::observe::robot_for(robot, weights.robot_points())?;
    let trainer_opts = TrainerOptions {
        batch: opts.batch,
        adamw: opts.adamw.clone(),
        seed: opts.seed,
        dropout: opts.dropout,
        ..TrainerOptions::default()
    };
    let mut t = Trainer::new(gpu, &model_robot, &weights, data, trainer_opts)?;
    let validation = match &opts.validation {
        Some(v) => Some(Validation::load(
            &v.problems,
            robot,
            v.count,
            v.batch,
            opts.seed,
        )?),
        None => None,
    };
    let log_path = dir.join("dagger.csv");
    let mut log = append_log(
        &log_path,
        Some("round,rollouts,collided,queries,demonstrations,invalid_state,no_plan,rejected_trajectory,trajectories,mean_loss,seconds"),
    )?;
    let mut validations = Vec::new();
    let validate = |t: &Trainer, validations: &mut Vec<ValidationRow>| -> Result<()> {
        if let Some(v) = &validation {
            validations.push(ValidationRow {
                step: t.optimizer.steps,
                summary: v.run(gpu, &t.model.weights(gpu)?, robot)?,
            });
        }
        Ok(())
    };
    validate(&t, &mut validations)?;
    let buffer = if opts.conservative {
        CONSERVATIVE_BUFFER_M
    } else {
        PLANNING_BUFFER_M
    };
    let max_prims = crate::scene::max_primitives_of(&t.data.obstacles);
    let n_obstacles = weights.obstacle_points();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0xda99);
    let began = Instant::now();
    let mut rounds = Vec::new();
    for round in 1..=opts.rounds {
        progress(&format!("round {round}: rolling out"));
        // 1. Roll the latest policy out on training problems.
        let mut chosen: Vec<usize> = (0..original).collect();
        chosen.shuffle(&mut rng);
        chosen.truncate(opts.problems_per_round.max(1));
        let b = opts.rollout_batch.min(chosen.len());
        let net = t.model.weights(gpu)?.build(gpu, b)?;
        let mut rollout = Rollout::new(gpu, net, &model_robot, RolloutMode::EVALUATION, max_prims)?;
        let mut stats = RoundStats {
            round,
            rollouts: chosen.len(),
            ..RoundStats::default()
        };
        let mut queries = Vec::new();
        for chunk in chosen.chunks(b) {
            let starts: Vec<&Vec<f64>> =
                chunk.iter().map(|&p| &t.data.trajectories[p][0]).collect();
            let goals: Vec<&Vec<f64>> = chunk
                .iter()
                .map(|&p| t.data.trajectories[p].last().expect("non-empty"))
                .collect();
            let targets = goals
                .iter()
                .map(|g| t.robot.target_pose(g))
                .collect::<Result<Vec<_>>>()?;
            let points = chunk
                .iter()
                .map(|&p| {
                    let mut prng = problem_rng(opts.seed, p as u64);
                    t.data.obstacles[p].surface_points(n_obstacles, &mut prng)
                })
                .collect::<Result<Vec<_>>>()?;
            let batch: Vec<RolloutProblem> = chunk
                .iter()
                .enumerate()
                .map(|(i, &p)| RolloutProblem {
                    start: starts[i],
                    target: targets[i],
                    obstacles: &t.data.obstacles[p],
                    obstacle_points: &points[i],
                    skip: false,
                })
                .collect();
            let run = rollout.run(gpu, &batch, &mut |_| {})?;
            for (i, o) in run.outcomes.iter().enumerate() {
                // 2. The states visited before the first scene collision.
                if let Some(c) = o.first_scene_collision() {
                    stats.collided += 1;
                    for state in choose_states(&o.trajectory, c, opts.states_per_trajectory) {
                        queries.push(Query {
                            problem: chunk[i],
                            state,
                            goal: goals[i].clone(),
                        });
                    }
                }
            }
        }
        // 3. The expert's demonstrations from them join the training set.
        progress(&format!("round {round}: {} expert queries", queries.len()));
        let (demos, relabel_stats) = relabel(
            robot,
            &t.data.obstacles,
            &queries,
            buffer,
            &opts.expert,
            opts.seed ^ ((round as u64) << 32),
        );
        stats.relabel = relabel_stats;
        if !demos.is_empty() {
            let mut new = ExpertSet::default();
            for (p, traj) in demos {
                new.trajectories.push(traj);
                new.obstacles.push(t.data.obstacles[p].clone());
                new.env.push(t.data.env[p]);
            }
            t.data.extend(new);
            t.sampler = StateSampler::new(&t.data, opts.seed.wrapping_add(round as u64))?;
        }
        stats.trajectories = t.data.len();
        // 4. Fine-tune on the aggregate.
        let mut total = 0.0;
        for s in 0..opts.steps_per_round {
            progress(&format!(
                "round {round}: step {}/{}",
                s + 1,
                opts.steps_per_round
            ));
            total += t.step(gpu)?.total;
        }
        stats.mean_loss = total / opts.steps_per_round.max(1) as f64;
        let r = &stats.relabel;
        writeln!(
            log,
            "{round},{},{},{},{},{},{},{},{},{:e},{:.3}",
            stats.rollouts,
            stats.collided,
            r.queries,
            r.demonstrations,
            r.invalid_state,
            r.no_plan,
            r.rejected_trajectory,
            stats.trajectories,
            stats.mean_loss,
            began.elapsed().as_secs_f64()
        )
        .map_err(|e| Error::io(&log_path, e))?;
        log.flush().map_err(|e| Error::io(&log_path, e))?;
        checkpoint(gpu, &t, dir)?;
        t.data.write(&dir.join("data.hdf5"))?;
        rounds.push(stats);
    }
    validate(&t, &mut validations)?;
    if opts.rounds == 0 {
        checkpoint(gpu, &t, dir)?;
        t.data.write(&dir.join("data.hdf5"))?;
    }
    Ok(DaggerSummary {
        rounds,
        steps: t.optimizer.steps,
        seconds: began.elapsed().as_secs_f64(),
        weights: dir.join(WEIGHTS),
        data: dir.join("data.hdf5"),
        validations,
    })
}
