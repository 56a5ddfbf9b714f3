//! `avoid selftest`: does every kernel compute correctly on this adapter?
//!
//! Two parts: the twin check of whole workloads, and the PyTorch reference
//! fixtures through our forward (`parity.rs`: the committed small ones, and
//! any a user names, the paper-size ones included).
//!
//! Runs real workloads — policy steps of both models, an evaluation rollout
//! (FK, the policy, the collision checks), training steps of both models
//! (clouds, forward, loss, backward, AdamW) — under the twin check
//! (`gpu::twin`): each dispatch is compared with its host implementation on
//! the same inputs. The cargo tests run the same workloads on lavapipe
//! (`tests/selftest.rs`), so the cases have one source.

pub mod parity;

use std::fmt;
use std::path::PathBuf;
use std::time::Instant;

use parity::ParityRow;

use crate::bench::policy::BenchScene;
use crate::bench::train::synthetic_data;
use crate::error::{Error, Result};
use crate::eval::evaluate;
use crate::gpu::twin::{TwinRow, DEFAULT_TOLERANCE};
use crate::gpu::{Gpu, GpuInfo};
use crate::model::any::{ModelWeights, NetWeights};
use crate::model::config::MpiFormerConfig;
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::weights::MpiFormerWeights;
use crate::observe::{robot_for, Observe};
use crate::policy::{Observation, Policy};
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::max_primitives;
use crate::train::step::{Trainer, TrainerOptions};

#[derive(Clone, Debug)]
pub struct SelftestOptions {
    /// The paper's models for the policy steps (else the small ones).
    pub paper: bool,
    /// Batch of the policy steps.
    pub batch: usize,
    pub tolerance: f64,
    /// Reference fixtures to check besides the committed ones.
    pub fixtures: Vec<PathBuf>,
    /// The twin check of the workloads (off: the fixtures only).
    pub twin_workloads: bool,
}

impl Default for SelftestOptions {
    fn default() -> Self {
        SelftestOptions {
            paper: false,
            batch: 2,
            tolerance: DEFAULT_TOLERANCE,
            fixtures: Vec::new(),
            twin_workloads: true,
        }
    }
}

/// One workload: what ran, how long, and its error if it failed.
#[derive(Clone, Debug)]
pub struct Workload {
    pub name: String,
    pub seconds: f64,
    pub error: Option<String>,
}

#[derive(Clone, Debug)]
pub struct SelftestReport {
    pub adapter: String,
    pub tolerance: f64,
    pub workloads: Vec<Workload>,
    /// Worst first.
    pub rows: Vec<TwinRow>,
    pub parity: Vec<ParityRow>,
}

impl SelftestReport {
    pub fn failures(&self) -> usize {
        self.rows
            .iter()
            .filter(|r| !r.passes(self.tolerance))
            .count()
            + self.workloads.iter().filter(|w| w.error.is_some()).count()
            + self.parity.iter().filter(|p| !p.passes()).count()
    }

    pub fn passed(&self) -> bool {
        self.failures() == 0 && !(self.rows.is_empty() && self.parity.is_empty())
    }

    /// The kernels checked (distinct labels).
    pub fn kernels(&self) -> Vec<&str> {
        let mut k: Vec<&str> = self.rows.iter().map(|r| r.kernel.as_str()).collect();
        k.sort_unstable();
        k.dedup();
        k
    }
}

fn seeded_weights(paper: bool) -> Result<(MpiFormerWeights, MpiNetsWeights)> {
    let mut rng = crate::testing::rng(31);
    let (former, nets) = if paper {
        (MpiFormerConfig::default(), MpiNetsConfig::default())
    } else {
        (
            MpiFormerConfig::small_on_robot(),
            MpiNetsConfig::small_on_robot(),
        )
    };
    Ok((
        MpiFormerWeights::random(former, &mut rng)?,
        MpiNetsWeights::random(nets, &mut rng)?,
    ))
}

fn policy_step(gpu: &Gpu, weights: &dyn NetWeights, obstacles: usize, batch: usize) -> Result<()> {
    let scene = BenchScene::new(obstacles)?;
    let mut policy = Policy::new(gpu, weights, &scene.robot, batch)?;
    let obs: Vec<Observation> = (0..batch)
        .map(|_| Observation {
            q: &scene.robot.neutral,
            target: scene.target,
            obstacle_points: &scene.obstacles,
        })
        .collect();
    policy.step(gpu, &obs)?;
    Ok(())
}

/// Three evaluation steps of the small MπFormer on two demo problems.
fn rollout(gpu: &Gpu) -> Result<()> {
    let full = Robot::panda()?;
    let (config, _) = crate::demo::small_model(&full);
    let weights = ModelWeights::MpiFormer(MpiFormerWeights::random(
        config,
        &mut crate::testing::rng(32),
    )?);
    let robot = robot_for(&full, weights.robot_points())?;
    let problems = crate::demo::problems(&full, 1)?;
    let net = weights.build(gpu, problems.len())?;
    let max_prims = max_primitives(&problems);
    let mut r = Rollout::new(
        gpu,
        net,
        &robot,
        RolloutMode::Evaluation { steps: 3 },
        max_prims,
    )?;
    evaluate(
        gpu,
        &mut r,
        &robot,
        &problems,
        Observe::FullyObserved { seed: 1 },
        &mut |_, _| {},
    )?;
    Ok(())
}

fn training_step(gpu: &Gpu, weights: &ModelWeights) -> Result<()> {
    let full = Robot::panda()?;
    let robot = robot_for(&full, weights.robot_points())?;
    let opts = TrainerOptions {
        batch: 2,
        seed: 3,
        ..TrainerOptions::default()
    };
    let mut t = Trainer::new(gpu, &robot, weights, synthetic_data(&full)?, opts)?;
    t.step(gpu)?;
    Ok(())
}

/// Runs every workload under the twin check; `progress(name)` before each.
pub fn run(
    gpu: &Gpu,
    opts: &SelftestOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<SelftestReport> {
    if opts.batch == 0 {
        return Err(Error::invalid("--batch", "must be at least 1"));
    }
    // The fixtures alone run on any device, the host included; the
    // workloads' weights are made only when they run.
    let (workloads, rows) = if opts.twin_workloads {
        let (former, nets) = seeded_weights(opts.paper)?;
        let size = if opts.paper { "paper" } else { "small" };
        let b = opts.batch;
        // The demo's small MπFormer (every 4th robot point): the backward kernels
        // at a quarter of the edges, so the check stays quick on a software adapter.
        let full = Robot::panda()?;
        let train_former = ModelWeights::MpiFormer(MpiFormerWeights::random(
            crate::demo::small_model(&full).0,
            &mut crate::testing::rng(33),
        )?);
        let train_nets = ModelWeights::MpiNets(MpiNetsWeights::random(
            MpiNetsConfig::small_on_robot(),
            &mut crate::testing::rng(34),
        )?);
        type Job<'a> = Box<dyn Fn(&Gpu) -> Result<()> + 'a>;
        let jobs: Vec<(String, Job)> = vec![
            (
                format!("policy step: MπFormer {size}, batch {b}"),
                Box::new(|g| policy_step(g, &former, former.config.obstacle_points, b)),
            ),
            (
                format!("policy step: MπNets {size}, batch {b}"),
                Box::new(|g| policy_step(g, &nets, nets.config.obstacle_points, b)),
            ),
            (
                "rollout: 3 evaluation steps, small MπFormer, 2 demo problems".into(),
                Box::new(rollout),
            ),
            (
                "training step: the demo's MπFormer, batch 2".into(),
                Box::new(|g| training_step(g, &train_former)),
            ),
            (
                "training step: MπNets small, batch 2".into(),
                Box::new(|g| training_step(g, &train_nets)),
            ),
        ];
        gpu.start_twin_check()?;
        let mut workloads = Vec::new();
        for (name, job) in &jobs {
            progress(name);
            let began = Instant::now();
            let outcome = job(gpu);
            workloads.push(Workload {
                name: name.clone(),
                seconds: began.elapsed().as_secs_f64(),
                error: outcome.err().map(|e| e.to_string()),
            });
        }
        let rows = gpu.finish_twin_check().unwrap_or_default().rows();
        (workloads, rows)
    } else {
        (Vec::new(), Vec::new())
    };
    let mut parity = Vec::new();
    for (name, bytes) in parity::COMMITTED {
        progress(&format!("parity: {name}"));
        parity.push(parity::check(gpu, name, bytes.to_vec()));
    }
    for path in &opts.fixtures {
        progress(&format!("parity: {}", path.display()));
        parity.push(parity::check_file(gpu, path));
    }
    Ok(SelftestReport {
        adapter: GpuInfo::of(gpu).summary(),
        tolerance: opts.tolerance,
        workloads,
        rows,
        parity,
    })
}

impl fmt::Display for SelftestReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Self-test on {}: every dispatch of the workloads below against its host twin on the same inputs.\n",
            self.adapter
        )?;
        writeln!(f, "| workload | seconds | result |\n|---|---:|---|")?;
        for w in &self.workloads {
            let result = w
                .error
                .as_deref()
                .map_or("ran".to_string(), |e| format!("FAILED: {e}"));
            writeln!(f, "| {} | {:.1} | {result} |", w.name, w.seconds)?;
        }
        writeln!(
            f,
            "\n{} kernels in {} dispatch labels; error = max |gpu − host| / the largest magnitude among the output and the inputs, tolerance {:.0e}; exact = integer-like or non-finite words that differ.\n",
            self.kernels().len(),
            self.rows.len(),
            self.tolerance
        )?;
        writeln!(
            f,
            "| kernel | dispatch | grid | calls | elements | error | exact | pass |"
        )?;
        writeln!(f, "|---|---|---|---:|---:|---:|---:|---|")?;
        for r in &self.rows {
            let pass = match (&r.failure, r.passes(self.tolerance)) {
                (Some(why), _) => format!("**FAIL**: {why}"),
                (None, true) => "pass".into(),
                (None, false) => "**FAIL**".into(),
            };
            writeln!(f, "{r} {pass} |")?;
        }
        writeln!(
            f,
            "\nPyTorch reference fixtures through our forward: worst = max |ours − PyTorch| / ({:.0e} + {:.0e} · |PyTorch|) over Δq̃, ≤ 1 passes.\n",
            parity::ABS,
            parity::REL
        )?;
        writeln!(
            f,
            "| fixture | model | batch | max abs error | worst | pass |"
        )?;
        writeln!(f, "|---|---|---:|---:|---:|---|")?;
        for p in &self.parity {
            writeln!(f, "{p}")?;
        }
        let failures = self.failures();
        if self.passed() {
            writeln!(
                f,
                "\nAll {} dispatch labels and {} fixtures pass.",
                self.rows.len(),
                self.parity.len()
            )
        } else if self.rows.is_empty() && self.parity.is_empty() {
            writeln!(f, "\nNothing was checked.")
        } else {
            writeln!(f, "\n{failures} failures.")
        }
    }
}
