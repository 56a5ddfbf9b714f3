//! `avoid bench hz`: MπFormer and MπNets side by side in one run on one
//! adapter, the paper's configs (or the small ones), the same observations:
//! step latency p50 / p99 at batch 1 (and Hz), throughput at larger batches,
//! each workspace's GPU memory, a per-dispatch breakdown of one batch-1
//! forward of each, the MπFormer/MπNets time ratio, and the paper's figures
//! (33 Hz vs 150 Hz on an RTX 4090) as a reference row.

use std::fmt;

use crate::bench::policy::{measure, BenchScene, Row};
use crate::error::Result;
use crate::gpu::{Gpu, GpuInfo, ProfileReport};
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
}

impl Options {
    /// The paper's two models.
    pub fn paper(reps: usize, batches: Vec<usize>) -> Self {
        Options {
            reps,
            batches,
            former: MpiFormerConfig::default(),
            nets: MpiNetsConfig::default(),
        }
    }

    /// Small models on the same robot point sets (2048 / 128), for quick runs.
    pub fn small(reps: usize, batches: Vec<usize>) -> Self {
        Options {
            reps,
            batches,
            former: MpiFormerConfig::small_on_robot(),
            nets: MpiNetsConfig::small_on_robot(),
        }
    }
}

pub fn run(gpu: &Gpu, opts: &Options, mut progress: impl FnMut(&str)) -> Result<Report> {
    let mut rng = crate::testing::rng(8);
    let former = MpiFormerWeights::random(opts.former.clone(), &mut rng)?;
    let nets = MpiNetsWeights::random(opts.nets.clone(), &mut rng)?;
    // The same observation for both: MπNets' obstacle count is its own config's.
    let c = &opts.former;
    let models: [(String, &dyn NetWeights, usize); 2] = [
        (
            format!(
                "MπFormer (d {}, {} layers, {} points)",
                c.d_model,
                c.n_layers,
                c.points()
            ),
            &former,
            c.obstacle_points,
        ),
        (
            format!(
                "MπNets ({} points, fc {:?})",
                opts.nets.points(),
                opts.nets.fc
            ),
            &nets,
            opts.nets.obstacle_points,
        ),
    ];
    let mut out = Vec::new();
    for (name, weights, obstacle_points) in models {
        let scene = BenchScene::new(obstacle_points)?;
        let mut rows = Vec::new();
        let mut breakdown = None;
        for &batch in &opts.batches {
            progress(&format!("{name}, B = {batch}"));
            let (row, profile) = measure(gpu, weights, &scene, batch, opts.reps, batch == 1);
            rows.push(row);
            breakdown = breakdown.or(profile);
        }
        out.push(ModelRows {
            model: name,
            rows,
            breakdown,
        });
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
        writeln!(f, "| model | batch | p50 ms | p99 ms | Hz (B = 1) / steps/s | workspace MiB | dispatches |")?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|---:|")?;
        for m in &self.models {
            for r in &m.rows {
                match (&r.error, r.p50_ms, r.p99_ms, r.steps_per_s) {
                    (None, Some(p50), Some(p99), Some(sps)) => writeln!(
                        f,
                        "| {} | {} | {:.2} | {:.2} | {:.1} | {:.1} | {} |",
                        m.model,
                        r.batch,
                        p50,
                        p99,
                        sps,
                        r.workspace_bytes as f64 / (1 << 20) as f64,
                        r.dispatches
                    )?,
                    (e, ..) => writeln!(
                        f,
                        "| {} | {} | – | – | – | – | – |\n\n({}: {})\n",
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
            if let Some(b) = &m.breakdown {
                writeln!(
                    f,
                    "\nGPU time per dispatch label, one batch-1 forward of {}:\n",
                    m.model
                )?;
                write!(f, "{b}")?;
            }
        }
        Ok(())
    }
}
