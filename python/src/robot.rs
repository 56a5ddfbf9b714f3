//! The Panda from Python: batched forward kinematics (the f64 CPU chain),
//! its collision spheres, and the batched collision check the evaluation
//! uses (FK, sphere placement, scene SDF and self clearance on the device).

use avoid_everything::robot::kinematics::GpuRobot;
use avoid_everything::robot::Robot as RustRobot;
use avoid_everything::scene::collision::{CollisionCheck, CollisionResult, CollisionRule};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{float, new_array, rows, view};
use crate::device::device;
use crate::errors::{invalid, IntoPy};
use crate::scene::Scene;

/// The Franka Panda: forward kinematics, collision spheres, joint limits.
#[pyclass(module = "avoid_everything._native", name = "Robot", frozen)]
pub struct Robot {
    pub(crate) robot: RustRobot,
}

/// Configurations [B, dof] (or one, [dof]) checked finite: the values, B,
/// and the shape a result of trailing shape `tail` takes (no batch axis
/// for a single configuration).
fn configurations<'a>(
    q: &'a PyReadonlyArrayDyn<'_, f64>,
    dof: usize,
) -> PyResult<(&'a [f64], usize, impl Fn(&[usize]) -> Vec<usize>)> {
    let single = numpy::PyUntypedArrayMethods::ndim(&**q) == 1;
    let (q, shape) = if single {
        view(q, "q", &[Some(dof)])?
    } else {
        view(q, "q", &[None, Some(dof)])?
    };
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            "q",
            format!("row {}, joint {} is not finite", i / dof, i % dof),
        ));
    }
    let b = if single { 1 } else { shape[0] };
    let shape_of = move |tail: &[usize]| {
        let lead = if single { vec![] } else { vec![b] };
        [lead, tail.to_vec()].concat()
    };
    Ok((q, b, shape_of))
}

/// The shipped Panda, parsed once per process (its URDF, sphere model and
/// point sets are compiled in; every binding that needs a robot shares it).
pub fn panda() -> PyResult<&'static RustRobot> {
    static PANDA: std::sync::OnceLock<RustRobot> = std::sync::OnceLock::new();
    if let Some(robot) = PANDA.get() {
        return Ok(robot);
    }
    let robot = RustRobot::panda().py_err()?;
    Ok(PANDA.get_or_init(|| robot))
}

#[pymethods]
impl Robot {
    /// The shipped Franka Panda (assets/panda).
    #[new]
    fn new() -> PyResult<Self> {
        Ok(Robot {
            robot: panda()?.clone(),
        })
    }

    #[getter]
    fn dof(&self) -> usize {
        self.robot.dof()
    }

    /// The neutral configuration (radians).
    #[getter]
    fn neutral<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        new_array(py, self.robot.neutral.clone(), &[self.robot.dof()])
    }

    /// The limits the models normalise with: (lower, upper), radians.
    #[getter]
    fn joint_limits<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<f64>>)> {
        let l = &self.robot.real_limits;
        let n = self.robot.dof();
        Ok((
            new_array(py, l.lower.clone(), &[n])?,
            new_array(py, l.upper.clone(), &[n])?,
        ))
    }

    /// Names of the frames `fk` returns, in order (robofin's arm links).
    #[getter]
    fn frame_names(&self) -> Vec<String> {
        self.robot
            .named_frames
            .iter()
            .map(|&f| self.robot.chain.frames[f].clone())
            .collect()
    }

    /// World ← frame for each named frame: q [B, dof] → [B, F, 4, 4] (q [dof] → [F, 4, 4]).
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let q = float::<f64>(q, "q")?;
        let (q, b, shape) = configurations(&q, self.robot.dof())?;
        let dof = self.robot.dof();
        let names = &self.robot.named_frames;
        let mut out = Vec::with_capacity(b * names.len() * 16);
        for i in 0..b {
            let frames = self.robot.fk(&q[i * dof..(i + 1) * dof]).py_err()?;
            for &f in names {
                out.extend(rows(&frames[f]));
            }
        }
        new_array(py, out, &shape(&[names.len(), 4, 4]))
    }

    /// World ← right_gripper (the target frame): q [B, dof] → [B, 4, 4].
    fn target_pose<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let q = float::<f64>(q, "q")?;
        let (q, b, shape) = configurations(&q, self.robot.dof())?;
        let dof = self.robot.dof();
        let mut out = Vec::with_capacity(b * 16);
        for i in 0..b {
            out.extend(rows(
                &self
                    .robot
                    .target_pose(&q[i * dof..(i + 1) * dof])
                    .py_err()?,
            ));
        }
        new_array(py, out, &shape(&[4, 4]))
    }

    /// The scene-collision spheres in the world: q [B, dof] → [B, S, 4]
    /// (x, y, z, radius), the ones collision checks use.
    fn spheres<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let q = float::<f64>(q, "q")?;
        let (q, b, shape) = configurations(&q, self.robot.dof())?;
        let dof = self.robot.dof();
        let spheres = &self.robot.spheres.scene;
        let mut out = Vec::with_capacity(b * spheres.len() * 4);
        for i in 0..b {
            let frames = self.robot.fk(&q[i * dof..(i + 1) * dof]).py_err()?;
            for s in spheres {
                let c = frames[s.frame].transform_point3(s.centre);
                out.extend([c.x, c.y, c.z, s.radius]);
            }
        }
        new_array(py, out, &shape(&[spheres.len(), 4]))
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot(name=\"panda\", dof={}, frames={})",
            self.robot.dof(),
            self.robot.named_frames.len()
        )
    }
}

/// Scene and self collision of q [B, 7] in `scene` under the evaluation's
/// rule (sdf ≤ r) or the planner's (sdf < r + 5 mm): a dict of arrays
/// `scene_collision`, `self_collision` (bool [B]), `scene_clearance`,
/// `self_clearance` (f32 [B], metres).
#[pyfunction]
#[pyo3(signature = (q, scene, rule="evaluation", adapter=None))]
pub fn collision_check<'py>(
    py: Python<'py>,
    q: &Bound<'py, PyAny>,
    scene: &Scene,
    rule: &str,
    adapter: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let rule = match rule {
        "evaluation" => CollisionRule::EVALUATION,
        "planning" => CollisionRule::PLANNING,
        other => {
            return Err(invalid(
                "rule",
                format!("{other:?}: expected \"evaluation\" or \"planning\""),
            ))
        }
    };
    let robot = panda()?;
    let q = float::<f64>(q, "q")?;
    let (q, b, shape) = configurations(&q, robot.dof())?;
    if b == 0 {
        return Err(invalid("q", "holds no configuration (batch 0)"));
    }
    let gpu = device(py, adapter)?;
    let obstacles = scene.obstacles.clone();
    let q32: Vec<f32> = q.iter().map(|&v| v as f32).collect();
    let results = py
        .detach(|| {
            obstacles.validate()?;
            let gpu_robot = GpuRobot::new(&gpu, &robot)?;
            let prims = obstacles.primitives().len().max(1);
            let mut check = CollisionCheck::new(&gpu, &gpu_robot, b, 1, prims, rule)?;
            check.scenes.set(&gpu, &[&obstacles])?;
            check.check(&gpu, &q32)
        })
        .py_err()?;
    let d = PyDict::new(py);
    type Flag = fn(&CollisionResult) -> bool;
    type Clearance = fn(&CollisionResult) -> f32;
    let flags: [(&str, Flag); 2] = [
        ("scene_collision", |r| r.scene_collision),
        ("self_collision", |r| r.self_collision),
    ];
    for (name, flag) in flags {
        d.set_item(
            name,
            new_array(py, results.iter().map(flag).collect(), &shape(&[]))?,
        )?;
    }
    let clearances: [(&str, Clearance); 2] = [
        ("scene_clearance", |r| r.scene_clearance),
        ("self_clearance", |r| r.self_clearance),
    ];
    for (name, clearance) in clearances {
        d.set_item(
            name,
            new_array(py, results.iter().map(clearance).collect(), &shape(&[]))?,
        )?;
    }
    Ok(d)
}
