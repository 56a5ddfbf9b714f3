//! A PyTorch reference fixture (`tools/reference/mpiformer_reference.py` or
//! `mpinets_reference.py`, any `--config`, `--full` included) through our
//! forward on this adapter: Δq̃ against the reference's. The cargo parity
//! tests compare every stage of the committed small fixtures; on a new GPU
//! this checks the paper-size models end to end.

use std::fmt;

use crate::gpu::{Gpu, Recorder};
use crate::model::mpiformer::MpiFormer;
use crate::model::mpinets::MpiNets;
use crate::testing::Fixture;

/// |ours − PyTorch| ≤ ABS + REL · |PyTorch| per element of Δq̃ (the cargo
/// tests hold the small fixtures to 1e-5; a GPU's own exp, erf and FMAs over
/// the paper's eight layers get ten times that).
pub const ABS: f64 = 1e-4;
pub const REL: f64 = 1e-4;

#[derive(Clone, Debug)]
pub struct ParityRow {
    pub fixture: String,
    pub model: String,
    pub batch: usize,
    /// max |ours − PyTorch| / (ABS + REL · |PyTorch|): ≤ 1 passes.
    pub worst: f64,
    pub max_abs: f64,
    pub error: Option<String>,
}

impl ParityRow {
    pub fn passes(&self) -> bool {
        self.error.is_none() && self.worst <= 1.0
    }
}

/// Δq̃ of both model kinds, chosen by the fixture's inputs.
fn forward(gpu: &Gpu, f: &Fixture) -> crate::Result<(String, usize, Vec<f32>)> {
    let st = f.st();
    if st.tensor("point_cloud").is_ok() {
        let w = f.weights();
        let (shape, cloud) = f.f32("point_cloud");
        let (_, labels) = f.f32("point_cloud_labels");
        let (batch, n) = (shape[0], shape[1]);
        let model = MpiFormer::new(gpu, &w, batch)?;
        let cloud4: Vec<f32> = (0..batch * n)
            .flat_map(|i| [cloud[3 * i], cloud[3 * i + 1], cloud[3 * i + 2], labels[i]])
            .collect();
        gpu.write(&model.cloud, &cloud4)?;
        gpu.write(&model.q, &f.f32("q").1)?;
        let mut rec = Recorder::new(gpu, "parity: MπFormer");
        model.record(&mut rec)?;
        rec.run()?;
        let c = &w.config;
        let name = format!(
            "MπFormer d {}, {} layers, {} points",
            c.d_model,
            c.n_layers,
            c.points()
        );
        Ok((name, batch, gpu.read(&model.delta)?))
    } else {
        let w = f.mpinets_weights();
        let xyz = f.f32("xyz").1;
        let batch = xyz.len() / (w.config.points() * 4);
        let model = MpiNets::new(gpu, &w, batch)?;
        gpu.write(&model.cloud, &xyz)?;
        gpu.write(&model.q, &f.f32("q").1)?;
        let mut rec = Recorder::new(gpu, "parity: MπNets");
        model.record(&mut rec)?;
        rec.run()?;
        let name = format!("MπNets {} points", w.config.points());
        Ok((name, batch, gpu.read(&model.delta)?))
    }
}

/// The committed small fixtures of both models (`testing`).
pub use crate::testing::COMMITTED_FIXTURES as COMMITTED;

fn failed(fixture: String, error: String) -> ParityRow {
    ParityRow {
        fixture,
        model: "?".into(),
        batch: 0,
        worst: f64::INFINITY,
        max_abs: f64::INFINITY,
        error: Some(error),
    }
}

/// Checks one fixture file (see [`check`]).
pub fn check_file(gpu: &Gpu, path: &std::path::Path) -> ParityRow {
    match std::fs::read(path) {
        Ok(bytes) => check(gpu, &path.display().to_string(), bytes),
        Err(e) => failed(path.display().to_string(), format!("reading it: {e}")),
    }
}

/// Checks one fixture; whatever goes wrong (bytes that are not a reference
/// fixture included) becomes the row's error.
pub fn check(gpu: &Gpu, name: &str, bytes: Vec<u8>) -> ParityRow {
    let mut row = failed(name.to_string(), String::new());
    row.error = None;
    if let Err(e) = safetensors::SafeTensors::deserialize(&bytes) {
        row.error = Some(format!("not a safetensors file: {e}"));
        return row;
    }
    let fixture = Fixture { bytes };
    // The fixture helpers are the tests' and panic on a missing tensor: a
    // file that lacks one is reported, not a crash.
    let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        forward(gpu, &fixture)
            .map(|(model, batch, ours)| (model, batch, ours, fixture.f32("stage.delta_q").1))
    }));
    match ran {
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            row.error = Some(format!("not a reference fixture ({why})"));
        }
        Ok(Err(e)) => row.error = Some(e.to_string()),
        Ok(Ok((model, batch, ours, want))) => {
            row.model = model;
            row.batch = batch;
            if ours.len() != want.len() {
                row.error = Some(format!(
                    "Δq̃ has {} values, the reference {}",
                    ours.len(),
                    want.len()
                ));
                return row;
            }
            let (mut worst, mut max_abs) = (0.0f64, 0.0f64);
            for (&o, &w) in ours.iter().zip(&want) {
                let d = (o as f64 - w as f64).abs();
                let d = if d.is_nan() { f64::INFINITY } else { d };
                max_abs = max_abs.max(d);
                worst = worst.max(d / (ABS + REL * (w as f64).abs()));
            }
            row.worst = worst;
            row.max_abs = max_abs;
        }
    }
    row
}

impl fmt::Display for ParityRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let result = match (&self.error, self.passes()) {
            (Some(e), _) => format!("**FAIL**: {e}"),
            (None, true) => "pass".into(),
            (None, false) => "**FAIL**".into(),
        };
        write!(
            f,
            "| {} | {} | {} | {:.2e} | {:.3} | {result} |",
            self.fixture, self.model, self.batch, self.max_abs, self.worst
        )
    }
}
