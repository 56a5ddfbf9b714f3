//! The library's errors as Python exceptions. The classes live in
//! `avoid_everything/_errors.py` so that each can derive from both
//! `AvoidError` and the built-in a Python user catches (`ValueError`,
//! `FileNotFoundError`, `OSError`, `RuntimeError`); the message is the
//! library's own.

use avoid_everything::Error;
use pyo3::prelude::*;
use pyo3::types::PyType;

/// Which exception class of `avoid_everything._errors` an error becomes.
fn class_name(e: &Error) -> &'static str {
    match e {
        Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            "AvoidFileNotFoundError"
        }
        Error::Io { .. } => "AvoidOSError",
        Error::Shape { .. }
        | Error::InvalidArgument { .. }
        | Error::Format { .. }
        | Error::NonFinite { .. }
        | Error::BadAdapterChoice(_) => "InvalidInputError",
        _ => "DeviceError",
    }
}

/// `e` as the matching Python exception.
pub fn to_py(e: Error) -> PyErr {
    let message = e.to_string();
    let name = class_name(&e);
    Python::attach(|py| {
        let class = py
            .import("avoid_everything._errors")
            .and_then(|m| m.getattr(name))
            .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from));
        match class {
            Ok(class) => PyErr::from_type(class, message),
            Err(_) => pyo3::exceptions::PyRuntimeError::new_err(message),
        }
    })
}

/// A bad argument found on the Rust side of the bindings.
pub fn invalid(what: impl Into<String>, why: impl Into<String>) -> PyErr {
    to_py(Error::invalid(what, why))
}

/// `Result<T, Error>` → `PyResult<T>`.
pub trait IntoPy<T> {
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for avoid_everything::Result<T> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}
