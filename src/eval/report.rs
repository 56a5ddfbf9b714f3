//! Writes an evaluation as a markdown table, JSON and a per-problem CSV.

use std::fmt::Write as _;

use crate::eval::{Evaluation, Summary};

/// What the numbers were measured on, for the report's header.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunInfo {
    pub adapter: String,
    pub model: String,
    pub problems_source: String,
    pub steps: usize,
    pub batch: usize,
}

fn pct(v: f64) -> String {
    format!("{v:.1} %")
}

/// The metrics table.
pub fn markdown(info: &RunInfo, e: &Evaluation) -> String {
    let s = e.summary();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Evaluation of {} on {} problems from {} ({} steps, batch {}) on {}.\n",
        info.model, s.problems, info.problems_source, info.steps, info.batch, info.adapter
    );
    let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or("–".to_string(), f);
    let rows: Vec<(&str, String)> = vec![
        (
            "SR — success, self-collision included (paper)",
            pct(s.success_rate),
        ),
        (
            "SCR — scene collisions among reaching paths (paper)",
            opt(s.scene_collision_rate_of_reached, &pct),
        ),
        (
            "RSR — reaching within 1 cm and 15° (paper)",
            pct(s.reaching_success_rate),
        ),
        (
            "collision rate over all problems (released code)",
            pct(s.collision_rate),
        ),
        (
            "success without the self check (released code)",
            pct(s.released_success_rate),
        ),
        ("self-collision rate", pct(s.self_collision_rate)),
        ("joint-limit violations", pct(s.joint_limit_violation_rate)),
        (
            "mean position error",
            format!("{:.2} cm", s.mean_position_error_cm),
        ),
        (
            "mean orientation error",
            format!("{:.2}°", s.mean_orientation_error_deg),
        ),
        (
            "mean closest approach to the target (paper's reaching error)",
            format!("{:.2} cm", s.mean_closest_position_cm),
        ),
        (
            "mean steps to reach (reaching problems)",
            opt(s.mean_steps_to_reach, &|v| format!("{v:.1}")),
        ),
        (
            "wall time per batched step",
            format!("{:.1} ms", e.ms_per_step()),
        ),
        (
            "policy steps per second (batch × steps / time)",
            format!("{:.1}", e.problem_steps_per_second()),
        ),
    ];
    out.push_str("| metric | value |\n|---|---:|\n");
    for (k, v) in rows {
        let _ = writeln!(out, "| {k} | {v} |");
    }
    out
}

#[derive(serde::Serialize)]
struct Json<'a> {
    info: &'a RunInfo,
    summary: Summary,
    ms_per_step: f64,
    problem_steps_per_second: f64,
    problems: &'a [crate::eval::ProblemResult],
}

pub fn json(info: &RunInfo, e: &Evaluation) -> String {
    serde_json::to_string_pretty(&Json {
        info,
        summary: e.summary(),
        ms_per_step: e.ms_per_step(),
        problem_steps_per_second: e.problem_steps_per_second(),
        problems: &e.results,
    })
    .expect("plain data serialises")
}

/// One row per problem.
pub fn csv(e: &Evaluation) -> String {
    let mut out = String::from(
        "index,reached,reached_at,scene_collision,self_collision,success,joint_limit_violation,position_error_cm,orientation_error_deg,states,closest_position_cm\n",
    );
    for r in &e.results {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{:.4},{:.4},{},{:.4}",
            r.index,
            r.reached(),
            r.reached_at.map_or(String::new(), |t| t.to_string()),
            r.scene_collision,
            r.self_collision,
            r.success(),
            r.joint_limit_violation,
            r.position_error_cm,
            r.orientation_error_deg,
            r.states,
            r.closest_position_cm
        );
    }
    out
}
