//! Benchmarks that print markdown tables and write JSON; shared by the
//! `avoid bench` command and `cargo bench`. A benchmark never fails a build.

pub mod estimate;
pub mod fuzz;
pub mod gemm;
pub mod hz;
pub mod kinematics;
pub mod peaks;
pub mod perception;
pub mod plan;
pub mod policy;
pub mod rollout;
pub mod soak;
pub mod torch;
pub mod train;

use std::time::{Duration, Instant};

use crate::error::Result;
use crate::gpu::{Gpu, ProfileReport, Profiler, Recorder};

/// Median of a set of durations (the mean is skewed by a contended machine).
pub fn median(times: &mut [Duration]) -> Duration {
    if times.is_empty() {
        return Duration::ZERO;
    }
    times.sort();
    times[times.len() / 2]
}

/// What timing a recorded step gave: wall time of record + submit + wait, and
/// the profiler's report of each run when one was attached.
pub struct StepTimes {
    pub wall_s: f64,
    pub reports: Vec<ProfileReport>,
}

impl StepTimes {
    fn median_of(&self, f: impl Fn(&ProfileReport) -> f64) -> Option<f64> {
        let mut v: Vec<Duration> = self
            .reports
            .iter()
            .map(|r| Duration::from_secs_f64(f(r).max(0.0) / 1e9))
            .collect();
        (!v.is_empty()).then(|| median(&mut v).as_secs_f64())
    }
    /// Median GPU time of the whole step (timestamp queries).
    pub fn kernel_s(&self) -> Option<f64> {
        self.median_of(|r| r.total_ns())
    }
    /// Median GPU time of the dispatches labelled `label`.
    pub fn label_s(&self, label: &str) -> Option<f64> {
        self.median_of(|r| r.get(label).map_or(0.0, |e| e.total_ns))
    }
}

/// Runs the step `record` describes once to warm up (lavapipe compiles
/// pipelines at their first dispatch), then `reps` times.
pub fn time_step(
    gpu: &Gpu,
    reps: usize,
    mut profiler: Option<&mut Profiler>,
    record: &dyn Fn(&mut Recorder),
) -> Result<StepTimes> {
    let mut warm = Recorder::new(gpu, "warm-up");
    record(&mut warm);
    warm.run()?;
    let (mut walls, mut reports) = (Vec::new(), Vec::new());
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let mut rec = match profiler.as_deref_mut() {
            Some(p) => Recorder::profiled(gpu, "benchmark step", p),
            None => Recorder::new(gpu, "benchmark step"),
        };
        record(&mut rec);
        rec.run()?;
        walls.push(t.elapsed());
        if let Some(p) = profiler.as_deref() {
            reports.push(p.report(gpu)?);
        }
    }
    Ok(StepTimes {
        wall_s: median(&mut walls).as_secs_f64(),
        reports,
    })
}

/// Median seconds of `reps` calls of `f`.
pub fn time_cpu(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<Duration> = (0..reps.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    median(&mut times).as_secs_f64()
}
