//! `avoid bench soak`: the control loop held for minutes. A policy steps at
//! a fixed rate on a changing observation — the arm follows its own output
//! through a rotation of cubby and tabletop problems, the obstacle points
//! redrawn every step — and the report gives the step latency's p50 / p99 /
//! p99.9 / max, the deadlines missed, and the process's resident memory and
//! the GPU memory created during the run (goal: no growth, no missed
//! deadline at the rate the adapter sustains).

use std::fmt;
use std::time::{Duration, Instant};

use rand::SeedableRng;

use crate::error::Result;
use crate::gpu::{counters, Gpu};
use crate::model::any::ModelWeights;
use crate::policy::{Observation, Policy};
use crate::robot::Robot;
use crate::scene::env::{generate, EnvKind, EnvOptions};
use crate::scene::Problem;

pub struct Options {
    pub duration: Duration,
    /// Steps per second; `None`: half the rate a warm-up sustains.
    pub hz: Option<f64>,
    /// Policy steps before a rollout moves on to the next problem.
    pub steps_per_problem: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub adapter: String,
    pub model: String,
    pub hz: f64,
    /// Whether `hz` was measured (a warm-up's p50 × 2) or given.
    pub hz_measured: bool,
    pub seconds: f64,
    pub steps: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
    /// Steps whose latency exceeded the period.
    pub missed: usize,
    pub problems_started: usize,
    /// Resident memory (MiB) after the warm-up and at the end (Linux).
    pub rss_start_mib: Option<f64>,
    pub rss_end_mib: Option<f64>,
    /// GPU (or host-device) memory created by the timed steps.
    pub device_bytes_created: u64,
}

/// The process's resident set (Linux `/proc/self/statm`; `None` elsewhere).
pub fn resident_mib() -> Option<f64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: f64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096.0 / (1024.0 * 1024.0))
}

/// The problems the loop cycles through: cubby and tabletop, seeded.
fn problems(robot: &Robot) -> Result<Vec<Problem>> {
    let opts = EnvOptions {
        ik_retries: 200,
        ..EnvOptions::default()
    };
    (0..4)
        .map(|i| {
            let kind = if i % 2 == 0 {
                EnvKind::Cubby
            } else {
                EnvKind::Tabletop
            };
            generate(robot, kind, 77, i / 2, &opts)
        })
        .collect()
}

/// `progress(seconds done)` is called after every step.
pub fn run(
    gpu: &Gpu,
    weights: &ModelWeights,
    model: &str,
    opts: &Options,
    progress: impl Fn(f64),
) -> Result<Report> {
    use crate::model::any::NetWeights;
    let robot = crate::observe::robot_for(&Robot::panda()?, weights.robot_points())?;
    let problems = problems(&robot)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = weights.obstacle_points();
    let mut policy = Policy::new(gpu, weights, &robot, 1)?;
    let mut which = 0;
    let mut q = problems[0].start.clone();
    let mut in_problem = 0;
    let mut started = 1;
    // One step of the loop; returns its latency (the redraw of the points,
    // the perception's work, is outside it).
    let mut step = |q: &mut Vec<f64>,
                    which: &mut usize,
                    in_problem: &mut usize,
                    started: &mut usize|
     -> Result<Duration> {
        let p = &problems[*which];
        let points = p.obstacles.surface_points(n, &mut rng)?;
        let t = Instant::now();
        let out = policy.step(
            gpu,
            &[Observation {
                q,
                target: p.target.matrix(),
                obstacle_points: &points,
            }],
        )?;
        let took = t.elapsed();
        *q = out[0].next_q.clone();
        *in_problem += 1;
        if *in_problem == opts.steps_per_problem {
            *which = (*which + 1) % problems.len();
            *q = problems[*which].start.clone();
            *in_problem = 0;
            *started += 1;
        }
        Ok(took)
    };
    let mut warm = Vec::new();
    for _ in 0..10 {
        warm.push(step(&mut q, &mut which, &mut in_problem, &mut started)?);
    }
    let (hz, hz_measured) = match opts.hz {
        Some(hz) => (hz, false),
        None => (0.5 / crate::bench::median(&mut warm).as_secs_f64(), true),
    };
    let period = Duration::from_secs_f64(1.0 / hz);
    let rss_start_mib = resident_mib();
    let before = counters::snapshot();
    let start = Instant::now();
    let mut next_tick = start;
    let mut times = Vec::new();
    while start.elapsed() < opts.duration {
        times.push(step(&mut q, &mut which, &mut in_problem, &mut started)?);
        progress(start.elapsed().as_secs_f64());
        next_tick += period;
        match next_tick.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            // Late: the next step starts now, not in a burst to catch up.
            None => next_tick = Instant::now(),
        }
    }
    let device_bytes_created = (counters::snapshot() - before).bytes_allocated;
    let seconds = start.elapsed().as_secs_f64();
    let missed = times.iter().filter(|t| **t > period).count();
    times.sort();
    let ms = |q: f64| {
        let i = ((times.len() as f64 * q) as usize).min(times.len().saturating_sub(1));
        times.get(i).map_or(0.0, |d| d.as_secs_f64() * 1e3)
    };
    Ok(Report {
        adapter: gpu.adapter_info().name,
        model: model.into(),
        hz,
        hz_measured,
        seconds,
        steps: times.len(),
        p50_ms: ms(0.5),
        p99_ms: ms(0.99),
        p999_ms: ms(0.999),
        max_ms: times.last().map_or(0.0, |d| d.as_secs_f64() * 1e3),
        missed,
        problems_started: started,
        rss_start_mib,
        rss_end_mib: resident_mib(),
        device_bytes_created,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mib = |m: Option<f64>| m.map_or("–".to_string(), |m| format!("{m:.1} MiB"));
        writeln!(
            f,
            "Soak: {} on {}, {:.0} s at {:.1} Hz{}",
            self.model,
            self.adapter,
            self.seconds,
            self.hz,
            if self.hz_measured {
                " (half the warm-up's rate)"
            } else {
                ""
            }
        )?;
        writeln!(f)?;
        writeln!(f, "| steps | p50 | p99 | p99.9 | max | missed deadlines | problems | RSS start → end | device memory created |")?;
        writeln!(f, "|---:|---:|---:|---:|---:|---:|---:|---|---:|")?;
        writeln!(
            f,
            "| {} | {:.2} ms | {:.2} ms | {:.2} ms | {:.2} ms | {} ({:.2} %) | {} | {} → {} | {} B |",
            self.steps,
            self.p50_ms,
            self.p99_ms,
            self.p999_ms,
            self.max_ms,
            self.missed,
            100.0 * self.missed as f64 / self.steps.max(1) as f64,
            self.problems_started,
            mib(self.rss_start_mib),
            mib(self.rss_end_mib),
            self.device_bytes_created
        )
    }
}
