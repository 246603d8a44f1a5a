//! The CLI's own parser and JSON, from Python: keywords become `wdrq` flags, and what a
//! command reports (serde values) becomes Python dicts and lists.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::cli::Command;

use crate::errors::{to_py, wdrq_error};

/// `json.loads(text)`: serde's output as Python dicts and lists.
pub fn json_to_py<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(to_py)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The CLI arguments a Python call's keywords stand for: `foo_bar=v` is `--foo-bar v`, `True`
/// a bare flag, `False` and `None` nothing, a list one flag per element.
pub fn cli_args(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let mut args = Vec::new();
    let Some(kwargs) = kwargs else {
        return Ok(args);
    };
    for (key, value) in kwargs.iter() {
        let flag = format!("--{}", key.extract::<String>()?.replace('_', "-"));
        if value.is_none() {
            continue;
        }
        if let Ok(b) = value.cast::<pyo3::types::PyBool>() {
            if b.is_true() {
                args.push(flag);
            }
            continue;
        }
        if value.is_instance_of::<pyo3::types::PyList>()
            || value.is_instance_of::<pyo3::types::PyTuple>()
        {
            for item in value.try_iter()? {
                args.push(flag.clone());
                args.push(item?.str()?.to_string());
            }
            continue;
        }
        args.push(flag);
        args.push(value.str()?.to_string());
    }
    Ok(args)
}

/// Parses `wdrq <words...>` with the CLI's own parser; its message becomes the error.
pub fn parse_cli(words: Vec<String>) -> PyResult<Command> {
    use clap::Parser as _;
    let argv = std::iter::once("wdrq".to_string()).chain(words);
    trainer::cli::Cli::try_parse_from(argv)
        .map(|c| c.command)
        .map_err(|e| wdrq_error(e.render().to_string().trim_end().to_string()))
}
