//! The PyTorch baseline of the benchmarks, measured in the same run on the
//! same CPU: `tools/reference/bench_torch.py` (vectorised forwards of both
//! models in plain PyTorch, checked against the reference before timing) is
//! run as a child process and its JSON read back. Python is never on the
//! path of the main job: only `avoid bench … --torch` starts it.

use std::path::Path;
use std::process::Command;

/// What one run of the script measured (or why it could not run).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct TorchRun {
    #[serde(default)]
    pub torch: String,
    #[serde(default)]
    pub threads: usize,
    #[serde(default)]
    pub model: String,
    #[serde(default)]
    pub config: String,
    #[serde(default)]
    pub rows: Vec<TorchRow>,
    #[serde(default)]
    pub max_parity_error: f64,
    #[serde(default)]
    pub train_batch: Option<usize>,
    #[serde(default)]
    pub train_ms: Option<f64>,
    #[serde(default)]
    pub train_note: Option<String>,
    /// Set when the script failed (no torch, a parity failure): the benchmark goes on.
    #[serde(default)]
    pub error: Option<String>,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct TorchRow {
    pub batch: usize,
    pub p50_ms: f64,
    #[serde(default)]
    pub p99_ms: f64,
}

/// What to ask the script for.
pub struct TorchRequest<'a> {
    pub script: &'a Path,
    /// `mpiformer` or `mpinets`.
    pub model: &'a str,
    /// `full` or `small` (the reference's config names).
    pub config: &'a str,
    pub batches: &'a [usize],
    pub reps: usize,
    pub threads: usize,
    /// Also one training step at this batch.
    pub train_batch: Option<usize>,
}

/// Runs the script; a failure is a `TorchRun` with `error` set, never an `Err`.
pub fn measure(req: &TorchRequest) -> TorchRun {
    let batches: Vec<String> = req.batches.iter().map(|b| b.to_string()).collect();
    let mut cmd = Command::new("python3");
    cmd.arg(req.script)
        .args(["--model", req.model, "--config", req.config])
        .args(["--batches", &batches.join(",")])
        .args(["--reps", &req.reps.to_string()])
        .args(["--threads", &req.threads.to_string()]);
    if let Some(b) = req.train_batch {
        cmd.args(["--train", "--train-batch", &b.to_string()]);
    }
    let failed = |why: String| TorchRun {
        model: req.model.to_string(),
        config: req.config.to_string(),
        error: Some(why),
        ..TorchRun::default()
    };
    let out = match cmd.output() {
        Ok(o) => o,
        Err(e) => return failed(format!("could not start python3: {e}")),
    };
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        return failed(format!(
            "{} exited with {}: {last}",
            req.script.display(),
            out.status
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    // The JSON object is the last line the script prints.
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(line)
        .unwrap_or_else(|e| failed(format!("unreadable output ({e}): {line}")))
}

impl TorchRun {
    /// p50 at `batch`, if measured.
    pub fn p50(&self, batch: usize) -> Option<f64> {
        self.rows
            .iter()
            .find(|r| r.batch == batch)
            .map(|r| r.p50_ms)
    }

    /// One line naming what ran: "PyTorch 2.x, 2 threads".
    pub fn describe(&self) -> String {
        format!(
            "PyTorch {} on the CPU, {} threads",
            self.torch, self.threads
        )
    }
}
