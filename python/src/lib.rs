//! `avoid_everything._native`: the engine's library behind the Python
//! package. Each submodule binds one part of it; `avoid_everything/__init__.py`
//! re-exports them with keyword arguments, dtype handling and docstrings.

mod arrays;
mod device;
mod errors;
mod policy;
mod robot;
mod run;
mod scene;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<robot::Robot>()?;
    m.add_class::<scene::Scene>()?;
    m.add_class::<scene::Problem>()?;
    m.add_function(wrap_pyfunction!(device::device_info, m)?)?;
    m.add_function(wrap_pyfunction!(robot::collision_check, m)?)?;
    m.add_function(wrap_pyfunction!(scene::load_problems, m)?)?;
    m.add_function(wrap_pyfunction!(scene::save_problems, m)?)?;
    m.add_function(wrap_pyfunction!(scene::generate, m)?)?;
    m.add_function(wrap_pyfunction!(scene::plan, m)?)?;
    m.add_function(wrap_pyfunction!(run::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(run::rollout, m)?)?;
    m.add_function(wrap_pyfunction!(run::train, m)?)?;
    m.add_function(wrap_pyfunction!(run::rope, m)?)?;
    m.add_function(wrap_pyfunction!(run::dagger, m)?)?;
    Ok(())
}
