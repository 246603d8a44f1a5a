//! The package's one exception type, carrying the Rust error's message.

use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

pyo3::create_exception!(
    wdrq,
    WdrqError,
    PyValueError,
    "A wdrq operation refused its input; the message names the file, line or field."
);

/// A [`WdrqError`] with `message`.
pub fn wdrq_error(message: impl Into<String>) -> PyErr {
    WdrqError::new_err(message.into())
}

/// Maps any displayable error to a [`WdrqError`].
pub fn to_py<E: std::fmt::Display>(e: E) -> PyErr {
    wdrq_error(e.to_string())
}
