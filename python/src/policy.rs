//! `Policy`: a model's weights on a device, stepped from numpy arrays. One
//! engine per batch size is built on first use and kept, so a control loop
//! at batch 1 allocates nothing after its first step.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use avoid_everything::gpu::Gpu;
use avoid_everything::model::any::{ModelWeights, NetWeights};
use avoid_everything::model::fps::FpsStart;
use avoid_everything::observe::robot_for;
use avoid_everything::perception::camera::Intrinsics;
use avoid_everything::perception::depth::{DepthObserver, Downsample};
use avoid_everything::policy::{JointDelta, Observation, Policy as Engine};
use avoid_everything::robot::Robot;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::arrays::{mat4, new_array, view};
use crate::device::device;
use crate::errors::{invalid, IntoPy};

/// A model on a device (the native half of avoid_everything.Policy).
#[pyclass(module = "avoid_everything._native", name = "Policy", frozen)]
pub struct Policy {
    pub(crate) gpu: Arc<Gpu>,
    pub(crate) weights: ModelWeights,
    /// The robot as this model sees it (its point set thinned to the model's count).
    pub(crate) robot: Robot,
    pub(crate) source: String,
    engines: Mutex<HashMap<usize, Engine>>,
    /// Seconds the library's step took in the last `step` call (bench_step.py
    /// subtracts it from the Python call's time: the binding's overhead).
    last_step_seconds: Mutex<f64>,
    /// The depth observer of `step_depth`, for one (intrinsics, seed).
    depth: Mutex<Option<(Intrinsics, u64, DepthObserver)>>,
}

/// A step's (next_q, delta, delta_normalized) as three arrays.
type StepArrays<'py> = (
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<f64>>,
    Bound<'py, PyArrayDyn<f64>>,
);

/// The steps' outputs, row after row, as arrays of `shape`.
fn step_arrays<'py>(
    py: Python<'py>,
    out: &[JointDelta],
    shape: &[usize],
) -> PyResult<StepArrays<'py>> {
    let flat = |f: &dyn Fn(&JointDelta) -> &Vec<f64>| -> Vec<f64> {
        out.iter().flat_map(|d| f(d).iter().copied()).collect()
    };
    Ok((
        new_array(py, flat(&|d| &d.next_q), shape)?,
        new_array(py, flat(&|d| &d.delta), shape)?,
        new_array(py, flat(&|d| &d.delta_normalized), shape)?,
    ))
}

/// The weights of `weights`: a path, the bytes of a safetensors file, or
/// `None` for the shipped default model.
pub fn load_weights(
    weights: Option<&Bound<'_, PyAny>>,
    heads: Option<usize>,
) -> PyResult<(ModelWeights, String)> {
    let (bytes, source) = match weights {
        None => (
            avoid_everything::demo::DEFAULT_WEIGHTS.to_vec(),
            "the default model".to_string(),
        ),
        Some(w) => {
            if let Ok(b) = w.extract::<Vec<u8>>() {
                (b, "weights from bytes".to_string())
            } else if let Ok(path) = w.extract::<std::path::PathBuf>() {
                let bytes = std::fs::read(&path)
                    .map_err(|e| avoid_everything::Error::io(&path, e))
                    .py_err()?;
                (bytes, path.display().to_string())
            } else {
                return Err(invalid(
                    "weights",
                    "expected a path, the bytes of a safetensors file, or None",
                ));
            }
        }
    };
    let w = ModelWeights::from_safetensors(&bytes, heads)
        .map_err(|e| avoid_everything::Error::Format {
            what: source.clone(),
            message: e.to_string(),
        })
        .py_err()?;
    Ok((w, source))
}

impl Policy {
    /// Checks the step's inputs, then runs the step `repetitions` (≥ 1)
    /// times with the GIL released: the last step's output and each step's seconds.
    fn run_steps(
        &self,
        py: Python<'_>,
        obstacle_points: &PyReadonlyArrayDyn<'_, f32>,
        q: &PyReadonlyArrayDyn<'_, f64>,
        target: &PyReadonlyArrayDyn<'_, f64>,
        repetitions: usize,
    ) -> PyResult<(Vec<JointDelta>, Vec<f64>)> {
        let n = self.weights.obstacle_points();
        let (q, shape) = view(q, "q", &[None, Some(7)])?;
        let b = shape[0];
        if b == 0 {
            return Err(invalid("q", "holds no configuration (batch 0)"));
        }
        let (pts, _) = view(
            obstacle_points,
            "obstacle_points",
            &[Some(b), Some(n), Some(3)],
        )?;
        let (target, _) = view(target, "target", &[Some(b), Some(4), Some(4)])?;
        let pts: &[[f32; 3]] = bytemuck::cast_slice(pts);
        py.detach(|| {
            let mut engines = self.engines.lock().unwrap_or_else(|e| e.into_inner());
            let engine = self.engine(&mut engines, b)?;
            let obs: Vec<Observation> = (0..b)
                .map(|i| Observation {
                    q: &q[i * 7..(i + 1) * 7],
                    target: mat4(&target[i * 16..(i + 1) * 16]),
                    obstacle_points: &pts[i * n..(i + 1) * n],
                })
                .collect();
            let mut seconds = Vec::with_capacity(repetitions.max(1));
            let mut out = Vec::new();
            for _ in 0..repetitions.max(1) {
                let t = std::time::Instant::now();
                out = engine.step(&self.gpu, &obs)?;
                seconds.push(t.elapsed().as_secs_f64());
            }
            Ok((out, seconds))
        })
        .py_err()
    }

    /// The engine for batch `b`, built on first use.
    fn engine<'a>(
        &self,
        engines: &'a mut HashMap<usize, Engine>,
        b: usize,
    ) -> avoid_everything::Result<&'a mut Engine> {
        Ok(match engines.entry(b) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(Engine::new(&self.gpu, &self.weights, &self.robot, b)?)
            }
        })
    }
}

#[pymethods]
impl Policy {
    #[new]
    #[pyo3(signature = (weights=None, adapter=None, heads=None))]
    fn new(
        py: Python<'_>,
        weights: Option<&Bound<'_, PyAny>>,
        adapter: Option<&str>,
        heads: Option<usize>,
    ) -> PyResult<Self> {
        let gpu = device(py, adapter)?;
        let (weights, source) = load_weights(weights, heads)?;
        let robot = crate::robot::panda()?;
        let robot = robot_for(&robot, weights.robot_points()).py_err()?;
        Ok(Policy {
            gpu,
            weights,
            robot,
            source,
            engines: Mutex::new(HashMap::new()),
            last_step_seconds: Mutex::new(f64::NAN),
            depth: Mutex::new(None),
        })
    }

    /// "mpiformer" or "mpinets".
    #[getter]
    fn model(&self) -> &'static str {
        match self.weights {
            ModelWeights::MpiFormer(_) => "mpiformer",
            ModelWeights::MpiNets(_) => "mpinets",
        }
    }

    /// Obstacle points per observation.
    #[getter]
    fn obstacle_points(&self) -> usize {
        self.weights.obstacle_points()
    }

    #[getter]
    fn robot_points(&self) -> usize {
        self.weights.robot_points()
    }

    /// The model's configuration (d_model, layers, point counts …) as JSON.
    #[getter]
    fn config_json(&self) -> PyResult<String> {
        let json = match &self.weights {
            ModelWeights::MpiFormer(w) => serde_json::to_string(&w.config),
            ModelWeights::MpiNets(w) => serde_json::to_string(&w.config),
        };
        json.map_err(|e| invalid("model config", e.to_string()))
    }

    /// Seconds the library's `Policy::step` took inside the last `step` call (NaN before one).
    #[getter]
    fn last_step_seconds(&self) -> f64 {
        *self
            .last_step_seconds
            .lock()
            .unwrap_or_else(|e| e.into_inner())
    }

    #[getter]
    fn source(&self) -> &str {
        &self.source
    }

    /// The device summary (adapter name, backend, type).
    #[getter]
    fn adapter(&self) -> String {
        avoid_everything::gpu::GpuInfo::of(&self.gpu).summary()
    }

    /// One step for B observations: obstacle_points f32 [B, N, 3], q f64
    /// [B, 7] (radians), target f64 [B, 4, 4] (world ← right_gripper) →
    /// (next_q, delta, delta_normalized), each f64 [B, 7].
    fn step<'py>(
        &self,
        py: Python<'py>,
        obstacle_points: PyReadonlyArrayDyn<'py, f32>,
        q: PyReadonlyArrayDyn<'py, f64>,
        target: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<StepArrays<'py>> {
        let (out, seconds) = self.run_steps(py, &obstacle_points, &q, &target, 1)?;
        *self
            .last_step_seconds
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = seconds[0];
        step_arrays(py, &out, &[out.len(), 7])
    }

    /// The same step `repetitions` times with no Python in the loop: the
    /// seconds of each, timed around the library's `Policy::step` (what
    /// examples/python/bench_step.py sets beside the Python call).
    fn time_steps<'py>(
        &self,
        py: Python<'py>,
        obstacle_points: PyReadonlyArrayDyn<'py, f32>,
        q: PyReadonlyArrayDyn<'py, f64>,
        target: PyReadonlyArrayDyn<'py, f64>,
        repetitions: usize,
    ) -> PyResult<Vec<f64>> {
        Ok(self
            .run_steps(py, &obstacle_points, &q, &target, repetitions)?
            .1)
    }

    /// One batch-1 step from a depth frame: depth f32 [H, W] (metres, 0 =
    /// no return) seen from camera f64 [4, 4] (world ← camera, OpenCV axes)
    /// at q [7]; `intrinsics_json` the pinhole camera (None: the MπNets
    /// camera), `seed` the downsampling's.
    #[pyo3(signature = (depth, camera, q, target, intrinsics_json=None, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn step_depth<'py>(
        &self,
        py: Python<'py>,
        depth: PyReadonlyArrayDyn<'py, f32>,
        camera: PyReadonlyArrayDyn<'py, f64>,
        q: PyReadonlyArrayDyn<'py, f64>,
        target: PyReadonlyArrayDyn<'py, f64>,
        intrinsics_json: Option<&str>,
        seed: u64,
    ) -> PyResult<StepArrays<'py>> {
        let intrinsics: Intrinsics = match intrinsics_json {
            Some(text) => serde_json::from_str(text).map_err(|e| {
                invalid(
                    "intrinsics",
                    format!("{e} (keys: width, height, fx, fy, cx, cy)"),
                )
            })?,
            None => Intrinsics::default(),
        };
        let (h, w) = (intrinsics.height as usize, intrinsics.width as usize);
        let (depth, _) = view(&depth, "depth", &[Some(h), Some(w)])?;
        let (camera, _) = view(&camera, "camera", &[Some(4), Some(4)])?;
        let (q, _) = view(&q, "q", &[Some(7)])?;
        let (target, _) = view(&target, "target", &[Some(4), Some(4)])?;
        let (camera, target) = (mat4(camera), mat4(target));
        let n = self.weights.obstacle_points();
        let out = py
            .detach(|| {
                let mut cached = self.depth.lock().unwrap_or_else(|e| e.into_inner());
                if !matches!(&*cached, Some((i, s, _)) if *i == intrinsics && *s == seed) {
                    let observer = DepthObserver::new(
                        &self.gpu,
                        &self.robot,
                        intrinsics,
                        n,
                        Downsample::Uniform,
                        seed,
                    )?;
                    *cached = Some((intrinsics, seed, observer));
                }
                let observer = &mut cached.as_mut().expect("just set").2;
                let mut engines = self.engines.lock().unwrap_or_else(|e| e.into_inner());
                let engine = self.engine(&mut engines, 1)?;
                engine.step_depth(&self.gpu, observer, q, target, (camera, depth))
            })
            .py_err()?;
        step_arrays(py, &[out], &[7])
    }

    /// The official forward on the official arguments (each f32): MπFormer
    /// `point_cloud` [B, N, 3], `point_cloud_labels` [B, N, 1], `q` [B, 7]
    /// normalised, `bounds` [2, 3]; MπNets `xyz` [B, N, 4], `q` [B, 7].
    /// Returns `delta_q` f32 [B, 7] (normalised).
    #[pyo3(signature = (inputs, fps_seed=None))]
    fn forward<'py>(
        &self,
        py: Python<'py>,
        inputs: Vec<(String, PyReadonlyArrayDyn<'py, f32>)>,
        fps_seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let mut views = Vec::with_capacity(inputs.len());
        for (name, a) in &inputs {
            let shape: Vec<usize> = numpy::PyUntypedArrayMethods::shape(&**a).to_vec();
            let (data, _) = view(a, name, &vec![None; shape.len()])?;
            let tv = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape,
                bytemuck::cast_slice(data),
            )
            .map_err(|e| invalid(name.as_str(), e.to_string()))?;
            views.push((name.clone(), tv));
        }
        let observation = safetensors::serialize(views, None)
            .map_err(|e| invalid("forward arguments", e.to_string()))?;
        let start = fps_seed.map_or(FpsStart::First, FpsStart::Seeded);
        let bytes = py
            .detach(|| {
                avoid_everything::model::infer::infer(&self.gpu, &self.weights, &observation, start)
            })
            .py_err()?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| invalid("delta_q", e.to_string()))?;
        let t = st
            .tensor("delta_q")
            .map_err(|e| invalid("delta_q", e.to_string()))?;
        let delta: Vec<f32> = bytemuck::pod_collect_to_vec(t.data());
        new_array(py, delta, t.shape())
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy(model={:?}, source={:?}, obstacle_points={}, adapter={:?})",
            self.model(),
            self.source,
            self.weights.obstacle_points(),
            self.adapter()
        )
    }
}
