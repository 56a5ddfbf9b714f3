//! `avoid bench plan`: RRT-Connect + the shortcut pass on fixed cubby and
//! tabletop problem sets, one core: success rate, median and p95 time per
//! problem, validity checks per second.

use std::fmt;
use std::time::Instant;

use crate::error::Result;
use crate::plan::shortcut::shortcut;
use crate::plan::validity::{Validity, PLANNING_BUFFER_M};
use crate::plan::{rrt_connect, RrtOptions};
use crate::robot::Robot;
use crate::scene::env::{generate_set, EnvKind, EnvOptions};

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub env: String,
    pub problems: usize,
    pub success_rate: f64,
    pub median_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    pub checks_per_s: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub planner: String,
    pub rows: Vec<Row>,
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * p).round() as usize])
}

pub fn run(problems: usize, mut progress: impl FnMut(&str)) -> Result<Report> {
    let robot = Robot::panda()?;
    let mut rows = Vec::new();
    for (env, seed) in [(EnvKind::Cubby, 101), (EnvKind::Tabletop, 102)] {
        progress(&format!("{env} problems"));
        let set = generate_set(&robot, env, seed, problems, &EnvOptions::default(), &|| {})?;
        let (mut times, mut checks, mut check_s) = (Vec::new(), 0u64, 0.0);
        for (i, p) in set.iter().enumerate() {
            progress(&format!("{env} {}/{}", i + 1, set.len()));
            let v = Validity::new(&robot, &p.obstacles, PLANNING_BUFFER_M);
            let goal = p
                .goal
                .as_ref()
                .expect("generated problems carry their goal");
            let t = Instant::now();
            let opts = RrtOptions {
                seed: i as u64,
                ..RrtOptions::default()
            };
            if let Some(plan) = rrt_connect(&v, &p.start, goal, &opts) {
                shortcut(&v, &plan.path, i as u64);
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            check_s += t.elapsed().as_secs_f64();
            checks += v.checks.get();
        }
        times.sort_by(f64::total_cmp);
        rows.push(Row {
            env: env.to_string(),
            problems: set.len(),
            success_rate: 100.0 * times.len() as f64 / set.len().max(1) as f64,
            median_ms: percentile(&times, 0.5),
            p95_ms: percentile(&times, 0.95),
            checks_per_s: checks as f64 / check_s.max(1e-12),
        });
    }
    Ok(Report {
        planner: "RRT-Connect (range 0.5 rad, motion checks every 0.05 rad) + the shortcut pass"
            .into(),
        rows,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}, one core, generated problems (start → goal configuration).\n",
            self.planner
        )?;
        writeln!(
            f,
            "| env | problems | success | median ms | p95 ms | validity checks/s |"
        )?;
        writeln!(f, "|---|---:|---:|---:|---:|---:|")?;
        let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.1}"));
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {} | {:.1} % | {} | {} | {:.0} |",
                r.env,
                r.problems,
                r.success_rate,
                ms(r.median_ms),
                ms(r.p95_ms),
                r.checks_per_s
            )?;
        }
        Ok(())
    }
}
