//! `avoid bench plan`: each planner with the full post-processing on fixed
//! cubby and tabletop problem sets, one core: planning success, median and
//! p95 time per problem (plan + corner cutting + shortcut pass + both
//! smoothings), the share of problems whose two trajectories are accepted,
//! their mean length, and validity checks per second; then `avoid gen` end
//! to end on all cores: problems per hour.

use std::fmt;
use std::time::Instant;

use crate::error::Result;
use crate::plan::expert::{plan_path, trajectory, ExpertOptions, Planner};
use crate::plan::gen::{self, GenOptions};
use crate::plan::validity::{Validity, PLANNING_BUFFER_M};
use crate::robot::Robot;
use crate::scene::env::{generate_set, EnvKind, EnvOptions};
use rand::SeedableRng;

#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    pub env: String,
    pub planner: String,
    pub problems: usize,
    /// Problems with a planned path.
    pub success_rate: f64,
    /// Problems whose forward and reversed trajectories were both accepted.
    pub accepted_rate: f64,
    pub median_ms: Option<f64>,
    pub p95_ms: Option<f64>,
    pub median_plan_ms: Option<f64>,
    pub mean_samples: Option<f64>,
    pub checks_per_s: f64,
}

/// `avoid gen` end to end on this machine (all cores, official set size).
#[derive(Clone, Debug, serde::Serialize)]
pub struct GenRow {
    pub env: String,
    pub scenes: usize,
    pub pairs: usize,
    pub problems: usize,
    pub seconds: f64,
    pub problems_per_hour: f64,
    pub threads: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// `Robot::describe`.
    pub robot: String,
    pub rows: Vec<Row>,
    pub gen: Vec<GenRow>,
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * p).round() as usize])
}

fn bench_one(
    robot: &Robot,
    env: EnvKind,
    set: &[crate::scene::Problem],
    planner: Planner,
    progress: &mut impl FnMut(&str),
) -> Row {
    let opts = ExpertOptions {
        planner,
        ..ExpertOptions::default()
    };
    let (mut total, mut planning, mut samples) = (Vec::new(), Vec::new(), Vec::new());
    let (mut accepted, mut checks, mut check_s) = (0usize, 0u64, 0.0);
    for (i, p) in set.iter().enumerate() {
        progress(&format!("{env} {planner} {}/{}", i + 1, set.len()));
        let v = Validity::new(robot, &p.obstacles, PLANNING_BUFFER_M);
        let goal = p
            .goal
            .as_ref()
            .expect("generated problems carry their goal");
        let t = Instant::now();
        if let Some(path) = plan_path(&v, &p.start, goal, &opts, i as u64) {
            planning.push(t.elapsed().as_secs_f64() * 1e3);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i as u64);
            let reversed: Vec<Vec<f64>> = path.iter().rev().cloned().collect();
            let both = [&path, &reversed].map(|p| trajectory(&v, p, &opts, &mut rng));
            total.push(t.elapsed().as_secs_f64() * 1e3);
            if let [Ok(a), Ok(b)] = &both {
                accepted += 1;
                samples.extend([a.len() as f64, b.len() as f64]);
            }
        }
        check_s += t.elapsed().as_secs_f64();
        checks += v.checks.get();
    }
    total.sort_by(f64::total_cmp);
    planning.sort_by(f64::total_cmp);
    let n = set.len().max(1) as f64;
    Row {
        env: env.to_string(),
        planner: planner.to_string(),
        problems: set.len(),
        success_rate: 100.0 * planning.len() as f64 / n,
        accepted_rate: 100.0 * accepted as f64 / n,
        median_ms: percentile(&total, 0.5),
        p95_ms: percentile(&total, 0.95),
        median_plan_ms: percentile(&planning, 0.5),
        mean_samples: (!samples.is_empty())
            .then(|| samples.iter().sum::<f64>() / samples.len() as f64),
        checks_per_s: checks as f64 / check_s.max(1e-12),
    }
}

fn bench_gen(robot: &Robot, env: EnvKind, scenes: u64) -> Result<GenRow> {
    let dir = std::env::temp_dir().join(format!("avoid-bench-gen-{env}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let s = gen::run(robot, &GenOptions::new(env, scenes, 103), &dir, &|_, _| {})?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(GenRow {
        env: env.to_string(),
        scenes: s.scenes,
        pairs: s.counts.pairs,
        problems: s.counts.problems,
        seconds: s.seconds,
        problems_per_hour: s.problems_per_hour,
        threads: rayon::current_num_threads(),
    })
}

/// `problems` per environment for each planner, then `gen_scenes` scenes
/// per environment through `avoid gen`.
pub fn run(
    robot: &Robot,
    problems: usize,
    planners: &[Planner],
    gen_scenes: u64,
    mut progress: impl FnMut(&str),
) -> Result<Report> {
    let (mut rows, mut gens) = (Vec::new(), Vec::new());
    for (env, seed) in [(EnvKind::Cubby, 101), (EnvKind::Tabletop, 102)] {
        progress(&format!("{env} problems"));
        let set = generate_set(&robot, env, seed, problems, &EnvOptions::default(), &|| {})?;
        for &planner in planners {
            rows.push(bench_one(&robot, env, &set, planner, &mut progress));
        }
    }
    if gen_scenes > 0 {
        for env in [EnvKind::Cubby, EnvKind::Tabletop] {
            progress(&format!("avoid gen: {gen_scenes} {env} scenes"));
            gens.push(bench_gen(&robot, env, gen_scenes)?);
        }
    }
    Ok(Report {
        robot: robot.describe(),
        rows,
        gen: gens,
    })
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}; one core, generated problems (start → goal configuration); time = plan + \
             corner cutting + shortcut pass + forward and reversed smoothing.\n",
            self.robot
        )?;
        writeln!(
            f,
            "| env | planner | problems | planned | accepted | median ms | p95 ms | median plan ms | mean samples | validity checks/s |"
        )?;
        writeln!(f, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")?;
        let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.1}"));
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {} | {} | {:.1} % | {:.1} % | {} | {} | {} | {} | {:.0} |",
                r.env,
                r.planner,
                r.problems,
                r.success_rate,
                r.accepted_rate,
                ms(r.median_ms),
                ms(r.p95_ms),
                ms(r.median_plan_ms),
                ms(r.mean_samples),
                r.checks_per_s
            )?;
        }
        if !self.gen.is_empty() {
            writeln!(
                f,
                "\n`avoid gen` end to end (RRT* + post-processing, 7 candidates per set):\n"
            )?;
            writeln!(
                f,
                "| env | scenes | pairs | problems | s | problems/hour | threads |"
            )?;
            writeln!(f, "|---|---:|---:|---:|---:|---:|---:|")?;
            for g in &self.gen {
                writeln!(
                    f,
                    "| {} | {} | {} | {} | {:.1} | {:.0} | {} |",
                    g.env, g.scenes, g.pairs, g.problems, g.seconds, g.problems_per_hour, g.threads
                )?;
            }
        }
        Ok(())
    }
}
