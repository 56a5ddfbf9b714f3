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

/// `evaluate(policy, problems, …)` (`source`: where the problems came from,
/// as the report names it): the paper's metrics, as `avoid eval`
/// reports them (the eval.json layout: info, summary, problems).
#[pyfunction]
#[pyo3(signature = (policy, problems, batch=16, observation="full", observation_seed=0, source="python"))]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: &Policy,
    problems: Vec<PyRef<'py, Problem>>,
    batch: usize,
    observation: &str,
    observation_seed: u64,
    source: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let how = self::observation(observation, observation_seed)?;
    let problems = rust_problems(&problems);
    let e = roll(py, policy, &problems, (batch, 70), how)?;
    report_dict(py, policy, &e, source, 70)
}

/// `rollout(policy, problems, steps, …)`: every problem's trajectory
/// (f64 [T, 7], the start first) and its judgement.
#[pyfunction]
#[pyo3(signature = (policy, problems, steps=70, batch=16, observation="full", observation_seed=0, source="python"))]
#[allow(clippy::too_many_arguments)]
pub fn rollout<'py>(
    py: Python<'py>,
    policy: &Policy,
    problems: Vec<PyRef<'py, Problem>>,
    steps: usize,
    batch: usize,
    observation: &str,
    observation_seed: u64,
    source: &str,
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
    let report = report_dict(py, policy, &e, source, steps)?;
    d.set_item("results", report.get_item("problems")?)?;
    d.set_item("summary", report.get_item("summary")?)?;
    Ok(d)
}

/// Ctrl-C for runs that work with the GIL released: Python's handler only
/// runs when Python does, so each progress call looks once; a pending
/// KeyboardInterrupt asks the run to stop after its step (with a checkpoint)
/// and is raised when the run has returned.
#[derive(Default)]
struct Interrupt {
    stop: AtomicBool,
    pending: std::sync::Mutex<Option<PyErr>>,
}

impl Interrupt {
    fn poll(&self) {
        if let Err(e) = Python::attach(|py| py.check_signals()) {
            *self.pending.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
            self.stop.store(true, Ordering::Relaxed);
        }
    }

    fn raise(self) -> PyResult<()> {
        match self.pending.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// A run's summary (serde) as a dict.
fn to_dict<'py, T: serde::Serialize>(
    py: Python<'py>,
    what: &str,
    value: &T,
) -> PyResult<Bound<'py, PyDict>> {
    let text = serde_json::to_string(value).map_err(|e| invalid(what, e.to_string()))?;
    Ok(py
        .import("json")?
        .call_method1("loads", (text,))?
        .cast_into::<PyDict>()?)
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
    let robot = crate::robot::panda()?;
    let interrupt = Interrupt::default();
    let bar = avoid_everything::progress::bar(quiet, opts.steps as usize);
    let summary = py
        .detach(|| {
            run::train(&gpu, &robot, &opts, &interrupt.stop, |step, terms| {
                avoid_everything::progress::advance_to(&bar, step);
                bar.set_message(format!("loss {:.4}", terms.total));
                interrupt.poll();
            })
        })
        .py_err()?;
    bar.finish_and_clear();
    interrupt.raise()?;
    to_dict(py, "training summary", &summary)
}

/// `rope(flags, adapter, quiet)`: `avoid rope` with these flags (the CLI's
/// spelling and defaults). Returns the run's summary.
#[pyfunction]
#[pyo3(signature = (flags, adapter=None, quiet=false))]
pub fn rope<'py>(
    py: Python<'py>,
    flags: Vec<String>,
    adapter: Option<&str>,
    quiet: bool,
) -> PyResult<Bound<'py, PyDict>> {
    use avoid_everything::train::finetune::{parse, RopeArgs};
    let opts = parse::<RopeArgs>("rope", &flags).py_err()?.options();
    let gpu = crate::device::device(py, adapter)?;
    let robot = crate::robot::panda()?;
    let interrupt = Interrupt::default();
    let bar = avoid_everything::progress::bar(quiet, opts.updates as usize);
    let summary = py
        .detach(|| {
            avoid_everything::train::rope::rope(&gpu, &robot, &opts, &interrupt.stop, |it| {
                avoid_everything::progress::advance_to(&bar, it.step);
                bar.set_message(format!(
                    "iteration {}: {} collided, {} corrected",
                    it.iteration, it.collided, it.corrected
                ));
                interrupt.poll();
            })
        })
        .py_err()?;
    bar.finish_and_clear();
    interrupt.raise()?;
    to_dict(py, "ROPE summary", &summary)
}

/// `dagger(flags, adapter, quiet)`: `avoid dagger` with these flags. A
/// DAgger round has no checkpoint to stop at: Ctrl-C is raised when the
/// run returns.
#[pyfunction]
#[pyo3(signature = (flags, adapter=None, quiet=false))]
pub fn dagger<'py>(
    py: Python<'py>,
    flags: Vec<String>,
    adapter: Option<&str>,
    quiet: bool,
) -> PyResult<Bound<'py, PyDict>> {
    use avoid_everything::train::finetune::{parse, DaggerArgs};
    let opts = parse::<DaggerArgs>("dagger", &flags).py_err()?.options();
    let gpu = crate::device::device(py, adapter)?;
    let robot = crate::robot::panda()?;
    let bar = avoid_everything::progress::spinner(quiet);
    let summary = py
        .detach(|| {
            avoid_everything::train::dagger::dagger(&gpu, &robot, &opts, |m| {
                bar.set_message(m.to_string())
            })
        })
        .py_err()?;
    bar.finish_and_clear();
    py.check_signals()?;
    to_dict(py, "DAgger summary", &summary)
}
