//! Rollouts, evaluation and training from Python: the library's own
//! runners, with the GIL released while they work and Ctrl-C honoured
//! where the library can stop cleanly (training finishes its step and
//! writes a checkpoint, then KeyboardInterrupt is raised).

use std::sync::atomic::{AtomicBool, Ordering};

use avoid_everything::eval::{evaluate as rust_evaluate, report, Evaluation};
use avoid_everything::gpu::GpuInfo;
use avoid_everything::model::any::NetWeights;
use avoid_everything::observe::Observe;
use avoid_everything::perception::camera::CameraJitter;
use avoid_everything::rollout::{Rollout, RolloutMode};
use avoid_everything::scene::{max_primitives, Problem as RustProblem};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::new_array;
use crate::errors::{invalid, IntoPy};
use crate::policy::Policy;
use crate::scene::{rust_problems, Problem};

/// Rolls `problems` out with `policy` for `steps` steps, `batch` at a time.
fn roll(
    py: Python<'_>,
    policy: &Policy,
    problems: &[RustProblem],
    (batch, steps): (usize, usize),
    how: Observe,
) -> PyResult<Evaluation> {
    if problems.is_empty() {
        return Err(invalid("problems", "is empty"));
    }
    if steps == 0 || batch == 0 {
        return Err(invalid("steps / batch", "must be at least 1"));
    }
    let batch = batch.min(problems.len());
    py.detach(|| {
        let net = policy.weights.build(&policy.gpu, batch)?;
        let mut rollout = Rollout::new(
            &policy.gpu,
            net,
            &policy.robot,
            RolloutMode::Evaluation { steps },
            max_primitives(problems),
        )?;
        rust_evaluate(
            &policy.gpu,
            &mut rollout,
            &policy.robot,
            problems,
            how,
            &mut |_, _| {},
        )
    })
    .py_err()
}

fn observation(mode: &str, seed: u64) -> PyResult<Observe> {
    match mode {
        "full" => Ok(Observe::FullyObserved { seed }),
        "depth" => Ok(Observe::Depth {
            seed,
            jitter: CameraJitter::default(),
        }),
        other => Err(invalid(
            "observation",
            format!("{other:?}: expected \"full\" or \"depth\""),
        )),
    }
}

/// The report `avoid eval` writes as eval.json, as a dict.
fn report_dict<'py>(
    py: Python<'py>,
    policy: &Policy,
    e: &Evaluation,
    source: &str,
    steps: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let info = report::RunInfo {
        adapter: GpuInfo::of(&policy.gpu).summary(),
        model: policy.source.clone(),
        problems_source: source.to_string(),
        steps,
        batch: e.batch,
    };
    py.import("json")?
        .call_method1("loads", (report::json(&info, e),))
}

/// `evaluate(policy, problems, …)`: the paper's metrics, as `avoid eval`
/// reports them (the eval.json layout: info, summary, problems).
#[pyfunction]
#[pyo3(signature = (policy, problems, batch=16, observation="full", observation_seed=0))]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: &Policy,
    problems: Vec<PyRef<'py, Problem>>,
    batch: usize,
    observation: &str,
    observation_seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let how = self::observation(observation, observation_seed)?;
    let problems = rust_problems(&problems);
    let e = roll(py, policy, &problems, (batch, 70), how)?;
    report_dict(py, policy, &e, "python", 70)
}

/// `rollout(policy, problems, steps, …)`: every problem's trajectory
/// (f64 [T, 7], the start first) and its judgement.
#[pyfunction]
#[pyo3(signature = (policy, problems, steps=70, batch=16, observation="full", observation_seed=0))]
pub fn rollout<'py>(
    py: Python<'py>,
    policy: &Policy,
    problems: Vec<PyRef<'py, Problem>>,
    steps: usize,
    batch: usize,
    observation: &str,
    observation_seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let how = self::observation(observation, observation_seed)?;
    let problems = rust_problems(&problems);
    let e = roll(py, policy, &problems, (batch, steps), how)?;
    let trajectories = PyList::empty(py);
    for o in &e.outcomes {
        let t = o.trajectory.len();
        let a: Bound<'py, PyArrayDyn<f64>> = new_array(py, o.trajectory.concat(), &[t, 7])?;
        trajectories.append(a)?;
    }
    let d = PyDict::new(py);
    d.set_item("trajectories", trajectories)?;
    let report = report_dict(py, policy, &e, "python", steps)?;
    d.set_item("results", report.get_item("problems")?)?;
    d.set_item("summary", report.get_item("summary")?)?;
    Ok(d)
}

/// `train(settings_json, config, resume, adapter, quiet)`: `avoid train` as a
/// call. Settings not given fall back to the config file's, then to the
/// defaults. Returns the run's summary as a dict.
#[pyfunction]
#[pyo3(signature = (settings_json, config=None, resume=false, adapter=None, quiet=false))]
pub fn train<'py>(
    py: Python<'py>,
    settings_json: &str,
    config: Option<std::path::PathBuf>,
    resume: bool,
    adapter: Option<&str>,
    quiet: bool,
) -> PyResult<Bound<'py, PyDict>> {
    use avoid_everything::train::{config::TrainSettings, run};
    let given: TrainSettings = serde_json::from_str(settings_json)
        .map_err(|e| invalid("training settings", e.to_string()))?;
    let file = match &config {
        Some(path) => TrainSettings::load(path).py_err()?,
        None => TrainSettings::default(),
    };
    let opts = given.or(file).resolve(resume).py_err()?;
    let gpu = crate::device::device(py, adapter)?;
    let robot = avoid_everything::robot::Robot::panda().py_err()?;
    let stop = AtomicBool::new(false);
    let interrupt: std::sync::Mutex<Option<PyErr>> = std::sync::Mutex::new(None);
    let bar = avoid_everything::progress::bar(quiet, opts.steps as usize);
    let summary = py
        .detach(|| {
            run::train(&gpu, &robot, &opts, &stop, |step, terms| {
                bar.set_position(step);
                bar.set_message(format!("loss {:.4}", terms.total));
                // Ctrl-C reaches Python's handler only when Python runs:
                // look once per step, and stop after it with a checkpoint.
                if let Err(e) = Python::attach(|py| py.check_signals()) {
                    *interrupt.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                    stop.store(true, Ordering::Relaxed);
                }
            })
        })
        .py_err()?;
    bar.finish_and_clear();
    if let Some(e) = interrupt.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    let text =
        serde_json::to_string(&summary).map_err(|e| invalid("training summary", e.to_string()))?;
    Ok(py
        .import("json")?
        .call_method1("loads", (text,))?
        .cast_into::<PyDict>()?)
}
