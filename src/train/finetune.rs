//! The settings of the fine-tuning runs, `avoid rope` and `avoid dagger`:
//! their flags (clap), their defaults (rope.yaml's and the released
//! DAgger's) and the options each run takes. The CLI parses them from its
//! command line and the Python package from keyword arguments turned into
//! the same flags (`parse`), so both get one set of defaults and the same
//! refusals of bad values.

use std::path::PathBuf;

use clap::Parser;

use crate::error::{Error, Result};
use crate::rollout::correct::{CorrectOptions, Optimizer};
use crate::train::dagger::DaggerOptions;
use crate::train::rope::RopeOptions;
use crate::train::run::ValidationOptions;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum CorrectionOptimizer {
    Released,
    Adam,
}

/// The fine-tuning schedule `avoid rope` and `avoid dagger` share.
#[derive(clap::Args)]
pub struct FineTuneArgs {
    /// Warm-up over updates from --lr-min to --lr-max (rope.yaml: 1e-5, 7e-5, 5000).
    #[arg(long, default_value_t = 1e-5, value_parser = crate::args::non_negative)]
    pub lr_min: f64,
    #[arg(long, default_value_t = 7e-5, value_parser = crate::args::non_negative)]
    pub lr_max: f64,
    #[arg(long, default_value_t = 5000)]
    pub warmup: u64,
    #[arg(long, default_value_t = 0.1, value_parser = crate::args::probability)]
    pub dropout: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl FineTuneArgs {
    /// rope.yaml's AdamW with this warm-up.
    pub fn adamw(&self) -> crate::train::adamw::AdamWOptions {
        crate::train::adamw::AdamWOptions {
            min_lr: self.lr_min,
            max_lr: self.lr_max,
            warmup_steps: self.warmup,
            ..crate::train::rope::RopeOptions::rope_adamw()
        }
    }
}

#[derive(clap::Args)]
pub struct RopeArgs {
    /// The pretrained weights (either model; `avoid train` output or converted official ones).
    #[arg(long)]
    pub init: PathBuf,
    /// Expert trajectories (the pretraining data, official layout).
    #[arg(long)]
    pub data: PathBuf,
    /// Run directory: weights.safetensors, optimizer.safetensors, rope.csv, val.csv, rope.json.
    #[arg(long, default_value = "rope-out")]
    pub out: PathBuf,
    /// Total updates (optimiser steps).
    #[arg(long, default_value_t = 1000, value_parser = crate::args::count_u64)]
    pub updates: u64,
    /// Stop after this many iterations even if fewer updates were possible.
    #[arg(long, default_value_t = 100_000, value_parser = crate::args::count_u64)]
    pub max_iterations: u64,
    /// b: states rolled out per iteration, examples per update (rope.yaml: 10; paper: 50).
    #[arg(long, default_value_t = 10, value_parser = crate::args::count)]
    pub batch: usize,
    /// r: the share of corrected examples in each update (Appendix J).
    #[arg(long, default_value_t = 0.2, value_parser = crate::args::share)]
    pub ratio: f64,
    /// Rollout length before a state counts as not colliding.
    #[arg(long, default_value_t = 50, value_parser = crate::args::count)]
    pub rollout_steps: usize,
    /// The correction's clearance margin (m).
    #[arg(long, default_value_t = 0.001, value_parser = crate::args::non_negative_f32)]
    pub margin: f32,
    /// released: a fresh Adam per correction iteration; adam: persistent Adam.
    #[arg(long, default_value = "released")]
    pub correction_optimizer: CorrectionOptimizer,
    #[command(flatten)]
    pub tune: FineTuneArgs,
    #[arg(long, default_value_t = 100, value_parser = crate::args::count_u64)]
    pub checkpoint_every: u64,
    /// Validation problems: rolled out before, every --val-every updates and after.
    #[arg(long)]
    pub val_problems: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub val_every: u64,
    #[arg(long, default_value_t = 64, value_parser = crate::args::count)]
    pub val_count: usize,
    #[arg(long, default_value_t = 16, value_parser = crate::args::count)]
    pub val_batch: usize,
    #[arg(long)]
    pub resume: bool,
}

#[derive(clap::Args)]
pub struct DaggerArgs {
    /// The pretrained weights.
    #[arg(long)]
    pub init: PathBuf,
    /// Expert trajectories (the pretraining data, official layout).
    #[arg(long)]
    pub data: PathBuf,
    /// Run directory: weights.safetensors, optimizer.safetensors, data.hdf5 (the aggregate), dagger.csv.
    #[arg(long, default_value = "dagger-out")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 3, value_parser = crate::args::count)]
    pub rounds: usize,
    /// Training problems rolled out per round.
    #[arg(long, default_value_t = 64, value_parser = crate::args::count)]
    pub problems_per_round: usize,
    /// Expert queries per colliding rollout (states before the collision, evenly spaced).
    #[arg(long, default_value_t = 5, value_parser = crate::args::count)]
    pub states_per_trajectory: usize,
    /// Fine-tuning steps on the aggregate per round.
    #[arg(long, default_value_t = 100, value_parser = crate::args::count_u64)]
    pub steps_per_round: u64,
    #[arg(long, default_value_t = 10, value_parser = crate::args::count)]
    pub batch: usize,
    #[arg(long, default_value_t = 16, value_parser = crate::args::count)]
    pub rollout_batch: usize,
    /// Plan with the 2 cm buffer; drop states invalid under it or unsolvable.
    #[arg(long)]
    pub conservative: bool,
    #[arg(long, default_value = "rrt-connect")]
    pub planner: crate::plan::expert::Planner,
    #[command(flatten)]
    pub tune: FineTuneArgs,
    /// Validation problems: rolled out before the first round and after the last.
    #[arg(long)]
    pub val_problems: Option<PathBuf>,
    #[arg(long, default_value_t = 64, value_parser = crate::args::count)]
    pub val_count: usize,
    #[arg(long, default_value_t = 16, value_parser = crate::args::count)]
    pub val_batch: usize,
}

impl CorrectionOptimizer {
    /// released: a fresh Adam per correction iteration (lr 1e-3); adam: Adam with persistent state.
    pub fn optimizer(self) -> Optimizer {
        match self {
            CorrectionOptimizer::Released => Optimizer::FreshAdam { lr: 1e-3 },
            CorrectionOptimizer::Adam => Optimizer::Adam {
                lr: 1e-3,
                weight_decay: 0.0,
            },
        }
    }
}

impl RopeArgs {
    pub fn options(self) -> RopeOptions {
        RopeOptions {
            data: self.data,
            out: self.out,
            init: self.init,
            updates: self.updates,
            max_iterations: self.max_iterations,
            batch: self.batch,
            ratio: self.ratio,
            rollout_steps: self.rollout_steps,
            correct: CorrectOptions {
                margin: self.margin,
                optimizer: self.correction_optimizer.optimizer(),
                ..CorrectOptions::default()
            },
            adamw: self.tune.adamw(),
            dropout: self.tune.dropout,
            seed: self.tune.seed,
            checkpoint_every: self.checkpoint_every,
            validation: self.val_problems.map(|problems| ValidationOptions {
                problems,
                every: self.val_every,
                count: self.val_count,
                batch: self.val_batch,
            }),
            resume: self.resume,
        }
    }
}

impl DaggerArgs {
    pub fn options(self) -> DaggerOptions {
        DaggerOptions {
            data: self.data,
            out: self.out,
            init: self.init,
            rounds: self.rounds,
            problems_per_round: self.problems_per_round,
            states_per_trajectory: self.states_per_trajectory,
            steps_per_round: self.steps_per_round,
            batch: self.batch,
            rollout_batch: self.rollout_batch,
            conservative: self.conservative,
            expert: crate::plan::expert::ExpertOptions {
                planner: self.planner,
                ..Default::default()
            },
            adamw: self.tune.adamw(),
            dropout: self.tune.dropout,
            seed: self.tune.seed,
            validation: self.val_problems.map(|problems| ValidationOptions {
                problems,
                every: 0,
                count: self.val_count,
                batch: self.val_batch,
            }),
        }
    }
}

/// A command line of one `clap::Args` struct alone.
#[derive(Parser)]
#[command(no_binary_name = true)]
struct Flags<T: clap::Args> {
    #[command(flatten)]
    args: T,
}

/// `T` from flags as the CLI spells them (`["--init", "w.safetensors",
/// "--updates", "10"]`), with the CLI's defaults and value checks; a bad or
/// unknown flag is an error naming it (`command` says whose flags they are).
pub fn parse<T: clap::Args>(command: &str, flags: &[String]) -> Result<T> {
    Flags::<T>::try_parse_from(flags)
        .map(|f| f.args)
        .map_err(|e| {
            Error::invalid(
                format!("{command} settings"),
                e.to_string().trim().to_string(),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse_with_the_cli_defaults_and_refusals() {
        let flags = |f: &[&str]| f.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let rope: RopeArgs = parse(
            "rope",
            &flags(&["--init", "w", "--data", "d", "--updates", "7"]),
        )
        .unwrap();
        assert_eq!(
            (rope.updates, rope.batch, rope.out.clone()),
            (7, 10, PathBuf::from("rope-out"))
        );
        let o = rope.options();
        assert_eq!((o.adamw.max_lr, o.ratio), (7e-5, 0.2));
        let err = parse::<RopeArgs>(
            "rope",
            &flags(&["--init", "w", "--data", "d", "--updates", "0"]),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("--updates"), "{err}");
        let err = parse::<DaggerArgs>("dagger", &flags(&["--init", "w"]))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("--data"), "{err}");
        let d: DaggerArgs = parse(
            "dagger",
            &flags(&["--init", "w", "--data", "d", "--conservative"]),
        )
        .unwrap();
        assert!(d.options().conservative);
    }
}
