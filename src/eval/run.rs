//! `avoid eval` as a library call: load the problems, roll every one out
//! fully observed (and, when asked, through one randomised depth camera per
//! problem — the paper's Tables 1 and 2 on the same problems), judge them,
//! and write `eval.md`, `eval[-depth].json` and `problems[-depth].csv` into
//! the output folder. The CLI only parses and prints; Python and other
//! callers get the same files and the same tables.

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::eval::{evaluate, load_problems, report, Evaluation};
use crate::fsutil::write_atomic;
use crate::gpu::{Gpu, GpuInfo};
use crate::model::any::{ModelWeights, NetWeights};
use crate::observe::{robot_for, Observe};
use crate::perception::camera::CameraJitter;
use crate::robot::Robot;
use crate::rollout::{Rollout, RolloutMode};
use crate::scene::max_primitives;

/// What to evaluate and where the results go.
pub struct EvalRun<'a> {
    /// The arm (all 2048-point sets; the model's subset is taken here).
    pub robot: &'a Robot,
    pub weights: &'a ModelWeights,
    /// Where the weights came from (named in the reports).
    pub weights_path: &'a Path,
    /// Our problems.json, or an official .hdf5 / .h5 file.
    pub problems: &'a Path,
    /// Problems rolled out at once (clamped to the problem count).
    pub batch: usize,
    /// The output folder (made if missing).
    pub out: &'a Path,
    /// Seeds the obstacle points and the cameras, per problem.
    pub observation_seed: u64,
    /// Also the depth-camera observation.
    pub depth: bool,
}

/// One observation mode's result.
pub struct EvalTable {
    /// What the policy saw, in words.
    pub what: &'static str,
    pub evaluation: Evaluation,
    /// `### what` and the markdown report, as written to eval.md.
    pub markdown: String,
}

/// Runs the evaluation; `progress(what, done, total)` sees every batch.
pub fn run(
    gpu: &Gpu,
    run: &EvalRun,
    progress: &mut dyn FnMut(&str, usize, usize),
) -> Result<(Vec<EvalTable>, Vec<PathBuf>)> {
    let full = run.robot;
    let robot = robot_for(full, run.weights.robot_points())?;
    let set = load_problems(run.problems, full)?;
    let batch = run.batch.clamp(1, set.len().max(1));
    let net = run.weights.build(gpu, batch)?;
    let mut rollout = Rollout::new(
        gpu,
        net,
        &robot,
        RolloutMode::EVALUATION,
        max_primitives(&set),
    )?;
    let info = report::RunInfo {
        adapter: GpuInfo::of(gpu).summary(),
        model: format!("{}: {}", run.weights_path.display(), rollout.net.describe()),
        problems_source: run.problems.display().to_string(),
        steps: 70,
        batch,
    };
    let seed = run.observation_seed;
    let mut modes = vec![(
        "fully observed (points on the primitives)",
        "",
        Observe::FullyObserved { seed },
    )];
    if run.depth {
        modes.push((
            "partially observed (one randomised depth camera per problem, robot masked)",
            "-depth",
            Observe::Depth {
                seed,
                jitter: CameraJitter::default(),
            },
        ));
    }
    let (mut tables, mut written, mut md) = (Vec::new(), Vec::new(), String::new());
    for (what, suffix, how) in modes {
        let evaluation = evaluate(gpu, &mut rollout, &robot, &set, how, &mut |done, total| {
            progress(what, done, total)
        })?;
        let markdown = format!("### {what}\n\n{}\n", report::markdown(&info, &evaluation));
        md.push_str(&markdown);
        for (name, text) in [
            (
                format!("eval{suffix}.json"),
                report::json(&info, &evaluation),
            ),
            (format!("problems{suffix}.csv"), report::csv(&evaluation)),
        ] {
            let path = run.out.join(name);
            write_atomic(&path, text.as_bytes())?;
            written.push(path);
        }
        tables.push(EvalTable {
            what,
            evaluation,
            markdown,
        });
    }
    let path = run.out.join("eval.md");
    write_atomic(&path, md.as_bytes())?;
    written.push(path);
    Ok((tables, written))
}
