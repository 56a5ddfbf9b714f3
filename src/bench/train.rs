//! `avoid bench train`: training samples per second — the whole step on the
//! GPU (clouds, forward, loss, backward, AdamW) — per model size and batch,
//! with the GPU memory the step allocates, beside the paper's RTX 4090 rate.
//! The data are a few generated problems with straight-line trajectories:
//! the rate does not depend on what the trajectories are. With a PyTorch
//! script (`bench::torch`), one training step of the same model in PyTorch on
//! the same CPU, in the same run. With a second device (`--against`), the
//! same steps on it, interleaved with the main device's one by one, and the
//! median of the paired ratios (this VM's speed drifts within a minute).

use std::fmt;
use std::time::Instant;

use rand::SeedableRng;

use crate::bench::torch::PairedRatio;
use crate::data::expert::ExpertSet;
use crate::error::Result;
use crate::gpu::{counters, Gpu, GpuInfo, ProfileEntry, ProfileReport, Profiler};
use crate::model::any::ModelWeights;
use crate::model::config::MpiFormerConfig;
use crate::model::weights::MpiFormerWeights;
use crate::robot::Robot;
use crate::scene::env::{generate_set, EnvKind, EnvOptions};
use crate::train::step::{Trainer, TrainerOptions};

/// The paper's pretraining rate: 1.2 M steps of 50 in ~4 days on an RTX 4090.
pub const PAPER_SAMPLES_PER_S: f64 = 174.0;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub model: String,
    pub batch: usize,
    pub steps: usize,
    pub ms_per_step: f64,
    pub samples_per_s: f64,
    pub gpu_mib: f64,
    /// Bytes the step copies between buffers (stage outputs into the next
    /// stage's inputs, residual streams), MiB.
    pub copied_mib: f64,
    pub last_loss: f64,
    /// PyTorch's training step of the same model and batch, when asked for.
    pub torch_ms: Option<f64>,
    /// The second device's mean step and its time over ours, step by step.
    pub against_ms: Option<f64>,
    pub against_ratio: Option<PairedRatio>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    /// The second device, when asked for.
    pub against: Option<GpuInfo>,
    pub rows: Vec<Row>,
    /// What the PyTorch step contains and where it ran (first run's words).
    pub torch_note: Option<String>,
    /// Time per dispatch label of one step of the first row (`--profile`).
    pub breakdown: Option<(String, ProfileReport)>,
}

/// The labels taking the most time first, at most `top` of them and the rest summed.
fn slowest_first(report: &ProfileReport, top: usize) -> ProfileReport {
    let mut entries = report.entries.clone();
    entries.sort_by(|a, b| b.total_ns.total_cmp(&a.total_ns));
    if entries.len() > top {
        let rest = entries.split_off(top);
        entries.push(ProfileEntry {
            label: format!("({} other labels)", rest.len()),
            calls: rest.iter().map(|e| e.calls).sum(),
            total_ns: rest.iter().map(|e| e.total_ns).sum(),
            flops: rest.iter().map(|e| e.flops).sum(),
            bytes: rest.iter().map(|e| e.bytes).sum(),
        });
    }
    ProfileReport {
        entries,
        peaks: report.peaks.clone(),
    }
}

/// The PyTorch reference's name of a benchmarked model and its config.
fn torch_names(w: &ModelWeights) -> (&'static str, &'static str) {
    match w {
        ModelWeights::MpiFormer(f) if f.config == MpiFormerConfig::default() => {
            ("mpiformer", "full")
        }
        ModelWeights::MpiFormer(_) => ("mpiformer", "small_on_robot"),
        ModelWeights::MpiNets(n) if n.config == crate::model::mpinets::MpiNetsConfig::default() => {
            ("mpinets", "full")
        }
        ModelWeights::MpiNets(_) => ("mpinets", "small_on_robot"),
    }
}

/// Two cubby and two tabletop problems, ten states each.
pub fn synthetic_data(robot: &Robot) -> Result<ExpertSet> {
    let mut set = ExpertSet::default();
    for (env, seed) in [(EnvKind::Cubby, 201), (EnvKind::Tabletop, 202)] {
        for p in generate_set(robot, env, seed, 2, &EnvOptions::default(), &|| {})? {
            let goal = p.goal.clone().expect("generated problems carry their goal");
            set.trajectories.push(
                (0..10)
                    .map(|k| {
                        let a = k as f64 / 9.0;
                        p.start
                            .iter()
                            .zip(&goal)
                            .map(|(s, g)| s + a * (g - s))
                            .collect()
                    })
                    .collect(),
            );
            set.obstacles.push(p.obstacles);
            set.env.push(Some(env));
        }
    }
    Ok(set)
}

/// Random weights of each benchmarked model: MπFormer small (and the
/// paper's with `full`), and with `mpinets` MπNets at the same sizes.
pub fn models(full: bool, mpinets: bool) -> Result<Vec<(&'static str, ModelWeights)>> {
    use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
    let rng = || rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let former = |c: MpiFormerConfig| -> Result<ModelWeights> {
        Ok(ModelWeights::MpiFormer(MpiFormerWeights::random(
            c,
            &mut rng(),
        )?))
    };
    let nets = |c: MpiNetsConfig| -> Result<ModelWeights> {
        Ok(ModelWeights::MpiNets(MpiNetsWeights::random(
            c,
            &mut rng(),
        )?))
    };
    let mut out = vec![(
        "MπFormer small (d 64, 2 layers, 512 obstacle points)",
        former(MpiFormerConfig::small_on_robot())?,
    )];
    if full {
        out.push((
            "MπFormer paper (d 512, 8 layers)",
            former(MpiFormerConfig::default())?,
        ));
    }
    if mpinets {
        out.push((
            "MπNets small (512 obstacle points)",
            nets(MpiNetsConfig::small_on_robot())?,
        ));
        if full {
            out.push((
                "MπNets paper (19.1 M parameters)",
                nets(MpiNetsConfig::default())?,
            ));
        }
    }
    Ok(out)
}

/// `steps` timed steps (after one warm-up) per (model, batch); with
/// `profile`, one more step of the first row timed per dispatch.
#[allow(clippy::too_many_arguments)]
pub fn run(
    gpu: &Gpu,
    against: Option<&Gpu>,
    models: &[(&str, ModelWeights)],
    batches: &[usize],
    steps: usize,
    torch_script: Option<&std::path::Path>,
    profile: bool,
    mut progress: impl FnMut(&str),
) -> Result<Report> {
    let robot = Robot::panda()?;
    let data = synthetic_data(&robot)?;
    let mut rows = Vec::new();
    let mut torch_note = None;
    let mut breakdown = None;
    for (name, w) in models {
        for &b in batches {
            progress(&format!("{name} model, batch {b}"));
            let before = counters::snapshot();
            let opts = TrainerOptions {
                batch: b,
                seed: 1,
                ..TrainerOptions::default()
            };
            let mut t = Trainer::new(gpu, &robot, w, data.clone(), opts.clone())?;
            t.step(gpu)?;
            let mib = (counters::snapshot() - before).bytes_allocated as f64 / (1 << 20) as f64;
            let mut other = match against {
                Some(g) => {
                    let mut o = Trainer::new(g, &robot, w, data.clone(), opts)?;
                    o.step(g)?;
                    Some((g, o))
                }
                None => None,
            };
            let mut ours = Vec::new();
            let mut pairs = Vec::new();
            let mut last = 0.0;
            let mut copied = 0;
            for _ in 0..steps.max(1) {
                let began = Instant::now();
                let (loss, used) = counters::count(|| t.step(gpu));
                last = loss?.total;
                let ms = began.elapsed().as_secs_f64() * 1e3;
                copied = used.bytes_copied;
                ours.push(ms);
                if let Some((g, o)) = other.as_mut() {
                    let began = Instant::now();
                    o.step(g)?;
                    pairs.push((ms, began.elapsed().as_secs_f64() * 1e3));
                }
            }
            let s = ours.iter().sum::<f64>() / ours.len() as f64 / 1e3;
            let against_ms = (!pairs.is_empty())
                .then(|| pairs.iter().map(|p| p.1).sum::<f64>() / pairs.len() as f64);
            let against_ratio = PairedRatio::of(&pairs);
            if profile && breakdown.is_none() {
                t.profiler = Some(Profiler::new(gpu, 2048)?);
                t.step(gpu)?;
                let report = t.profiler.as_ref().expect("just set").report(gpu)?;
                breakdown = Some((format!("{name}, batch {b}"), slowest_first(&report, 30)));
            }
            let torch_ms = torch_script.and_then(|script| {
                progress(&format!("PyTorch {name}, batch {b}"));
                let (model, config) = torch_names(w);
                let run = crate::bench::torch::measure(&crate::bench::torch::TorchRequest {
                    script,
                    model,
                    config,
                    batches: &[b],
                    reps: steps.max(1),
                    threads: rayon::current_num_threads(),
                    train_batch: Some(b),
                });
                if torch_note.is_none() {
                    torch_note = Some(match &run.error {
                        Some(e) => format!("not measured: {e}"),
                        None => format!(
                            "{}: {}",
                            run.describe(),
                            run.train_note.clone().unwrap_or_default()
                        ),
                    });
                }
                run.train_ms
            });
            rows.push(Row {
                model: name.to_string(),
                batch: b,
                steps: steps.max(1),
                ms_per_step: s * 1e3,
                samples_per_s: b as f64 / s,
                gpu_mib: mib,
                copied_mib: copied as f64 / (1 << 20) as f64,
                last_loss: last,
                torch_ms,
                against_ms,
                against_ratio,
            });
        }
    }
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        against: against.map(GpuInfo::of),
        rows,
        torch_note,
        breakdown,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} ({}): one training step = clouds + forward + loss + backward + AdamW, one submit.\n",
            self.adapter.name, self.adapter.device_type
        )?;
        let other = self.against.as_ref().map(|a| a.name.as_str());
        write!(
            f,
            "| model | batch | ms per step | samples/s | MiB allocated | MiB copied per step | PyTorch ms per step | PyTorch / ours |"
        )?;
        match other {
            Some(name) => writeln!(f, " {name} ms per step | {name} / ours (paired) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")?,
            None => writeln!(f, "\n|---|---:|---:|---:|---:|---:|---:|---:|")?,
        }
        for r in &self.rows {
            let (torch, ratio) = match r.torch_ms {
                Some(t) => (format!("{t:.0}"), format!("{:.2}×", t / r.ms_per_step)),
                None => ("–".into(), "–".into()),
            };
            write!(
                f,
                "| {} | {} | {:.0} | {:.2} | {:.0} | {:.1} | {torch} | {ratio} |",
                r.model, r.batch, r.ms_per_step, r.samples_per_s, r.gpu_mib, r.copied_mib
            )?;
            match (other, r.against_ms, r.against_ratio) {
                (Some(_), Some(ms), Some(p)) => writeln!(f, " {ms:.0} | {p} |")?,
                (Some(_), ..) => writeln!(f, " – | – |")?,
                (None, ..) => writeln!(f)?,
            }
        }
        writeln!(
            f,
            "| paper, RTX 4090 (1.2 M steps of 50 in ~4 days) | 50 | – | {PAPER_SAMPLES_PER_S:.0} | – | – | – |{}",
            if other.is_some() { " – | – |" } else { "" }
        )?;
        if let Some(note) = &self.torch_note {
            writeln!(f, "\nPyTorch: {note}")?;
        }
        if let Some((what, report)) = &self.breakdown {
            writeln!(
                f,
                "\nTime per dispatch label, one step of {what}, slowest first (GPU timestamps; wall clock on the host):\n"
            )?;
            write!(f, "{report}")?;
        }
        Ok(())
    }
}
