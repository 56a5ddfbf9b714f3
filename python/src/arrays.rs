//! numpy in and out. The Python layer hands over C-contiguous arrays of the
//! dtype each call takes (converting only when the caller's is another), so
//! here an input is read in place as a slice, its shape checked against
//! what the call expects, and a result is one new array.

use glam::DMat4;
use numpy::{
    Element, PyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::invalid;

/// Any array-like `obj` (numpy, torch, lists) as a C-contiguous array of
/// `T`, through `avoid_everything._arrays.array` (which refuses non-float
/// dtypes with a clear error and copies only when it must).
pub fn float<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
    let py = obj.py();
    py.import("avoid_everything._arrays")?
        .call_method1("array", (obj, name, numpy::dtype::<T>(py)))?
        .extract::<PyReadonlyArrayDyn<'py, T>>()
        .map_err(PyErr::from)
}

/// A readonly array's data and shape, the shape checked against `expect`
/// (`None`: any length on that axis).
pub fn view<'a, T: Element>(
    a: &'a PyReadonlyArrayDyn<'_, T>,
    what: &str,
    expect: &[Option<usize>],
) -> PyResult<(&'a [T], Vec<usize>)> {
    let shape = a.shape().to_vec();
    let fits = shape.len() == expect.len()
        && shape
            .iter()
            .zip(expect)
            .all(|(s, e)| e.is_none_or(|e| e == *s));
    if !fits {
        let want: Vec<String> = expect
            .iter()
            .map(|e| e.map_or("n".to_string(), |e| e.to_string()))
            .collect();
        return Err(invalid(
            what,
            format!("has shape {shape:?}; expected [{}]", want.join(", ")),
        ));
    }
    let data = a
        .as_slice()
        .map_err(|_| invalid(what, "must be a C-contiguous array"))?;
    Ok((data, shape))
}

/// A new array of `shape` holding `data` (row-major).
pub fn new_array<'py, T: Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray::from_vec(py, data).reshape(shape.to_vec())
}

/// A row-major 4 × 4 (numpy's layout) as a glam matrix.
pub fn mat4(rows: &[f64]) -> DMat4 {
    let mut a = [0.0; 16];
    a.copy_from_slice(&rows[..16]);
    DMat4::from_cols_array(&a).transpose()
}

/// A glam matrix as 16 row-major values.
pub fn rows(m: &DMat4) -> [f64; 16] {
    m.transpose().to_cols_array()
}
