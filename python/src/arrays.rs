//! numpy arrays in and out: states as `(N, 8)` float32, one row per state.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use policy_core::network::INPUTS;
use pyo3::prelude::*;

use crate::errors::wdrq_error;

/// States read from an array-like of shape `(N, 8)` or `(8,)`; `single` is true for the latter.
pub struct States {
    /// One row per state.
    pub rows: Vec<[f32; INPUTS]>,
    /// The input was one state, so the output drops its batch axis.
    pub single: bool,
}

/// Converts any array-like (lists, float64 arrays, views) to contiguous float32 states.
pub fn states_of(obj: &Bound<'_, PyAny>) -> PyResult<States> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let array = np.call_method1("ascontiguousarray", (obj, np.getattr("float32")?))?;
    let array: PyReadonlyArrayDyn<'_, f32> = array.extract()?;
    let shape = array.shape().to_vec();
    let single = match shape.as_slice() {
        [n] if *n == INPUTS => true,
        [_, n] if *n == INPUTS => false,
        _ => {
            return Err(wdrq_error(format!(
                "states: expected shape (N, {INPUTS}) or ({INPUTS},), got {shape:?}"
            )))
        }
    };
    let flat = array
        .as_slice()
        .map_err(|e| wdrq_error(format!("states: {e}")))?;
    let rows = flat
        .chunks_exact(INPUTS)
        .map(|c| {
            let mut row = [0.0; INPUTS];
            row.copy_from_slice(c);
            row
        })
        .collect();
    Ok(States { rows, single })
}

/// A `(N, W)` array of `values` (row-major), or `(W,)` when `single`.
pub fn rows_out<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    width: usize,
    single: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if single {
        return Ok(PyArray1::from_vec(py, values).into_any());
    }
    let n = values.len() / width.max(1);
    let array =
        Array2::from_shape_vec((n, width), values).map_err(|e| wdrq_error(e.to_string()))?;
    Ok(array.into_pyarray(py).into_any())
}

/// One action per state: an `(N,)` int64 array, or a Python int for a single state.
pub fn column_out(py: Python<'_>, values: Vec<i64>, single: bool) -> PyResult<Bound<'_, PyAny>> {
    if single {
        let first = values
            .first()
            .copied()
            .ok_or_else(|| wdrq_error("no state given"))?;
        return Ok(first.into_pyobject(py)?.into_any());
    }
    Ok(PyArray1::from_vec(py, values).into_any())
}

/// A `(N, 2)` float32 array-like of noise samples.
pub fn pairs_of(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[f32; 2]>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let array = np.call_method1("ascontiguousarray", (obj, np.getattr("float32")?))?;
    let array: PyReadonlyArrayDyn<'_, f32> = array.extract()?;
    if array.ndim() != 2 || array.shape()[1] != 2 {
        return Err(wdrq_error(format!(
            "{what}: expected shape (N, 2), got {:?}",
            array.shape()
        )));
    }
    let flat = array
        .as_slice()
        .map_err(|e| wdrq_error(format!("{what}: {e}")))?;
    Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
}
