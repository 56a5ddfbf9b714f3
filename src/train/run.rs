//! `avoid train`: pretraining on an expert file (official layout, ours or
//! the released data) with the GPU step of `train::step`, a CSV log, and
//! checkpoints a run resumes from.
//!
//! The run directory holds `weights.safetensors` (the model, loadable by
//! `avoid eval` / `avoid infer`), `optimizer.safetensors` (AdamW's moments
//! and step count), `train.toml` (the resolved settings), `train.json`
//! (what the run is), `log.csv` and `log.jsonl` (one row per step) and, with
//! validation problems, `val.csv` (one row per validation rollout; its JSON
//! lines go to `log.jsonl` too). Checkpoints are written whole or not at
//! all. A resumed run drops the rows logged after its last checkpoint (a
//! killed run's) and continues the weights, the moments, the schedule, the
//! step count, the state sampler and the noise RNG, so it draws the batches
//! an uninterrupted run would (the GPU's scatter adds may still differ in
//! their last bits); its `seconds` go on from the last kept row's. A stop
//! request (Ctrl-C in `avoid train`) finishes the current step and writes a
//! checkpoint.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::eval::Summary;
use crate::fsutil::write_atomic;
use crate::gpu::Gpu;
use crate::model::any::{ModelWeights, NetWeights};
use crate::model::mpinets::MpiNetsWeights;
use crate::model::weights::MpiFormerWeights;
use crate::robot::Robot;
use crate::train::loss::LossTerms;
use crate::train::step::{Trainer, TrainerOptions};
use crate::train::validate::Validation;

/// The resolved options live beside the settings they come from.
pub use crate::train::config::{ModelChoice, TrainOptions, ValidationOptions};

/// One validation's place in the run and its metrics.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ValidationRow {
    pub step: u64,
    pub summary: Summary,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainSummary {
    pub steps: u64,
    pub resumed_at: Option<u64>,
    /// Steps this invocation ran: 0 when a resumed run was already at `steps`.
    pub steps_run: u64,
    pub last: LossTerms,
    pub seconds: f64,
    pub samples_per_s: f64,
    pub weights: PathBuf,
    /// Stopped on request before `steps` (a checkpoint was written).
    pub interrupted: bool,
    /// The validations this invocation ran, in order.
    pub validations: Vec<ValidationRow>,
}

pub(crate) const WEIGHTS: &str = "weights.safetensors";
pub(crate) const OPTIMIZER: &str = "optimizer.safetensors";
const LOG: &str = "log.csv";
const JSON_LOG: &str = "log.jsonl";
const VAL_LOG: &str = "val.csv";

/// Opens `path` for appending, writing `header` first if it is new.
pub(crate) fn append_log(path: &Path, header: Option<&str>) -> Result<std::fs::File> {
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    if let (true, Some(h)) = (new, header) {
        writeln!(f, "{h}").map_err(|e| Error::io(path, e))?;
    }
    Ok(f)
}

/// Drops what a run killed between checkpoints logged after its last one
/// (`step`), torn last lines included, so that the resumed run's logs hold
/// each step once. Returns the training seconds the kept rows had logged,
/// so that `seconds` keeps counting across resumes.
fn drop_rows_after(dir: &Path, step: u64) -> Result<f64> {
    let csv_step = |line: &str, fields: usize| -> Option<u64> {
        let row: Vec<&str> = line.split(',').collect();
        (row.len() == fields).then(|| row[0].parse().ok()).flatten()
    };
    let json_step = |line: &str| -> Option<u64> {
        serde_json::from_str::<serde_json::Value>(line).ok()?["step"].as_u64()
    };
    let mut seconds = 0.0;
    for name in [LOG, VAL_LOG, JSON_LOG] {
        let path = dir.join(name);
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let mut lines = text.lines();
        let header = if name == JSON_LOG { None } else { lines.next() };
        let fields = header.map_or(0, |h| h.split(',').count());
        let kept: Vec<&str> = lines
            .filter(|l| {
                let at = if name == JSON_LOG {
                    json_step(l)
                } else {
                    csv_step(l, fields)
                };
                at.is_some_and(|at| at <= step)
            })
            .collect();
        if name == LOG {
            seconds = kept
                .last()
                .and_then(|l| l.rsplit(',').next()?.parse().ok())
                .unwrap_or(0.0);
        }
        let mut out: String = header
            .into_iter()
            .chain(kept)
            .collect::<Vec<_>>()
            .join("\n");
        if !out.is_empty() {
            out.push('\n');
        }
        if out != text {
            write_atomic(&path, out.as_bytes())?;
        }
    }
    Ok(seconds)
}

/// The run's logs: a CSV row and a JSON line per step, a CSV row per
/// validation (and its JSON line).
struct Logs {
    dir: PathBuf,
    csv: std::fs::File,
    json: std::fs::File,
    val: std::fs::File,
}

impl Logs {
    fn open(dir: &Path) -> Result<Self> {
        Ok(Logs {
            dir: dir.to_path_buf(),
            csv: append_log(
                &dir.join(LOG),
                Some("step,lr,point_match,collision,total,seconds"),
            )?,
            json: append_log(&dir.join(JSON_LOG), None)?,
            val: append_log(
                &dir.join(VAL_LOG),
                Some("step,problems,success_rate,reaching_success_rate,scene_collision_rate_of_reached,collision_rate,self_collision_rate,mean_position_error_cm,mean_orientation_error_deg"),
            )?,
        })
    }

    fn step(&mut self, step: u64, lr: f64, t: &LossTerms, seconds: f64) -> Result<()> {
        writeln!(
            self.csv,
            "{step},{lr:e},{:e},{:e},{:e},{seconds:.3}",
            t.point_match, t.collision, t.total
        )
        .map_err(|e| Error::io(self.dir.join(LOG), e))?;
        let line = serde_json::json!({
            "kind": "step", "step": step, "lr": lr, "point_match": t.point_match,
            "collision": t.collision, "total": t.total, "seconds": seconds,
        });
        writeln!(self.json, "{line}").map_err(|e| Error::io(self.dir.join(JSON_LOG), e))
    }

    fn validation(&mut self, row: &ValidationRow) -> Result<()> {
        let s = &row.summary;
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
        writeln!(
            self.val,
            "{},{},{:.3},{:.3},{},{:.3},{:.3},{:.4},{:.4}",
            row.step,
            s.problems,
            s.success_rate,
            s.reaching_success_rate,
            opt(s.scene_collision_rate_of_reached),
            s.collision_rate,
            s.self_collision_rate,
            s.mean_position_error_cm,
            s.mean_orientation_error_deg
        )
        .map_err(|e| Error::io(self.dir.join(VAL_LOG), e))?;
        let line = serde_json::json!({"kind": "validation", "step": row.step, "summary": s});
        writeln!(self.json, "{line}").map_err(|e| Error::io(self.dir.join(JSON_LOG), e))
    }

    fn flush(&mut self) -> Result<()> {
        for (f, name) in [
            (&mut self.csv, LOG),
            (&mut self.json, JSON_LOG),
            (&mut self.val, VAL_LOG),
        ] {
            f.flush().map_err(|e| Error::io(self.dir.join(name), e))?;
        }
        Ok(())
    }
}

fn format_err(path: &Path, message: String) -> Error {
    Error::Format {
        what: path.display().to_string(),
        message,
    }
}

/// Writes the weights and the optimiser state.
pub(crate) fn checkpoint(gpu: &Gpu, t: &Trainer, dir: &Path) -> Result<()> {
    let w = t.model.weights(gpu)?;
    write_atomic(&dir.join(WEIGHTS), &w.to_safetensors()?)?;
    let mut data = Vec::new();
    for (m, v) in t.optimizer.m.iter().zip(&t.optimizer.v) {
        data.push(gpu.read(m)?);
        data.push(gpu.read(v)?);
    }
    let names: Vec<String> = (0..data.len())
        .map(|i| format!("{}.{:04}", if i % 2 == 0 { "m" } else { "v" }, i / 2))
        .collect();
    let mut views: Vec<(String, safetensors::tensor::TensorView)> = names
        .iter()
        .zip(&data)
        .map(|(n, d)| {
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                vec![d.len()],
                bytemuck::cast_slice(d),
            )
            .expect("consistent view");
            (n.clone(), view)
        })
        .collect();
    let sampler = t.sampler.state();
    let order = bytemuck::cast_slice::<u32, u8>(&sampler.order).to_vec();
    views.push((
        "sampler.order".to_string(),
        safetensors::tensor::TensorView::new(
            safetensors::Dtype::U32,
            vec![sampler.order.len()],
            &order,
        )
        .expect("consistent view"),
    ));
    let meta = std::collections::HashMap::from([
        ("steps".to_string(), t.optimizer.steps.to_string()),
        ("sampler_seed".to_string(), sampler.seed.to_string()),
        ("sampler_at".to_string(), sampler.at.to_string()),
        ("sampler_epoch".to_string(), sampler.epoch.to_string()),
        ("sampler_word_pos".to_string(), sampler.word_pos.to_string()),
        (
            "noise_word_pos".to_string(),
            t.rng.get_word_pos().to_string(),
        ),
    ]);
    let bytes = safetensors::serialize(views, Some(meta))
        .map_err(|e| format_err(&dir.join(OPTIMIZER), e.to_string()))?;
    write_atomic(&dir.join(OPTIMIZER), &bytes)
}

/// Restores the optimiser state of a checkpoint into `t`.
pub(crate) fn restore_optimizer(gpu: &Gpu, t: &mut Trainer, path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = crate::tensor_file::deserialize(&bytes).map_err(|e| format_err(path, e))?;
    let (_, header) = crate::tensor_file::read_metadata(&bytes).map_err(|e| format_err(path, e))?;
    let meta = |key: &str| -> Result<u128> {
        header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(key))
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format_err(path, format!("no {key} in the metadata")))
    };
    let steps = meta("steps")? as u64;
    let pairs = t.optimizer.m.len();
    if st.len() != 2 * pairs + 1 {
        return Err(format_err(
            path,
            format!(
                "{} tensors; this model's optimiser state has {}",
                st.len(),
                2 * pairs + 1
            ),
        ));
    }
    let order = st
        .tensor("sampler.order")
        .map_err(|e| format_err(path, format!("sampler.order: {e}")))?;
    let state = crate::train::batch::SamplerState {
        seed: meta("sampler_seed")? as u64,
        order: bytemuck::pod_collect_to_vec(order.data()),
        at: meta("sampler_at")? as u64,
        epoch: meta("sampler_epoch")? as u64,
        word_pos: meta("sampler_word_pos")?,
    };
    t.sampler
        .restore(&state)
        .map_err(|e| format_err(path, e.to_string()))?;
    t.rng.set_word_pos(meta("noise_word_pos")?);
    for k in 0..pairs {
        for (kind, target) in [("m", &t.optimizer.m[k]), ("v", &t.optimizer.v[k])] {
            let name = format!("{kind}.{k:04}");
            let view = st
                .tensor(&name)
                .map_err(|e| format_err(path, format!("{name}: {e}")))?;
            let values: Vec<f32> = bytemuck::pod_collect_to_vec(view.data());
            if values.len() != target.len() {
                return Err(format_err(
                    path,
                    format!(
                        "{name} holds {} values, expected {}",
                        values.len(),
                        target.len()
                    ),
                ));
            }
            gpu.write(target, &values)?;
        }
    }
    t.optimizer.steps = steps;
    Ok(())
}

pub(crate) fn load_weights(path: &Path) -> Result<ModelWeights> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    ModelWeights::from_safetensors(&bytes, None)
}

impl ModelChoice {
    /// Fresh weights for an arm of `dof` joints (the config's joint widths set to it).
    fn random(&self, seed: u64, dof: usize) -> Result<ModelWeights> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Ok(match self {
            ModelChoice::MpiFormer(c) => {
                let c = crate::model::config::MpiFormerConfig { dof, ..c.clone() };
                ModelWeights::MpiFormer(MpiFormerWeights::random(c, &mut rng)?)
            }
            ModelChoice::MpiNets(c) => {
                let c = c.clone().with_dof(dof);
                ModelWeights::MpiNets(MpiNetsWeights::random(c, &mut rng)?)
            }
        })
    }
}

/// Runs (or resumes) the training in `opts.out`; `progress` sees each step.
/// Locks run directory `dir` and says whether it already holds a run
/// (its weights); one that does is refused unless `resume`.
pub(crate) fn open_run_dir(dir: &Path, resume: bool) -> Result<(crate::fsutil::RunLock, bool)> {
    let lock = crate::fsutil::RunLock::acquire(dir)?;
    let existing = dir.join(WEIGHTS).exists();
    if existing && !resume {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} already holds a run: pass --resume to continue it, or use another directory",
                dir.display()
            ),
        ));
    }
    Ok((lock, existing))
}

pub fn train(
    gpu: &Gpu,
    robot: &Robot,
    opts: &TrainOptions,
    stop: &std::sync::atomic::AtomicBool,
    mut progress: impl FnMut(u64, &LossTerms),
) -> Result<TrainSummary> {
    let dir = &opts.out;
    let (_lock, existing) = open_run_dir(dir, opts.resume)?;
    if opts.batch == 0 || opts.checkpoint_every == 0 {
        return Err(Error::invalid(
            "--batch / --checkpoint-every",
            "must be at least 1",
        ));
    }
    let data = ExpertSet::read(&opts.data, robot)?;
    let weights = if existing {
        load_weights(&dir.join(WEIGHTS))?
    } else if let Some(init) = &opts.init {
        load_weights(init)?
    } else {
        opts.model.random(opts.seed, robot.dof())?
    };
    let resumed_at = existing.then_some(());
    let trainer_opts = TrainerOptions {
        batch: opts.batch,
        adamw: opts.adamw.clone(),
        seed: opts.seed,
        dropout: opts.dropout,
        clamp_gradient: opts.clamp_gradient,
        input_noise: opts.input_noise,
    };
    // A model on every k-th robot point (the demo's small model) trains on those.
    let model_robot = crate::observe::robot_for(robot, weights.robot_points())?;
    let mut t = Trainer::new(gpu, &model_robot, &weights, data, trainer_opts)?;
    let resumed_at = match resumed_at {
        Some(()) => {
            restore_optimizer(gpu, &mut t, &dir.join(OPTIMIZER))?;
            if t.sampler.state().seed != opts.seed {
                return Err(Error::invalid(
                    "--seed",
                    format!(
                        "{} was made with --seed {}; resume with it",
                        dir.display(),
                        t.sampler.state().seed
                    ),
                ));
            }
            Some(t.optimizer.steps)
        }
        None => None,
    };
    let validation = match &opts.validation {
        Some(v) => Some((
            v,
            Validation::load(&v.problems, robot, v.count, v.batch, opts.seed)?,
        )),
        None => None,
    };
    let info = serde_json::json!({
        "data": opts.data,
        "batch": opts.batch,
        "steps": opts.steps,
        "seed": opts.seed,
        "dropout": opts.dropout,
        "clamp_gradient": opts.clamp_gradient,
        "input_noise": opts.input_noise,
        "model": match &weights {
            ModelWeights::MpiFormer(w) => serde_json::json!({"mpiformer": w.config}),
            ModelWeights::MpiNets(w) => serde_json::json!({"mpinets": w.config}),
        },
        "adamw": format!("{:?}", opts.adamw),
    });
    write_atomic(
        &dir.join("train.json"),
        serde_json::to_string_pretty(&info)
            .expect("json")
            .as_bytes(),
    )?;
    write_atomic(&dir.join("train.toml"), opts.settings.to_toml().as_bytes())?;
    let seconds_before = match resumed_at {
        Some(step) => drop_rows_after(dir, step)?,
        None => 0.0,
    };
    let mut logs = Logs::open(dir)?;
    let mut validations = Vec::new();
    let mut validate = |t: &Trainer, logs: &mut Logs| -> Result<()> {
        if let Some((_, v)) = &validation {
            let w = t.model.weights(gpu)?;
            let row = ValidationRow {
                step: t.optimizer.steps,
                summary: v.run(gpu, &w, robot)?,
            };
            logs.validation(&row)?;
            validations.push(row);
        }
        Ok(())
    };
    if resumed_at.is_none() {
        validate(&t, &mut logs)?;
    }
    let val_every = validation.as_ref().map_or(0, |(o, _)| o.every);
    let began = Instant::now();
    let (mut last, mut done) = (LossTerms::default(), 0u64);
    let mut interrupted = false;
    while t.optimizer.steps < opts.steps {
        let lr = t.optimizer.learning_rate();
        last = t.step(gpu)?;
        done += 1;
        let step = t.optimizer.steps;
        logs.step(
            step,
            lr,
            &last,
            seconds_before + began.elapsed().as_secs_f64(),
        )?;
        progress(step, &last);
        interrupted = stop.load(std::sync::atomic::Ordering::Relaxed);
        let end = step == opts.steps;
        if (val_every > 0 && step % val_every == 0) || end {
            validate(&t, &mut logs)?;
        }
        if step % opts.checkpoint_every == 0 || end || interrupted {
            logs.flush()?;
            checkpoint(gpu, &t, dir)?;
        }
        if interrupted {
            break;
        }
    }
    logs.flush()?;
    let seconds = began.elapsed().as_secs_f64();
    Ok(TrainSummary {
        steps: t.optimizer.steps,
        resumed_at,
        steps_run: done,
        last,
        seconds,
        samples_per_s: (done as usize * opts.batch) as f64 / seconds.max(1e-9),
        weights: dir.join(WEIGHTS),
        interrupted,
        validations,
    })
}
