//! One compute device per adapter choice for the whole process: opening a
//! wgpu device costs tens of milliseconds to seconds (lavapipe compiles its
//! pipelines once per device), so every Policy, rollout and check that names
//! the same adapter shares it.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use avoid_everything::gpu::{AdapterChoice, Gpu, GpuInfo};
use pyo3::prelude::*;

use crate::errors::IntoPy;

static DEVICES: OnceLock<Mutex<HashMap<String, Arc<Gpu>>>> = OnceLock::new();

/// The device for `adapter` ("auto", "gpu", "software", "cpu"; `None`: the
/// `AVOID_ADAPTER` environment variable, else auto), opened on first use.
pub fn device(py: Python<'_>, adapter: Option<&str>) -> PyResult<Arc<Gpu>> {
    let choice = match adapter {
        Some(a) => a.parse::<AdapterChoice>().py_err()?,
        None => AdapterChoice::from_env().py_err()?,
    };
    let key = choice.to_string();
    let devices = DEVICES.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(gpu) = devices.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
        return Ok(gpu.clone());
    }
    let gpu = Arc::new(py.detach(|| Gpu::new(choice)).py_err()?);
    let mut map = devices.lock().unwrap_or_else(|e| e.into_inner());
    Ok(map.entry(key).or_insert(gpu).clone())
}

/// `device_info(adapter=None)`: the adapter a choice opens, as a dict.
#[pyfunction]
#[pyo3(signature = (adapter=None))]
pub fn device_info(py: Python<'_>, adapter: Option<&str>) -> PyResult<Py<PyAny>> {
    let gpu = device(py, adapter)?;
    let info = GpuInfo::of(&gpu);
    let d = pyo3::types::PyDict::new(py);
    d.set_item("summary", info.summary())?;
    d.set_item("choice", gpu.choice().to_string())?;
    d.set_item("host", gpu.is_host())?;
    d.set_item("software", gpu.is_software())?;
    d.set_item("name", gpu.adapter_info().name)?;
    Ok(d.into_any().unbind())
}
