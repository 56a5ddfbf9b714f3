//! The PyTorch baseline of the benchmarks, measured in the same run on the
//! same CPU: `tools/reference/bench_torch.py` (vectorised forwards of both
//! models in plain PyTorch, checked against the reference before timing) is
//! run as a child process and its JSON read back. Python is never on the
//! path of the main job: only `avoid bench … --torch` starts it.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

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
    /// With interleaved samples (`TorchServer`): the median, lowest and
    /// highest of PyTorch's time over ours, rep by rep.
    #[serde(default)]
    pub paired_ratio: Option<PairedRatio>,
}

#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
pub struct PairedRatio {
    pub median: f64,
    pub min: f64,
    pub max: f64,
    pub pairs: usize,
}

impl PairedRatio {
    /// Of (ours ms, theirs ms) pairs: theirs / ours, rep by rep; None if empty.
    pub fn of(pairs: &[(f64, f64)]) -> Option<Self> {
        let mut ratios: Vec<f64> = pairs.iter().map(|p| p.1 / p.0).collect();
        ratios.sort_by(f64::total_cmp);
        Some(PairedRatio {
            median: percentile(&ratios, 0.5)?,
            min: *ratios.first()?,
            max: *ratios.last()?,
            pairs: ratios.len(),
        })
    }
}

impl std::fmt::Display for PairedRatio {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.2}× ({:.2}–{:.2} over {} pairs)",
            self.median, self.min, self.max, self.pairs
        )
    }
}

/// The value at share `p` of a sorted slice (nearest rank); None if empty.
fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[(last as f64 * p).round() as usize])
}

impl TorchRow {
    /// The row of interleaved samples: `pairs` holds (ours ms, PyTorch ms).
    pub fn from_pairs(batch: usize, pairs: &[(f64, f64)]) -> Option<Self> {
        let mut torch: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        torch.sort_by(f64::total_cmp);
        Some(TorchRow {
            batch,
            p50_ms: percentile(&torch, 0.5)?,
            p99_ms: percentile(&torch, 0.99)?,
            paired_ratio: PairedRatio::of(pairs),
        })
    }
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
    /// The row at `batch`, if measured.
    pub fn row(&self, batch: usize) -> Option<&TorchRow> {
        self.rows.iter().find(|r| r.batch == batch)
    }

    /// p50 at `batch`, if measured.
    pub fn p50(&self, batch: usize) -> Option<f64> {
        self.row(batch).map(|r| r.p50_ms)
    }

    /// One line naming what ran: "PyTorch 2.x, 2 threads".
    pub fn describe(&self) -> String {
        format!(
            "PyTorch {} on the CPU, {} threads",
            self.torch, self.threads
        )
    }
}

/// The script in `--serve` mode: one PyTorch forward per request, so that a
/// benchmark can interleave its repetitions with PyTorch's and compare paired
/// samples taken seconds apart (this VM's speed drifts by tens of per cent
/// within a minute; back-to-back blocks of repetitions do not share it).
pub struct TorchServer {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// The header the script printed: version, threads, parity error.
    pub header: TorchRun,
}

impl TorchServer {
    /// Starts the script and waits for its self-check; the error says why it
    /// could not (no python3, no torch, a parity failure).
    pub fn start(
        script: &Path,
        model: &str,
        config: &str,
        threads: usize,
    ) -> std::result::Result<Self, String> {
        let mut child = Command::new("python3")
            .arg(script)
            .args(["--model", model, "--config", config, "--serve"])
            .args(["--threads", &threads.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("could not start python3: {e}"))?;
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let mut server = TorchServer {
            child,
            stdin,
            stdout,
            header: TorchRun::default(),
        };
        let line = server.read_line(script)?;
        server.header =
            serde_json::from_str(&line).map_err(|e| format!("unreadable header ({e}): {line}"))?;
        Ok(server)
    }

    /// One timed forward at `batch` (the first at a batch is preceded by an
    /// untimed warm-up), in milliseconds.
    pub fn forward_ms(&mut self, batch: usize) -> std::result::Result<f64, String> {
        writeln!(self.stdin, "forward {batch}")
            .and_then(|_| self.stdin.flush())
            .map_err(|e| format!("PyTorch server gone: {e}"))?;
        let line = self.read_line(Path::new("the PyTorch server"))?;
        #[derive(serde::Deserialize)]
        struct Answer {
            ms: Option<f64>,
            error: Option<String>,
        }
        let a: Answer =
            serde_json::from_str(&line).map_err(|e| format!("unreadable answer ({e}): {line}"))?;
        match (a.ms, a.error) {
            (Some(ms), None) => Ok(ms),
            (_, e) => Err(e.unwrap_or_else(|| format!("no time in {line}"))),
        }
    }

    /// The next line on stdout; at EOF, the last line of stderr as the reason.
    fn read_line(&mut self, what: &Path) -> std::result::Result<String, String> {
        let mut line = String::new();
        match self.stdout.read_line(&mut line) {
            Ok(n) if n > 0 => Ok(line.trim().to_string()),
            _ => {
                let status = self.child.wait().ok();
                let mut err = String::new();
                if let Some(mut e) = self.child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                let last = err
                    .lines()
                    .rev()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("");
                Err(format!(
                    "{} exited ({}): {last}",
                    what.display(),
                    status.map_or("unknown status".into(), |s| s.to_string())
                ))
            }
        }
    }
}

impl Drop for TorchServer {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_ratios_are_taken_rep_by_rep_not_from_the_medians() {
        // Ratios 5, 1.5, 2: their median is 2, while the medians' ratio
        // (50 / 20) would say 2.5.
        let pairs = [(10.0, 50.0), (20.0, 30.0), (30.0, 60.0)];
        let p = PairedRatio::of(&pairs).unwrap();
        assert_eq!((p.median, p.min, p.max, p.pairs), (2.0, 1.5, 5.0, 3));
        let row = TorchRow::from_pairs(1, &pairs).unwrap();
        assert_eq!(row.p50_ms, 50.0);
        assert!(PairedRatio::of(&[]).is_none());
        assert!(TorchRow::from_pairs(1, &[]).is_none());
    }
}
