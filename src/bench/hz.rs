//! `avoid bench hz`: MπFormer and MπNets side by side in one run on one
//! adapter, the paper's configs (or the small ones), the same observations:
//! step latency p50 / p99 at batch 1 (and Hz), throughput at larger batches,
//! each workspace's GPU memory, a per-dispatch breakdown of one batch-1
//! forward of each, the MπFormer/MπNets time ratio, and the paper's figures
//! (33 Hz vs 150 Hz on an RTX 4090) as a reference row. With `torch`, the
//! PyTorch baseline of both models on the same CPU in the same run
//! (`bench::torch`), one PyTorch forward after each of our timed steps, and
//! each row's ratio as the median of those paired ratios.

use std::fmt;

use crate::bench::policy::{measure_paired, BenchScene, Row};
use crate::bench::torch::{TorchRow, TorchRun, TorchServer};
use crate::error::Result;
use crate::gpu::{Gpu, GpuInfo, Peaks, ProfileReport};
use crate::model::any::NetWeights;
use crate::model::config::MpiFormerConfig;
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::weights::MpiFormerWeights;

/// The paper's App. G: MπFormer 33 Hz, MπNets 150 Hz on an RTX 4090.
pub const PAPER_HZ: (f64, f64) = (33.0, 150.0);

#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelRows {
    pub model: String,
    pub rows: Vec<Row>,
    pub breakdown: Option<ProfileReport>,
    /// The PyTorch baseline of the same model, when asked for.
    pub torch: Option<TorchRun>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: GpuInfo,
    pub reps: usize,
    pub batches: Vec<usize>,
    pub models: Vec<ModelRows>,
}

pub struct Options {
    pub reps: usize,
    pub batches: Vec<usize>,
    pub former: MpiFormerConfig,
    pub nets: MpiNetsConfig,
    /// `tools/reference/bench_torch.py`, to time PyTorch beside us.
    pub torch_script: Option<std::path::PathBuf>,
    /// The reference's name of the configs (`full` or `small`).
    pub torch_config: &'static str,
    /// The peaks of the breakdowns' fractions (measured when not given).
    pub peaks: Option<Peaks>,
}

impl Options {
    /// The paper's two models.
    pub fn paper(reps: usize, batches: Vec<usize>) -> Self {
        Options {
            reps,
            batches,
            former: MpiFormerConfig::default(),
            nets: MpiNetsConfig::default(),
            torch_script: None,
            torch_config: "full",
            peaks: None,
        }
    }

    /// Small models on the same robot point sets (2048 / 128), for quick runs.
    pub fn small(reps: usize, batches: Vec<usize>) -> Self {
        Options {
            reps,
            batches,
            former: MpiFormerConfig::small_on_robot(),
            nets: MpiNetsConfig::small_on_robot(),
            torch_script: None,
            torch_config: "small_on_robot",
            peaks: None,
        }
    }
}

pub fn run(gpu: &Gpu, opts: &Options, mut progress: impl FnMut(&str)) -> Result<Report> {
    let mut rng = crate::testing::rng(8);
    let former = MpiFormerWeights::random(opts.former.clone(), &mut rng)?;
    let nets = MpiNetsWeights::random(opts.nets.clone(), &mut rng)?;
    // The same observation for both: MπNets' obstacle count is its own config's.
    let c = &opts.former;
    let models: [(String, &dyn NetWeights, usize, &str); 2] = [
        (
            format!(
                "MπFormer (d {}, {} layers, {} points)",
                c.d_model,
                c.n_layers,
                c.points()
            ),
            &former,
            c.obstacle_points,
            "mpiformer",
        ),
        (
            format!(
                "MπNets ({} points, fc {:?})",
                opts.nets.points(),
                opts.nets.fc
            ),
            &nets,
            opts.nets.obstacle_points,
            "mpinets",
        ),
    ];
    let mut out = Vec::new();
    for (name, weights, obstacle_points, torch_name) in models {
        let scene = BenchScene::new(obstacle_points)?;
        // PyTorch, when asked for, answers one forward after each of our
        // timed steps: paired samples under the same load (`TorchServer`).
        let mut server = opts.torch_script.as_deref().map(|script| {
            progress(&format!("PyTorch {torch_name}: self-check"));
            TorchServer::start(
                script,
                torch_name,
                opts.torch_config,
                rayon::current_num_threads(),
            )
        });
        let mut torch_rows = Vec::new();
        let mut torch_error = None;
        let mut rows = Vec::new();
        let mut breakdown = None;
        for &batch in &opts.batches {
            progress(&format!("{name}, B = {batch}"));
            let mut pairs = Vec::new();
            let mut after_rep = |ours_ms: f64| {
                if let Some(Ok(s)) = server.as_mut().filter(|_| torch_error.is_none()) {
                    match s.forward_ms(batch) {
                        Ok(t) => pairs.push((ours_ms, t)),
                        Err(e) => torch_error = Some(e),
                    }
                }
            };
            let (row, profile) = measure_paired(
                gpu,
                weights,
                &scene,
                batch,
                opts.reps,
                batch == 1,
                &mut after_rep,
            );
            rows.push(row);
            breakdown = breakdown.or(profile);
            torch_rows.extend(TorchRow::from_pairs(batch, &pairs));
        }
        let torch = server.take().map(|s| match s {
            Ok(s) => TorchRun {
                rows: torch_rows,
                error: torch_error,
                ..s.header.clone()
            },
            Err(e) => TorchRun {
                model: torch_name.to_string(),
                config: opts.torch_config.to_string(),
                error: Some(e),
                ..TorchRun::default()
            },
        });
        out.push(ModelRows {
            model: name,
            rows,
            breakdown,
            torch,
        });
    }
    progress("peak rates");
    let peaks = opts
        .peaks
        .clone()
        .or_else(|| crate::bench::peaks::measure(gpu).ok());
    for m in &mut out {
        if let Some(b) = m.breakdown.as_mut() {
            b.peaks = peaks.clone();
        }
    }
    Ok(Report {
        adapter: GpuInfo::of(gpu),
        reps: opts.reps,
        batches: opts.batches.clone(),
        models: out,
    })
}

impl Report {
    /// p50 at batch 1 of model `i`, if it ran.
    fn p50_b1(&self, i: usize) -> Option<f64> {
        self.models[i]
            .rows
            .iter()
            .find(|r| r.batch == 1)
            .and_then(|r| r.p50_ms)
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "MπFormer vs MπNets, one policy step each (FK + forward + one readback), on {} (driver {}); batches {:?}, {} timed steps after a warm-up; random weights.\n",
            self.adapter.summary(),
            self.adapter.driver_info,
            self.batches,
            self.reps
        )?;
        writeln!(f, "| model | batch | p50 ms | p99 ms | Hz (B = 1) / steps/s | matmul GFLOP/s | workspace MiB | dispatches | PyTorch p50 ms | PyTorch / ours |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")?;
        for m in &self.models {
            for r in &m.rows {
                let torch = m.torch.as_ref().and_then(|t| t.row(r.batch));
                let (torch_ms, ratio) = match (torch, r.p50_ms) {
                    (Some(t), Some(ours)) => (
                        format!("{:.1}", t.p50_ms),
                        match t.paired_ratio {
                            Some(p) => p.to_string(),
                            None => format!("{:.2}×", t.p50_ms / ours),
                        },
                    ),
                    (Some(t), None) => (format!("{:.1}", t.p50_ms), "–".into()),
                    _ => ("–".into(), "–".into()),
                };
                match (&r.error, r.p50_ms, r.p99_ms, r.steps_per_s) {
                    (None, Some(p50), Some(p99), Some(sps)) => writeln!(
                        f,
                        "| {} | {} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} | {} | {torch_ms} | {ratio} |",
                        m.model,
                        r.batch,
                        p50,
                        p99,
                        sps,
                        r.gemm_gflops_per_s.unwrap_or(0.0),
                        r.workspace_bytes as f64 / (1 << 20) as f64,
                        r.dispatches
                    )?,
                    (e, ..) => writeln!(
                        f,
                        "| {} | {} | – | – | – | – | – | – | {torch_ms} | – |\n\n({}: {})\n",
                        m.model,
                        r.batch,
                        r.batch,
                        e.as_deref().unwrap_or("did not run")
                    )?,
                }
            }
        }
        if let (Some(a), Some(b)) = (self.p50_b1(0), self.p50_b1(1)) {
            writeln!(
                f,
                "| MπFormer / MπNets time at B = 1 | | | | ratio {:.2} | | |",
                a / b
            )?;
        }
        writeln!(
            f,
            "| paper, RTX 4090 (App. G) | 1 | {:.1} / {:.1} | | {:.0} Hz / {:.0} Hz | | ratio {:.1} |",
            1e3 / PAPER_HZ.0,
            1e3 / PAPER_HZ.1,
            PAPER_HZ.0,
            PAPER_HZ.1,
            PAPER_HZ.1 / PAPER_HZ.0
        )?;
        for m in &self.models {
            if let Some(r) = m.rows.iter().find(|r| !r.edge_fill.is_empty()) {
                let fill: Vec<String> = r
                    .edge_fill
                    .iter()
                    .map(|v| format!("{:.0} %", 100.0 * v))
                    .collect();
                writeln!(
                    f,
                    "
{}: neighbour slots holding a real edge, per SA layer: {} (this scene; the edge products run over those only, and the GFLOP/s column counts what ran).",
                    m.model,
                    fill.join(" / ")
                )?;
            }
        }
        for m in &self.models {
            if let Some(t) = &m.torch {
                match &t.error {
                    None => writeln!(
                        f,
                        "\nPyTorch baseline of {}: {} (`tools/reference/bench_torch.py`, config {}, vectorised forward checked against the reference: max |Δq error| {:.1e}).",
                        m.model,
                        t.describe(),
                        t.config,
                        t.max_parity_error
                    )?,
                    Some(e) => writeln!(f, "\nPyTorch baseline of {}: not measured ({e}).", m.model)?,
                }
            }
        }
        for m in &self.models {
            if let Some(b) = &m.breakdown {
                writeln!(
                    f,
                    "\nTime per dispatch label, one batch-1 forward of {} (GPU timestamps; wall clock on the host):\n",
                    m.model
                )?;
                write!(f, "{b}")?;
            }
        }
        Ok(())
    }
}
