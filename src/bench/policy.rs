//! `avoid bench policy`: step latency (p50/p99) and throughput of the full
//! control-loop step — FK for the robot and target points, the whole MπFormer
//! forward, one readback — with a per-dispatch GPU-time breakdown and the
//! dispatch and submit counts of a step.

use std::fmt;
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::gpu::{counters, Gpu, GpuInfo, Peaks, ProfileReport, Profiler, Recorder};
use crate::model::any::NetWeights;
use crate::model::config::MpiFormerConfig;
use crate::model::weights::MpiFormerWeights;
use crate::policy::{Observation, Policy};
use crate::robot::Robot;
use crate::scene::env::cubby::CubbyParams;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub batch: usize,
    pub p50_ms: Option<f64>,
    pub p99_ms: Option<f64>,
    pub steps_per_s: Option<f64>,
    pub dispatches: u64,
    pub submits: u64,
    /// GPU memory of the policy's workspace (weights, activations, staging).
    pub workspace_bytes: u64,
    /// The GEMMs' floating-point operations in one step, and the rate the
    /// whole step achieves in those terms (GEMMs are most of the work).
    pub gemm_gflop: f64,
    pub gemm_gflops_per_s: Option<f64>,
    /// Per SA layer, the share of its neighbour slots that held a real
    /// edge in the timed steps (the packed edge stage runs only those).
    pub edge_fill: Vec<f64>,
    /// Why the batch could not run here (a binding limit on this adapter, say).
    pub error: Option<String>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    pub config: MpiFormerConfig,
    pub reps: usize,
    pub rows: Vec<Row>,
    /// GPU time per dispatch label of one batch-1 step.
    pub breakdown: Option<ProfileReport>,
}

pub struct Options {
    pub reps: usize,
    pub batches: Vec<usize>,
    pub config: MpiFormerConfig,
    /// The peaks of the breakdown's fractions (measured when not given).
    pub peaks: Option<Peaks>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            reps: 10,
            batches: vec![1, 16, 64],
            config: MpiFormerConfig::default(),
            peaks: None,
        }
    }
}

fn percentile(sorted: &[Duration], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i].as_secs_f64() * 1e3
}

/// The same observation for every example: a cubby's points, the neutral
/// configuration, its own target.
pub struct BenchScene {
    pub robot: Robot,
    pub obstacles: Vec<[f32; 3]>,
    pub target: glam::DMat4,
}

impl BenchScene {
    pub fn new(obstacle_points: usize) -> Result<Self> {
        let robot = Robot::panda()?;
        let mut rng = crate::testing::rng(5);
        let scene = CubbyParams::sample(&mut rng).obstacles();
        let obstacles = scene.surface_points(obstacle_points, &mut rng)?;
        let target = robot.target_pose(&robot.neutral)?;
        Ok(BenchScene {
            robot,
            obstacles,
            target,
        })
    }
}

/// Times `reps` policy steps at `batch` (after a warm-up); with `profile`, also
/// the GPU time per dispatch label of one forward. A failure becomes the row's error.
pub fn measure(
    gpu: &Gpu,
    weights: &dyn NetWeights,
    scene: &BenchScene,
    batch: usize,
    reps: usize,
    profile: bool,
) -> (Row, Option<ProfileReport>) {
    measure_paired(gpu, weights, scene, batch, reps, profile, &mut |_| {})
}

/// `measure`, calling `after_rep` with each timed step's milliseconds right
/// after it (`bench hz --torch` times one PyTorch forward there, so that the
/// two are sampled under the same load).
pub fn measure_paired(
    gpu: &Gpu,
    weights: &dyn NetWeights,
    scene: &BenchScene,
    batch: usize,
    reps: usize,
    profile: bool,
    after_rep: &mut dyn FnMut(f64),
) -> (Row, Option<ProfileReport>) {
    let mut breakdown = None;
    let attempt = (|| -> Result<Row> {
        let (policy, built) = counters::count(|| Policy::new(gpu, weights, &scene.robot, batch));
        let mut policy = policy?;
        let obs: Vec<Observation> = (0..batch)
            .map(|_| Observation {
                q: &scene.robot.neutral,
                target: scene.target,
                obstacle_points: &scene.obstacles,
            })
            .collect();
        policy.step(gpu, &obs)?; // warm-up: pipelines compile at first dispatch
                                 // The packed edge products run over this cloud's real edges: count those.
        let edges = policy.net.count_edges(gpu)?;
        let (_, used) = counters::count(|| policy.step(gpu, &obs));
        let gemm_flops = used.gemm_flops;
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps.max(1) {
            let t = Instant::now();
            policy.step(gpu, &obs)?;
            let elapsed = t.elapsed();
            times.push(elapsed);
            after_rep(elapsed.as_secs_f64() * 1e3);
        }
        times.sort();
        if profile && gpu.has_timestamps() {
            let mut profiler = Profiler::new(gpu, 512)?;
            let mut rec = Recorder::profiled(gpu, "profiled step", &mut profiler);
            let (recorded, costs) = counters::trace(|| policy.net.record(&mut rec));
            recorded?;
            rec.run()?;
            breakdown = Some(profiler.report(gpu)?.with_costs(&costs, None));
        }
        let p50 = percentile(&times, 0.5);
        Ok(Row {
            batch,
            p50_ms: Some(p50),
            p99_ms: Some(percentile(&times, 0.99)),
            steps_per_s: Some(batch as f64 * 1e3 / p50),
            dispatches: used.dispatches,
            submits: used.submits,
            workspace_bytes: built.bytes_allocated,
            gemm_gflop: gemm_flops as f64 / 1e9,
            gemm_gflops_per_s: Some(gemm_flops as f64 / 1e6 / p50),
            edge_fill: edges
                .iter()
                .map(|e| e.real as f64 / e.slots.max(1) as f64)
                .collect(),
            error: None,
        })
    })();
    let row = attempt.unwrap_or_else(|e| Row {
        batch,
        p50_ms: None,
        p99_ms: None,
        steps_per_s: None,
        dispatches: 0,
        submits: 0,
        workspace_bytes: 0,
        gemm_gflop: 0.0,
        gemm_gflops_per_s: None,
        edge_fill: Vec::new(),
        error: Some(e.to_string()),
    });
    (row, breakdown)
}

pub fn run(gpu: &Gpu, opts: &Options, mut progress: impl FnMut(&str)) -> Result<Report> {
    let mut rng = crate::testing::rng(5);
    let weights = MpiFormerWeights::random(opts.config.clone(), &mut rng)?;
    let scene = BenchScene::new(opts.config.obstacle_points)?;
    let mut rows = Vec::new();
    let mut breakdown = None;
    for &batch in &opts.batches {
        progress(&format!("policy step, B = {batch}"));
        let (row, profile) = measure(gpu, &weights, &scene, batch, opts.reps, batch == 1);
        rows.push(row);
        breakdown = breakdown.or(profile);
    }
    progress("peak rates");
    let breakdown = crate::bench::peaks::attach(breakdown, gpu, &opts.peaks);
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        config: opts.config.clone(),
        reps: opts.reps,
        rows,
        breakdown,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.config;
        writeln!(
            f,
            "Policy step (FK + MπFormer d {}, {} layers, {} points + one readback) on {} ({}), {} timed steps after a warm-up; random weights.\n",
            c.d_model, c.n_layers, c.points(), self.adapter.name, self.adapter.backend, self.reps
        )?;
        writeln!(
            f,
            "| batch | p50 ms | p99 ms | examples/s | matmul GFLOP | GFLOP/s | dispatches | submits |"
        )?;
        writeln!(f, "|---:|---:|---:|---:|---:|---:|---:|---:|")?;
        for r in &self.rows {
            match &r.error {
                Some(e) => writeln!(f, "| {} | – | – | – | – | – | – | – |", r.batch)
                    .and_then(|_| writeln!(f, "\n(B = {}: {e})\n", r.batch))?,
                None => writeln!(
                    f,
                    "| {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.1} | {} | {} |",
                    r.batch,
                    r.p50_ms.unwrap_or(0.0),
                    r.p99_ms.unwrap_or(0.0),
                    r.steps_per_s.unwrap_or(0.0),
                    r.gemm_gflop,
                    r.gemm_gflops_per_s.unwrap_or(0.0),
                    r.dispatches,
                    r.submits
                )?,
            }
        }
        if let Some(b) = &self.breakdown {
            writeln!(
                f,
                "\nGPU time per dispatch label, one batch-1 forward (timestamp queries):\n"
            )?;
            write!(f, "{b}")?;
        }
        Ok(())
    }
}
