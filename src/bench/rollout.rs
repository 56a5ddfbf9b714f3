//! `avoid bench rollout`: policy steps per second inside batched evaluation
//! rollouts (the whole per-step pipeline: placement, forward, advance,
//! collision check, status) at several batch sizes, and corrections per
//! second of ROPE's GPU optimiser on shallow collisions.

use std::fmt;
use std::time::Instant;

use rand::Rng;

use crate::error::Result;
use crate::gpu::{Gpu, GpuInfo};
use crate::model::config::MpiFormerConfig;
use crate::model::mpiformer::MpiFormer;
use crate::model::weights::MpiFormerWeights;
use crate::robot::Robot;
use crate::rollout::correct::{cpu::hinge_loss, CorrectOptions, Correction, Corrector};
use crate::rollout::{Rollout, RolloutMode, RolloutProblem};
use crate::scene::env::cubby::CubbyParams;
use crate::scene::Obstacles;

#[derive(Clone, Debug, serde::Serialize)]
pub struct RolloutRow {
    pub batch: usize,
    pub steps: usize,
    pub ms_per_step: Option<f64>,
    /// batch × steps / time.
    pub problem_steps_per_s: Option<f64>,
    pub error: Option<String>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct CorrectionRow {
    pub configs: usize,
    pub iterations: usize,
    pub seconds: f64,
    /// Only when the joint correction succeeded.
    pub corrections_per_s: Option<f64>,
    /// Configurations × iterations per second: the optimiser's throughput.
    pub config_iterations_per_s: f64,
    pub outcome: String,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    pub config: MpiFormerConfig,
    pub rollouts: Vec<RolloutRow>,
    pub corrections: Vec<CorrectionRow>,
}

pub struct Options {
    pub batches: Vec<usize>,
    /// Policy steps per rollout (timed on a second rollout; the first warms up).
    pub steps: usize,
    pub config: MpiFormerConfig,
    pub robot: Robot,
    /// Configurations corrected jointly, per row.
    pub correction_sizes: Vec<usize>,
}

/// `n` configurations whose hinge loss against `scene` lies in (lo, hi).
pub fn shallow_collisions(
    robot: &Robot,
    scene: &Obstacles,
    n: usize,
    seed: u64,
) -> Result<Vec<Vec<f64>>> {
    let mut rng = crate::testing::rng(seed);
    let l = &robot.real_limits;
    let mut out = Vec::new();
    for _ in 0..200_000 {
        if out.len() == n {
            break;
        }
        let q: Vec<f64> = (0..l.dof())
            .map(|j| rng.random_range(l.lower[j]..l.upper[j]))
            .collect();
        let loss = hinge_loss(robot, scene, &q, 0.001)?;
        if loss > 0.002 && loss < 0.05 {
            out.push(q);
        }
    }
    Ok(out)
}

pub fn run(gpu: &Gpu, opts: &Options, mut progress: impl FnMut(&str)) -> Result<Report> {
    let robot = &opts.robot;
    let mut rng = crate::testing::rng(6);
    let weights = MpiFormerWeights::random(opts.config.clone(), &mut rng)?;
    let scene = CubbyParams::sample(&mut rng).obstacles();
    let points = scene.surface_points(opts.config.obstacle_points, &mut rng)?;
    let target = robot.target_pose(&robot.neutral.iter().map(|v| v * 0.9).collect::<Vec<_>>())?;
    let mut rollouts = Vec::new();
    for &batch in &opts.batches {
        progress(&format!("rollout, B = {batch}"));
        let attempt = (|| -> Result<RolloutRow> {
            let net = MpiFormer::new(gpu, &weights, batch)?;
            let mode = RolloutMode::Evaluation {
                steps: opts.steps.max(1),
            };
            let mut rollout = Rollout::new(gpu, net, robot, mode, scene.primitives().len())?;
            let problem = RolloutProblem {
                start: &robot.neutral,
                target,
                obstacles: &scene,
                obstacle_points: &points,
                skip: false,
            };
            let problems = vec![problem; batch];
            rollout.run(gpu, &problems, &mut |_| {})?; // warm-up: pipelines compile at first dispatch
            let run = rollout.run(gpu, &problems, &mut |_| {})?;
            let ms = 1e3 * run.seconds / run.steps as f64;
            Ok(RolloutRow {
                batch,
                steps: run.steps,
                ms_per_step: Some(ms),
                problem_steps_per_s: Some(batch as f64 * 1e3 / ms),
                error: None,
            })
        })();
        rollouts.push(attempt.unwrap_or_else(|e| RolloutRow {
            batch,
            steps: 0,
            ms_per_step: None,
            problem_steps_per_s: None,
            error: Some(e.to_string()),
        }));
    }
    let mut corrections = Vec::new();
    for &k in &opts.correction_sizes {
        progress(&format!("corrections, K = {k}"));
        let configs = shallow_collisions(robot, &scene, k, 7)?;
        if configs.is_empty() {
            continue;
        }
        let scenes = vec![&scene; configs.len()];
        let mut c = Corrector::new(
            gpu,
            robot,
            configs.len(),
            scene.primitives().len(),
            CorrectOptions::default(),
        )?;
        c.correct(gpu, &configs, &scenes)?; // warm-up: pipelines compile at first dispatch
        let t = Instant::now();
        let r = c.correct(gpu, &configs, &scenes)?;
        let seconds = t.elapsed().as_secs_f64();
        let (iterations, outcome) = match &r {
            Correction::Succeeded { iterations, .. } => (*iterations, "succeeded"),
            Correction::GaveUp { iteration, .. } => (*iteration, "gave up"),
            Correction::Exhausted { .. } => (CorrectOptions::default().max_iterations, "exhausted"),
        };
        corrections.push(CorrectionRow {
            configs: configs.len(),
            iterations,
            seconds,
            corrections_per_s: matches!(r, Correction::Succeeded { .. })
                .then(|| configs.len() as f64 / seconds),
            config_iterations_per_s: (configs.len() * iterations) as f64 / seconds,
            outcome: outcome.into(),
        });
    }
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        config: opts.config.clone(),
        rollouts,
        corrections,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        writeln!(
            f,
            "Batched evaluation rollouts (MπFormer d {}, {} layers, {} points; random weights) on {}.\n",
            c.d_model,
            c.n_layers,
            c.points(),
            self.adapter.summary()
        )?;
        writeln!(f, "| batch | steps | ms per step | problem-steps/s |")?;
        writeln!(f, "|---:|---:|---:|---:|")?;
        for r in &self.rollouts {
            match &r.error {
                Some(e) => writeln!(f, "| {} | – | – | – |\n\n(B = {}: {e})\n", r.batch, r.batch)?,
                None => writeln!(
                    f,
                    "| {} | {} | {:.1} | {:.1} |",
                    r.batch,
                    r.steps,
                    r.ms_per_step.unwrap_or(0.0),
                    r.problem_steps_per_s.unwrap_or(0.0)
                )?,
            }
        }
        writeln!(
            f,
            "\nROPE corrections (released optimiser; shallow collisions in a cubby, corrected \
             jointly, so they succeed together or not at all: one stuck configuration exhausts \
             the 200 iterations):\n"
        )?;
        writeln!(
            f,
            "| configs | iterations | outcome | s | corrections/s | config-iterations/s |"
        )?;
        writeln!(f, "|---:|---:|---|---:|---:|---:|")?;
        for r in &self.corrections {
            writeln!(
                f,
                "| {} | {} | {} | {:.3} | {} | {:.0} |",
                r.configs,
                r.iterations,
                r.outcome,
                r.seconds,
                r.corrections_per_s
                    .map_or("–".into(), |v| format!("{v:.1}")),
                r.config_iterations_per_s
            )?;
        }
        Ok(())
    }
}
