//! Scenes (cuboids and cylinders), problems (a scene, a start, a target),
//! problem files, the environment generators and the expert planner. Python
//! builds them from dicts and lists (the problems.json layout), so the one
//! serde definition of the library is also the Python one.

use avoid_everything::scene::env::{generate_set, EnvKind, EnvOptions};
use avoid_everything::scene::{Obstacles, Problem as RustProblem, ProblemSet};
use numpy::PyArrayDyn;
use pyo3::prelude::*;

use crate::arrays::{float, mat4, new_array, rows, view};
use crate::errors::{invalid, IntoPy};

/// Python value → JSON text, numpy arrays included (`avoid_everything._json`).
fn to_json(value: &Bound<'_, PyAny>) -> PyResult<String> {
    value
        .py()
        .import("avoid_everything._json")?
        .call_method1("dumps", (value,))?
        .extract()
}

/// JSON text → a Python value.
fn from_json<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

fn json_err(what: &str, e: serde_json::Error) -> PyErr {
    invalid(what, e.to_string())
}

/// A scene: cuboids and cylinders (metres, quaternions w, x, y, z).
#[pyclass(module = "avoid_everything._native", name = "Scene", frozen)]
#[derive(Clone)]
pub struct Scene {
    pub(crate) obstacles: Obstacles,
}

#[pymethods]
impl Scene {
    /// `cuboids`: dicts with centre [3], dims [3] (full side lengths) and
    /// quaternion [4] (w, x, y, z); `cylinders`: centre, radius, height,
    /// quaternion. Metres.
    #[new]
    #[pyo3(signature = (cuboids=None, cylinders=None))]
    fn new(
        py: Python<'_>,
        cuboids: Option<&Bound<'_, PyAny>>,
        cylinders: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let empty = pyo3::types::PyList::empty(py).into_any();
        let d = pyo3::types::PyDict::new(py);
        d.set_item("cuboids", cuboids.unwrap_or(&empty))?;
        d.set_item("cylinders", cylinders.unwrap_or(&empty))?;
        Self::from_dict(&d.into_any())
    }

    /// From {"cuboids": [...], "cylinders": [...]}.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        let obstacles: Obstacles =
            serde_json::from_str(&to_json(d)?).map_err(|e| json_err("scene", e))?;
        obstacles.validate().py_err()?;
        Ok(Scene { obstacles })
    }

    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.obstacles).map_err(|e| json_err("scene", e))?;
        from_json(py, &text)
    }

    /// Signed distance to the scene (m) of points f64 [N, 3]; +inf with no obstacles.
    fn sdf<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let points = float::<f64>(points, "points")?;
        let (p, shape) = view(&points, "points", &[None, Some(3)])?;
        let d: Vec<f64> = p
            .chunks_exact(3)
            .map(|c| self.obstacles.sdf(glam::DVec3::new(c[0], c[1], c[2])))
            .collect();
        new_array(py, d, &[shape[0]])
    }

    /// `n` points sampled uniformly on the obstacles' surfaces, f32 [n, 3]:
    /// for problem `index` of a set, the same points `evaluate` and
    /// `rollout` give the policy with observation seed `seed`.
    #[pyo3(signature = (n, seed=0, index=0))]
    fn surface_points<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        seed: u64,
        index: usize,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let pts =
            avoid_everything::observe::fully_observed(&self.obstacles, seed, index, n).py_err()?;
        new_array(py, pts.concat(), &[n, 3])
    }

    fn __len__(&self) -> usize {
        self.obstacles.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene(cuboids={}, cylinders={})",
            self.obstacles.cuboids.len(),
            self.obstacles.cylinders.len()
        )
    }
}

/// A problem: a scene, a start configuration, a target pose, maybe a goal.
#[pyclass(module = "avoid_everything._native", name = "Problem", frozen)]
#[derive(Clone)]
pub struct Problem {
    pub(crate) problem: RustProblem,
}

/// Checks one problem as a problem file's loader does.
fn validated(p: RustProblem) -> PyResult<RustProblem> {
    let set = ProblemSet::new(vec![p]);
    let text = serde_json::to_string(&set).map_err(|e| json_err("problem", e))?;
    let mut set = ProblemSet::from_json(&text, 7).py_err()?;
    Ok(set.problems.remove(0))
}

#[pymethods]
impl Problem {
    /// A scene, a start configuration (radians, [7]), a target pose
    /// (world ← right_gripper, [4, 4]) and optionally a goal configuration
    /// that reaches it.
    #[new]
    #[pyo3(signature = (scene, start, target, goal=None))]
    fn new(
        scene: &Scene,
        start: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        goal: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let start = float::<f64>(start, "start")?;
        let target = float::<f64>(target, "target")?;
        let goal = goal.map(|g| float::<f64>(g, "goal")).transpose()?;
        let (start, _) = view(&start, "start", &[Some(7)])?;
        let (target, _) = view(&target, "target", &[Some(4), Some(4)])?;
        let target = mat4(target);
        avoid_everything::robot::pose::check_rigid(target, "target pose").py_err()?;
        let goal = match &goal {
            Some(g) => Some(view(g, "goal", &[Some(7)])?.0.to_vec()),
            None => None,
        };
        let p = RustProblem::new(scene.obstacles.clone(), start.to_vec(), target, goal);
        Ok(Problem {
            problem: validated(p)?,
        })
    }

    /// From one entry of problems.json.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        let p: RustProblem =
            serde_json::from_str(&to_json(d)?).map_err(|e| json_err("problem", e))?;
        Ok(Problem {
            problem: validated(p)?,
        })
    }

    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(&self.problem).map_err(|e| json_err("problem", e))?;
        from_json(py, &text)
    }

    #[getter]
    fn scene(&self) -> Scene {
        Scene {
            obstacles: self.problem.obstacles.clone(),
        }
    }

    #[getter]
    fn start<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        new_array(py, self.problem.start.clone(), &[self.problem.start.len()])
    }

    #[getter]
    fn target<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        new_array(py, rows(&self.problem.target.matrix()).to_vec(), &[4, 4])
    }

    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        self.problem
            .goal
            .as_ref()
            .map(|g| new_array(py, g.clone(), &[g.len()]))
            .transpose()
    }

    /// "cubby" or "tabletop" when the problem says, else None.
    #[getter]
    fn env(&self) -> Option<String> {
        self.problem.env.map(|e| e.to_string())
    }

    fn __repr__(&self) -> String {
        format!(
            "Problem(env={}, obstacles={}, goal={})",
            self.problem
                .env
                .map_or("None".into(), |e| format!("{:?}", e.to_string())),
            self.problem.obstacles.len(),
            if self.problem.goal.is_some() {
                "yes"
            } else {
                "None"
            }
        )
    }
}

fn wrap(problems: Vec<RustProblem>) -> Vec<Problem> {
    problems
        .into_iter()
        .map(|problem| Problem { problem })
        .collect()
}

pub fn rust_problems(problems: &[PyRef<'_, Problem>]) -> Vec<RustProblem> {
    problems.iter().map(|p| p.problem.clone()).collect()
}

/// Problems from our problems.json or an official .hdf5 file.
#[pyfunction]
pub fn load_problems(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Vec<Problem>> {
    let robot = crate::robot::panda()?;
    let problems = py
        .detach(|| avoid_everything::eval::load_problems(&path, &robot))
        .py_err()?;
    Ok(wrap(problems))
}

/// Writes problems.json (atomically: a failed write leaves no half file).
#[pyfunction]
pub fn save_problems(problems: Vec<PyRef<'_, Problem>>, path: std::path::PathBuf) -> PyResult<()> {
    ProblemSet::new(rust_problems(&problems))
        .save(&path)
        .py_err()
}

/// Problems 0..count of the `env` set made with `seed` (as `avoid scene`),
/// generated in parallel.
#[pyfunction]
#[pyo3(signature = (env, seed=0, count=1, ik_retries=1000))]
pub fn generate(
    py: Python<'_>,
    env: &str,
    seed: u64,
    count: usize,
    ik_retries: usize,
) -> PyResult<Vec<Problem>> {
    let kind: EnvKind = env.parse().py_err()?;
    if count == 0 || ik_retries == 0 {
        return Err(invalid("count / ik_retries", "must be at least 1"));
    }
    let robot = crate::robot::panda()?;
    let opts = EnvOptions {
        ik_retries,
        ..EnvOptions::default()
    };
    let problems = py
        .detach(|| generate_set(&robot, kind, seed, count, &opts, &|| {}))
        .py_err()?;
    Ok(wrap(problems))
}

/// The expert's trajectory from the problem's start to its goal
/// configuration (planned, corner-cut, shortcut, time-parametrised and
/// smoothed, sampled at 0.055 s): f64 [T, 7].
#[pyfunction]
#[pyo3(signature = (problem, planner="rrt-connect", seed=0))]
pub fn plan<'py>(
    py: Python<'py>,
    problem: &Problem,
    planner: &str,
    seed: u64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    use avoid_everything::plan::expert::{plan_path, trajectory, ExpertOptions};
    use avoid_everything::plan::validity::{Validity, PLANNING_BUFFER_M};
    use rand::SeedableRng;
    let p = &problem.problem;
    let goal = p.goal.clone().ok_or_else(|| {
        invalid(
            "problem",
            "has no goal configuration to plan to (problems from generate() have one)",
        )
    })?;
    let opts = ExpertOptions {
        planner: planner.parse().py_err()?,
        ..ExpertOptions::default()
    };
    let robot = crate::robot::panda()?;
    let samples = py.detach(|| {
        let v = Validity::new(&robot, &p.obstacles, PLANNING_BUFFER_M);
        for (what, q) in [("start", &p.start), ("goal", &goal)] {
            if !v.is_valid(q) {
                return Err(format!(
                    "the {what} configuration is in collision or outside the planning limits"
                ));
            }
        }
        let path =
            plan_path(&v, &p.start, &goal, &opts, seed).ok_or("the planner found no path")?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        trajectory(&v, &path, &opts, &mut rng)
            .map_err(|r| format!("the trajectory was rejected ({r:?})"))
    });
    let samples = samples.map_err(|why| invalid("plan", why))?;
    let t = samples.len();
    new_array(py, samples.concat(), &[t, 7])
}
