//! `wdrq._wdrq`: the native half of the `wdrq` Python package.
//!
//! Everything here is a thin binding: the network is policy-core's [`Network`], the simulator
//! and the evaluator are the trainer's `env`, the quantizer and the importer are the trainer's,
//! and training is `wdrq train` itself, driven with the CLI's own options. The pure-Python half
//! (`python/wdrq/`) adds the Gymnasium classes around `EnvCore` and `VectorEnvCore`.
//!
//! [`Network`]: policy_core::network::Network

use pyo3::prelude::*;

mod arrays;
mod cli;
mod env;
mod errors;
mod evaluate;
mod model;
mod settings;
mod train;

pub use errors::WdrqError;

/// The extension module.
#[pymodule]
fn _wdrq(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("WdrqError", py.get_type::<WdrqError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("STATE_LEN", policy_core::network::INPUTS)?;
    m.add("ACTION_COUNT", policy_core::network::OUTPUTS)?;
    m.add("NULL_ACTION", policy_core::actions::NULL_ACTION)?;
    m.add("EPISODE_STEPS", trainer::env::EPISODE_STEPS)?;
    m.add("FORMATS", policy_core::header::Quantization::NAMES.to_vec())?;
    m.add_class::<model::Model>()?;
    m.add_class::<env::EnvCore>()?;
    m.add_class::<env::VectorEnvCore>()?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    Ok(())
}
