//! `avoid train`'s settings: command-line flags, an optional TOML file
//! (`--config train.toml`, the same keys with underscores), and the paper's
//! defaults, in that order of precedence. The resolved settings are written
//! to the run directory as `train.toml`, so `avoid train --config
//! RUN/train.toml --resume` continues a run as it was started.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::config::MpiFormerConfig;
use crate::model::mpinets::MpiNetsConfig;
use crate::ops::dropout::DROPOUT;
use crate::train::adamw::{AdamWOptions, Decay, Restart};
use crate::train::batch::INPUT_NOISE_RAD;
use crate::train::loss::ClampGradient;

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    /// Total optimiser steps of the run (a resume continues up to it).
    pub steps: u64,
    pub batch: usize,
    /// The model for a fresh run without `init`.
    pub model: ModelChoice,
    /// Weights to start from (a fresh run only).
    pub init: Option<PathBuf>,
    pub seed: u64,
    pub adamw: AdamWOptions,
    /// The transformer's dropout rate.
    pub dropout: f64,
    /// The loss's gradient through the clamp of the predicted state.
    pub clamp_gradient: crate::train::loss::ClampGradient,
    /// σ of the normal noise on each input joint (rad).
    pub input_noise: f64,
    pub checkpoint_every: u64,
    pub validation: Option<ValidationOptions>,
    pub resume: bool,
    /// What the options were resolved from (written as `train.toml`).
    pub settings: TrainSettings,
}

/// Validation rollouts: before the first step of a fresh run, every `every`
/// steps, and at the end.
#[derive(Clone, Debug)]
pub struct ValidationOptions {
    pub problems: PathBuf,
    pub every: u64,
    pub count: usize,
    pub batch: usize,
}

/// Which model a fresh run initialises.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelChoice {
    MpiFormer(MpiFormerConfig),
    MpiNets(MpiNetsConfig),
}

/// Which network `avoid train` trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// MπFormer (AdamW 0.9/0.95, decay 1e-4, warm-up 1e-5 → 5e-5, batch 50).
    Mpiformer,
    /// MπNets (Adam 0.9/0.999, no decay, constant 1e-4, batch 10: jobconfig.yaml).
    Mpinets,
}

/// Every setting optional: what was not given falls back to the next source.
#[derive(Clone, Debug, Default, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSettings {
    /// Expert trajectories (`avoid gen` output or the released data).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The network of a fresh run [default: mpiformer].
    #[arg(long, value_enum)]
    pub model: Option<ModelKind>,
    /// Run directory: weights.safetensors, optimizer.safetensors, log.csv,
    /// log.jsonl, val.csv, train.toml [default: train-out].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Total optimiser steps; a resumed run continues up to it [default: 1000].
    #[arg(long, value_parser = crate::args::count_u64)]
    pub steps: Option<u64>,
    /// Samples per step [default: 50, the paper's; MπNets 10].
    #[arg(long, value_parser = crate::args::count)]
    pub batch: Option<usize>,
    /// The small model (MπFormer d 64, 2 layers; 512 obstacle points) instead of the paper's.
    #[arg(long)]
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub small: bool,
    /// MπFormer's width (d_model) of a fresh run [default: 512; --small 64].
    #[arg(long, value_parser = crate::args::count)]
    pub d_model: Option<usize>,
    /// MπFormer's transformer layers of a fresh run [default: 8; --small 2].
    #[arg(long, value_parser = crate::args::count)]
    pub layers: Option<usize>,
    /// MπFormer's attention heads of a fresh run [default: 8].
    #[arg(long, value_parser = crate::args::count)]
    pub heads: Option<usize>,
    /// MπFormer's feed-forward width of a fresh run [default: 4 × d_model].
    #[arg(long, value_parser = crate::args::count)]
    pub ff_width: Option<usize>,
    /// Robot points the model sees: every (2048 / n)-th of the robot's set [default: 2048].
    #[arg(long, value_parser = crate::args::count)]
    pub robot_points: Option<usize>,
    /// Obstacle points per sample [default: 4096; --small 512].
    #[arg(long, value_parser = crate::args::count)]
    pub obstacle_points: Option<usize>,
    /// Start from these weights instead of a random initialisation.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Seeds the initialisation, the sampler, the noise and the dropout [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Warm-up from lr-min to lr-max over warmup steps [defaults: 1e-5, 5e-5, 5000, as pretraining.yaml; MπNets 1e-4 constant].
    #[arg(long, value_parser = crate::args::non_negative)]
    pub lr_min: Option<f64>,
    #[arg(long, value_parser = crate::args::non_negative)]
    pub lr_max: Option<f64>,
    #[arg(long)]
    pub warmup: Option<u64>,
    /// A linear decay to lr-final over decay-steps steps from step
    /// decay-start (all three, or none: the rate then stays constant).
    #[arg(long)]
    pub decay_start: Option<u64>,
    #[arg(long, value_parser = crate::args::count_u64)]
    pub decay_steps: Option<u64>,
    #[arg(long, value_parser = crate::args::non_negative)]
    pub lr_final: Option<f64>,
    /// A warm restart: from step restart-start the rate is restart-lr,
    /// falling linearly to restart-final over restart-steps steps (all
    /// four, or none).
    #[arg(long)]
    pub restart_start: Option<u64>,
    #[arg(long, value_parser = crate::args::non_negative)]
    pub restart_lr: Option<f64>,
    #[arg(long, value_parser = crate::args::count_u64)]
    pub restart_steps: Option<u64>,
    #[arg(long, value_parser = crate::args::non_negative)]
    pub restart_final: Option<f64>,
    /// The transformer's dropout [default: 0.1].
    #[arg(long, value_parser = crate::args::probability)]
    pub dropout: Option<f64>,
    /// The loss's gradient through the clamp of the predicted state:
    /// zero (released: none past a joint limit) or straight-through [default: zero].
    #[arg(long, value_enum)]
    pub clamp_gradient: Option<ClampGradient>,
    /// σ of the normal noise added to each input joint, in radians [default: 0.015, as released].
    #[arg(long, value_parser = crate::args::non_negative)]
    pub input_noise: Option<f64>,
    /// Steps between checkpoints [default: 100].
    #[arg(long, value_parser = crate::args::count_u64)]
    pub checkpoint_every: Option<u64>,
    /// Validation problems (problems.json or official HDF5): rolled out
    /// before the first step, every val-every steps and at the end.
    #[arg(long)]
    pub val_problems: Option<PathBuf>,
    /// Steps between validations [default: 1000].
    #[arg(long)]
    pub val_every: Option<u64>,
    /// At most this many validation problems [default: 64].
    #[arg(long, value_parser = crate::args::count)]
    pub val_count: Option<usize>,
    /// Validation rollout batch [default: 16].
    #[arg(long, value_parser = crate::args::count)]
    pub val_batch: Option<usize>,
    /// Further warm restarts (`[[restarts]]` tables of start, lr, steps,
    /// final_lr in a --config file), after the one the flags above give:
    /// a run resumed more than once keeps the rate of every step it took.
    #[arg(skip)]
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<Restart>,
    /// A recipe's data steps: the commands (run from the repository root)
    /// that make `data` and `val_problems`. `avoid train` runs none of them;
    /// it names them when the data are missing.
    #[arg(skip)]
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub prepare: Vec<String>,
    /// A recipe's later stages (DAgger, ROPE), as commands run from the
    /// repository root after this training; printed when it ends.
    #[arg(skip)]
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub then: Vec<String>,
}

macro_rules! or_fields {
    ($a:expr, $b:expr; $($f:ident),*) => {
        TrainSettings {
            $($f: $a.$f.or($b.$f),)*
            small: $a.small || $b.small,
            restarts: if $a.restarts.is_empty() { $b.restarts } else { $a.restarts },
            prepare: if $a.prepare.is_empty() { $b.prepare } else { $a.prepare },
            then: if $a.then.is_empty() { $b.then } else { $a.then },
        }
    };
}

/// The optimiser each model was trained with.
fn optimiser(kind: ModelKind) -> AdamWOptions {
    match kind {
        ModelKind::Mpiformer => AdamWOptions::default(),
        ModelKind::Mpinets => AdamWOptions {
            min_lr: 1e-4,
            max_lr: 1e-4,
            warmup_steps: 0,
            beta2: 0.999,
            weight_decay: 0.0,
            ..AdamWOptions::default()
        },
    }
}

impl TrainSettings {
    /// A TOML file's settings; relative paths in it are taken from the
    /// file's directory.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut s: TrainSettings = toml::from_str(&text).map_err(|e| Error::Format {
            what: path.display().to_string(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        for p in [&mut s.data, &mut s.out, &mut s.init, &mut s.val_problems]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        Ok(s)
    }

    /// These settings, falling back to `other`'s where not given.
    pub fn or(self, other: TrainSettings) -> TrainSettings {
        or_fields!(self, other; model, data, out, steps, batch, d_model, layers, heads, ff_width,
            robot_points, obstacle_points, init, seed, lr_min, lr_max, warmup, decay_start, decay_steps, lr_final,
            restart_start, restart_lr, restart_steps, restart_final,
            dropout, clamp_gradient, input_noise, checkpoint_every, val_problems, val_every, val_count, val_batch)
    }

    /// Everything filled in with the paper's defaults (the released
    /// MπNets training's for MπNets).
    pub fn with_defaults(self) -> TrainSettings {
        let kind = self.model.unwrap_or(ModelKind::Mpiformer);
        let a = optimiser(kind);
        self.or(TrainSettings {
            model: Some(kind),
            out: Some("train-out".into()),
            steps: Some(1000),
            batch: Some(if kind == ModelKind::Mpinets { 10 } else { 50 }),
            seed: Some(0),
            lr_min: Some(a.min_lr),
            lr_max: Some(a.max_lr),
            warmup: Some(a.warmup_steps),
            dropout: Some(DROPOUT),
            clamp_gradient: Some(ClampGradient::Zero),
            input_noise: Some(INPUT_NOISE_RAD),
            checkpoint_every: Some(100),
            val_every: Some(1000),
            val_count: Some(64),
            val_batch: Some(16),
            ..TrainSettings::default()
        })
    }

    /// The run's options (`resume` from the command line).
    pub fn resolve(self, resume: bool) -> Result<TrainOptions> {
        let s = self.with_defaults();
        let data = s.data.clone().ok_or_else(|| {
            Error::invalid(
                "--data",
                "no expert data given (flag or `data` in --config)",
            )
        })?;
        for (what, path) in [
            ("data", Some(&data)),
            ("val_problems", s.val_problems.as_ref()),
        ] {
            if let Some(path) = path.filter(|p| !p.exists() && !s.prepare.is_empty()) {
                return Err(Error::invalid(
                    what,
                    format!(
                        "{} does not exist; the recipe makes it with (from the repository root):\n  {}",
                        path.display(),
                        s.prepare.join("\n  ")
                    ),
                ));
            }
        }
        s.check_ranges()?;
        let dropout = s.dropout.expect("defaulted");
        if !(0.0..1.0).contains(&dropout) {
            return Err(Error::invalid(
                "dropout",
                format!("{dropout} is not in [0, 1)"),
            ));
        }
        let validation = s.val_problems.clone().map(|problems| ValidationOptions {
            problems,
            every: s.val_every.expect("defaulted"),
            count: s.val_count.expect("defaulted"),
            batch: s.val_batch.expect("defaulted"),
        });
        Ok(TrainOptions {
            data,
            out: s.out.clone().expect("defaulted"),
            steps: s.steps.expect("defaulted"),
            batch: s.batch.expect("defaulted"),
            model: s.model_choice()?,
            init: s.init.clone(),
            seed: s.seed.expect("defaulted"),
            adamw: AdamWOptions {
                min_lr: s.lr_min.expect("defaulted"),
                max_lr: s.lr_max.expect("defaulted"),
                warmup_steps: s.warmup.expect("defaulted"),
                decay: s.decay()?,
                restarts: s.restarts()?,
                ..optimiser(s.model.expect("defaulted"))
            },
            dropout,
            clamp_gradient: s.clamp_gradient.expect("defaulted"),
            input_noise: s.input_noise.expect("defaulted"),
            checkpoint_every: s.checkpoint_every.expect("defaulted"),
            validation,
            resume,
            settings: s,
        })
    }

    /// What the flags' parsers check, for settings from a file too: counts
    /// of at least 1, rates finite and not negative.
    fn check_ranges(&self) -> Result<()> {
        let counts = [
            ("steps", self.steps.map(|n| n as usize)),
            ("batch", self.batch),
            ("d_model", self.d_model),
            ("layers", self.layers),
            ("heads", self.heads),
            ("ff_width", self.ff_width),
            ("robot_points", self.robot_points),
            ("obstacle_points", self.obstacle_points),
            (
                "checkpoint_every",
                self.checkpoint_every.map(|n| n as usize),
            ),
            ("val_count", self.val_count),
            ("val_batch", self.val_batch),
        ];
        if let Some((what, _)) = counts.iter().find(|(_, v)| *v == Some(0)) {
            return Err(Error::invalid(*what, "must be at least 1, not 0"));
        }
        let rates = [
            ("lr_min", self.lr_min),
            ("lr_max", self.lr_max),
            ("lr_final", self.lr_final),
            ("restart_lr", self.restart_lr),
            ("restart_final", self.restart_final),
        ];
        for (what, rate) in rates {
            if let Some(r) = rate.filter(|r| !(r.is_finite() && *r >= 0.0)) {
                return Err(Error::invalid(what, format!("{r} is not a rate ≥ 0")));
            }
        }
        if let Some(n) = self.input_noise.filter(|n| !(n.is_finite() && *n >= 0.0)) {
            return Err(Error::invalid(
                "input_noise",
                format!("{n} is not a standard deviation ≥ 0 (radians)"),
            ));
        }
        Ok(())
    }

    /// The decay phase: all of decay_start, decay_steps and lr_final, or none.
    fn decay(&self) -> Result<Option<Decay>> {
        match (self.decay_start, self.decay_steps, self.lr_final) {
            (None, None, None) => Ok(None),
            (Some(start), Some(steps), Some(final_lr)) if steps > 0 && final_lr >= 0.0 => {
                Ok(Some(Decay {
                    start,
                    steps,
                    final_lr,
                }))
            }
            (Some(_), Some(_), Some(_)) => Err(Error::invalid(
                "decay_steps / lr_final",
                "decay_steps must be at least 1 and lr_final not negative",
            )),
            _ => Err(Error::invalid(
                "decay_start / decay_steps / lr_final",
                "a decay needs all three",
            )),
        }
    }

    /// The warm restarts: restart_start, restart_lr, restart_steps and
    /// restart_final (all four, or none), then the `restarts` tables, each
    /// with at least one step, rates not negative and starts increasing.
    fn restarts(&self) -> Result<Vec<Restart>> {
        let mut all = match (
            self.restart_start,
            self.restart_lr,
            self.restart_steps,
            self.restart_final,
        ) {
            (None, None, None, None) => Vec::new(),
            (Some(start), Some(lr), Some(steps), Some(final_lr)) => vec![Restart {
                start,
                lr,
                steps,
                final_lr,
            }],
            _ => {
                return Err(Error::invalid(
                    "restart_start / restart_lr / restart_steps / restart_final",
                    "a restart needs all four",
                ))
            }
        };
        all.extend(self.restarts.iter().copied());
        let rate = |r: f64| r.is_finite() && r >= 0.0;
        for (i, r) in all.iter().enumerate() {
            if r.steps == 0 || !rate(r.lr) || !rate(r.final_lr) {
                return Err(Error::invalid(
                    "restart_steps / restart_lr / restart_final",
                    format!(
                        "restart {} (from step {}): steps must be at least 1 and the rates finite and not negative",
                        i + 1,
                        r.start
                    ),
                ));
            }
            if i > 0 && r.start <= all[i - 1].start {
                return Err(Error::invalid(
                    "restarts",
                    format!(
                        "restart {} starts at step {}, not after the one before it (step {})",
                        i + 1,
                        r.start,
                        all[i - 1].start
                    ),
                ));
            }
        }
        Ok(all)
    }

    /// The network of a fresh run: the paper's or the small one, with the
    /// shape settings given applied over it.
    fn model_choice(&self) -> Result<ModelChoice> {
        let kind = self.model.expect("defaulted");
        if kind == ModelKind::Mpinets {
            if let Some(flag) = [
                ("d_model", self.d_model),
                ("layers", self.layers),
                ("heads", self.heads),
                ("ff_width", self.ff_width),
            ]
            .iter()
            .find_map(|(name, v)| v.map(|_| *name))
            {
                return Err(Error::invalid(
                    flag,
                    "is a MπFormer setting; MπNets takes only robot_points and obstacle_points",
                ));
            }
            let mut c = if self.small {
                MpiNetsConfig::small_on_robot()
            } else {
                MpiNetsConfig::default()
            };
            c.robot_points = self.robot_points.unwrap_or(c.robot_points);
            c.obstacle_points = self.obstacle_points.unwrap_or(c.obstacle_points);
            c.validate()?;
            return Ok(ModelChoice::MpiNets(c));
        }
        let mut c = if self.small {
            MpiFormerConfig::small_on_robot()
        } else {
            MpiFormerConfig::default()
        };
        if let Some(d) = self.d_model {
            c.d_model = d;
            c.ff_width = 4 * d;
        }
        c.n_layers = self.layers.unwrap_or(c.n_layers);
        c.n_heads = self.heads.unwrap_or(c.n_heads);
        c.ff_width = self.ff_width.unwrap_or(c.ff_width);
        c.robot_points = self.robot_points.unwrap_or(c.robot_points);
        c.obstacle_points = self.obstacle_points.unwrap_or(c.obstacle_points);
        c.validate()?;
        Ok(ModelChoice::MpiFormer(c))
    }

    /// The settings as TOML, paths made absolute (the file is read again
    /// from the run directory, not from where the run was started).
    pub fn to_toml(&self) -> String {
        let mut s = self.clone();
        for p in [&mut s.data, &mut s.out, &mut s.init, &mut s.val_problems]
            .into_iter()
            .flatten()
        {
            if let Ok(abs) = std::path::absolute(&*p) {
                *p = abs;
            }
        }
        toml::to_string_pretty(&s).expect("settings serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(toml: &str) -> TrainSettings {
        let mut s: TrainSettings = toml::from_str(toml).unwrap();
        s.data = Some("data.hdf5".into());
        s
    }

    #[test]
    fn shape_settings_apply_over_the_base_model() {
        let opts = settings(
            "small = true\nd_model = 32\nlayers = 3\nrobot_points = 512\nobstacle_points = 256",
        )
        .resolve(false)
        .unwrap();
        let ModelChoice::MpiFormer(c) = opts.model else {
            panic!("MπFormer expected");
        };
        let base = MpiFormerConfig::small_on_robot();
        assert_eq!(
            (
                c.d_model,
                c.ff_width,
                c.n_layers,
                c.n_heads,
                c.robot_points,
                c.obstacle_points
            ),
            (32, 128, 3, base.n_heads, 512, 256)
        );
        // An explicit FF width wins over 4 × d_model.
        let opts = settings("d_model = 128\nff_width = 256")
            .resolve(false)
            .unwrap();
        let ModelChoice::MpiFormer(c) = opts.model else {
            panic!("MπFormer expected");
        };
        assert_eq!((c.d_model, c.ff_width, c.n_layers), (128, 256, 8));
    }

    #[test]
    fn missing_recipe_data_name_the_commands_that_make_them() {
        let mut s = settings("prepare = [\"avoid gen --out x\"]");
        s.data = Some("/nonexistent/data.hdf5".into());
        let err = s.resolve(false).unwrap_err().to_string();
        assert!(
            err.contains("/nonexistent/data.hdf5") && err.contains("avoid gen --out x"),
            "{err}"
        );
        // Without a recipe the missing file is left to the reader's own error.
        let mut s = settings("");
        s.data = Some("/nonexistent/data.hdf5".into());
        assert!(s.resolve(false).is_ok());
    }

    #[test]
    fn bad_shapes_are_named() {
        let err = settings("d_model = 60\nheads = 8")
            .resolve(false)
            .unwrap_err();
        assert!(err.to_string().contains("divisible"), "{err}");
        let err = settings("model = \"mpinets\"\nlayers = 2")
            .resolve(false)
            .unwrap_err();
        assert!(err.to_string().contains("layers"), "{err}");
        let opts = settings("model = \"mpinets\"\nsmall = true\nobstacle_points = 256")
            .resolve(false)
            .unwrap();
        let ModelChoice::MpiNets(c) = opts.model else {
            panic!("MπNets expected");
        };
        assert_eq!(c.obstacle_points, 256);
    }

    #[test]
    fn a_decay_takes_all_three_settings_and_falls_linearly() {
        let opts = settings(
            "lr_min = 1e-4\nlr_max = 1e-3\nwarmup = 10\ndecay_start = 100\ndecay_steps = 50\nlr_final = 5e-5",
        )
        .resolve(false)
        .unwrap();
        let a = opts.adamw;
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        assert!(close(a.learning_rate(5), 5.5e-4), "warm-up");
        assert!(close(a.learning_rate(99), 1e-3), "stable");
        assert!(close(a.learning_rate(125), 5.25e-4), "half way down");
        assert!(close(a.learning_rate(150), 5e-5) && close(a.learning_rate(10_000), 5e-5));
        assert!(settings("").resolve(false).unwrap().adamw.decay.is_none());
        let err = settings("decay_start = 100\nlr_final = 1e-5")
            .resolve(false)
            .unwrap_err();
        assert!(err.to_string().contains("all three"), "{err}");
        let err = settings("decay_start = 1\ndecay_steps = 0\nlr_final = 1e-5")
            .resolve(false)
            .unwrap_err();
        assert!(err.to_string().contains("decay_steps"), "{err}");
    }

    #[test]
    fn counts_of_zero_and_negative_rates_in_a_file_are_refused() {
        for (text, what) in [
            ("steps = 0", "steps"),
            ("batch = 0", "batch"),
            ("val_batch = 0", "val_batch"),
            ("lr_max = -1e-3", "lr_max"),
            ("input_noise = -0.01", "input_noise"),
        ] {
            let err = settings(text).resolve(false).unwrap_err();
            assert!(err.to_string().contains(what), "{text}: {err}");
        }
    }

    #[test]
    fn the_input_noise_is_the_released_one_unless_a_recipe_sets_it() {
        let released = settings("").resolve(false).unwrap().input_noise;
        assert_eq!(released, crate::train::batch::INPUT_NOISE_RAD);
        let off = settings("input_noise = 0.0").resolve(false).unwrap();
        assert_eq!(off.input_noise, 0.0);
    }

    #[test]
    fn a_restart_takes_all_four_settings_and_overrides_the_schedule_from_its_step() {
        let opts = settings(
            "lr_min = 1e-4\nlr_max = 1e-3\nwarmup = 10\ndecay_start = 100\ndecay_steps = 50\nlr_final = 5e-5\n\
             restart_start = 200\nrestart_lr = 3e-4\nrestart_steps = 100\nrestart_final = 1e-5",
        )
        .resolve(false)
        .unwrap();
        let a = opts.adamw;
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        assert!(close(a.learning_rate(199), 5e-5), "the decay's end");
        assert!(close(a.learning_rate(200), 3e-4), "the restart");
        assert!(close(a.learning_rate(250), 1.55e-4), "half way down");
        assert!(close(a.learning_rate(300), 1e-5) && close(a.learning_rate(10_000), 1e-5));
        let err = settings("restart_start = 100\nrestart_lr = 1e-4")
            .resolve(false)
            .unwrap_err();
        assert!(err.to_string().contains("all four"), "{err}");
        let err =
            settings("restart_start = 1\nrestart_lr = 1e-4\nrestart_steps = 0\nrestart_final = 0")
                .resolve(false)
                .unwrap_err();
        assert!(err.to_string().contains("restart_steps"), "{err}");
    }

    #[test]
    fn the_default_recipe_parses_and_its_rate_never_jumps_within_a_restart() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut s = TrainSettings::load(&root.join("assets/weights/default.toml")).unwrap();
        // The recipe's data are made by its `prepare` commands; any file will do here.
        s.data = Some(root.join("Cargo.toml"));
        s.val_problems = None;
        let opts = s.resolve(false).unwrap();
        let a = &opts.adamw;
        assert_eq!(a.restarts.len(), 3);
        let close = |x: f64, y: f64| (x - y).abs() < 1e-9;
        assert!(close(a.learning_rate(3001), 3e-4) && close(a.learning_rate(5000), 3e-4));
        // The third restart takes over from the second at the rate it had.
        let second = |done: u64| 3e-4 + (1e-5 - 3e-4) * (done - 5000) as f64 / 3000.0;
        assert!((a.learning_rate(5408) - second(5408)).abs() < 1e-8);
        assert!(
            close(a.learning_rate(opts.steps), 1e-5),
            "annealed at the last step"
        );
    }

    #[test]
    fn every_recipe_shipped_beside_the_weights_parses() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/weights");
        let mut recipes: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        recipes.sort();
        assert!(recipes.len() >= 3, "{recipes:?}");
        for path in recipes {
            let mut s = TrainSettings::load(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
            // Their data are made by the `prepare` commands; any file will do here.
            s.data = Some(dir.join("README.md"));
            s.val_problems = None;
            s.resolve(false).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        }
    }

    #[test]
    fn later_restarts_follow_the_first_and_must_start_after_it() {
        let restart =
            "restart_start = 200\nrestart_lr = 3e-4\nrestart_steps = 100\nrestart_final = 1e-5\n";
        let opts = settings(&format!(
            "{restart}[[restarts]]\nstart = 400\nlr = 2e-4\nsteps = 200\nfinal_lr = 0.0"
        ))
        .resolve(false)
        .unwrap();
        let a = &opts.adamw;
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        assert!(close(a.learning_rate(399), 1e-5), "the first restart's end");
        assert!(close(a.learning_rate(400), 2e-4), "the second restart");
        assert!(
            close(a.learning_rate(500), 1e-4),
            "half way down the second"
        );
        assert!(close(a.learning_rate(700), 0.0));
        // The resolved settings keep the table, so a resumed run reads it back.
        let again: TrainSettings = toml::from_str(&opts.settings.to_toml()).unwrap();
        assert_eq!(again.restarts, opts.settings.restarts);
        for (text, what) in [
            (
                "[[restarts]]\nstart = 150\nlr = 1e-4\nsteps = 10\nfinal_lr = 0.0",
                "not after",
            ),
            (
                "[[restarts]]\nstart = 400\nlr = 1e-4\nsteps = 0\nfinal_lr = 0.0",
                "restart 2",
            ),
            (
                "[[restarts]]\nstart = 400\nlr = -1.0\nsteps = 10\nfinal_lr = 0.0",
                "rates",
            ),
        ] {
            let err = settings(&format!("{restart}{text}"))
                .resolve(false)
                .unwrap_err();
            assert!(err.to_string().contains(what), "{text}: {err}");
        }
    }
}
