//! `wdrq.evaluate`: the evaluator of `wdrq eval`, for a `Model` or any Python callable.

use std::sync::Mutex;

use numpy::PyArrayMethods as _;
use policy_core::actions::NULL_ACTION;
use policy_core::network::INPUTS;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::env::eval::EvalOutput;
use trainer::env::{evaluate_batched, BatchPolicy, EvalConfig, EvalReport};
use trainer::pool::in_pool;

use crate::arrays::rows_out;
use crate::cli::json_to_py;
use crate::errors::{to_py, wdrq_error};
use crate::model::Model;
use crate::settings::Simulation;

/// Evaluates `policy` greedily over `episodes` episodes and returns what `wdrq eval --json`
/// prints: `{"model", "quant", "quantized_on_the_fly", "report": {...}}`.
///
/// `policy` is a `Model` (run at Rust speed on `threads` threads, all cores by default) or a
/// callable taking an `(n, 8)` float32 array of non-terminal states and returning `n` action
/// indices (called from one thread, in a fixed order, unless `threads` says otherwise). The
/// simulation keywords are `Env`'s; a model's reward and dynamics apply, as in `wdrq eval`.
#[pyfunction]
#[pyo3(signature = (policy, episodes = 10_000, *, seed = 1, threads = None, **kwargs))]
pub fn evaluate<'py>(
    py: Python<'py>,
    policy: &Bound<'py, PyAny>,
    episodes: usize,
    seed: u64,
    threads: Option<usize>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let options = PyDict::new(py);
    if let Some(k) = kwargs {
        options.update(k.as_mapping())?;
    }
    let model = policy.cast::<Model>().ok();
    if let Some(m) = &model {
        if options.contains("model")? {
            return Err(wdrq_error(
                "model: the evaluated Model's reward and dynamics apply; do not pass model=",
            ));
        }
        options.set_item("model", m)?;
    }
    let sim = Simulation::from_kwargs(Some(&options), &[])?;
    let config = EvalConfig {
        episodes,
        lambda: sim.lambda,
        max_steps: sim.max_steps,
        seed,
    };
    let (name, quant, report) = match model {
        Some(m) => {
            let m = m.get();
            let net = m.network();
            let batch = |states: &[[f32; INPUTS]], actions: &mut [usize]| {
                for (s, a) in states.iter().zip(actions.iter_mut()) {
                    *a = net.action(s);
                }
            };
            let report = run(py, &batch, threads, &config, &sim)?;
            (m.name(), m.header().quant.name(), report)
        }
        None => {
            if !policy.is_callable() {
                return Err(pyo3::exceptions::PyTypeError::new_err(
                    "policy: expected a wdrq.Model or a callable mapping (n, 8) states to n actions",
                ));
            }
            let callable = policy.clone().unbind();
            let failure: Mutex<Option<PyErr>> = Mutex::new(None);
            let batch = |states: &[[f32; INPUTS]], actions: &mut [usize]| {
                let mut failed = failure.lock().unwrap_or_else(|p| p.into_inner());
                if failed.is_some() {
                    actions.fill(NULL_ACTION);
                    return;
                }
                let asked = Python::attach(|py| ask(py, &callable, states, actions));
                if let Err(e) = asked {
                    *failed = Some(e);
                    actions.fill(NULL_ACTION);
                }
            };
            let report = run(py, &batch, Some(threads.unwrap_or(1)), &config, &sim);
            if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
                return Err(e);
            }
            let report = report?;
            ("<callable>".to_string(), "python", report)
        }
    };
    let out = EvalOutput {
        model: name,
        quant,
        quantized_on_the_fly: false,
        report,
    };
    json_to_py(py, &serde_json::to_value(&out).map_err(to_py)?)
}

/// The evaluator on `threads` threads with the GIL released.
fn run(
    py: Python<'_>,
    policy: &BatchPolicy<'_>,
    threads: Option<usize>,
    config: &EvalConfig,
    sim: &Simulation,
) -> PyResult<EvalReport> {
    py.detach(|| {
        in_pool(threads, || {
            evaluate_batched(
                policy,
                config,
                &sim.generator,
                &sim.noise,
                &sim.reward,
                &sim.dynamics,
            )
        })
    })
    .map_err(wdrq_error)?
    .map_err(to_py)
}

/// Calls the Python policy on `states` and checks its `n` answers.
fn ask(
    py: Python<'_>,
    callable: &Py<PyAny>,
    states: &[[f32; INPUTS]],
    actions: &mut [usize],
) -> PyResult<()> {
    let flat: Vec<f32> = states.iter().flatten().copied().collect();
    let array = rows_out(py, flat, INPUTS, false)?;
    let answer = callable.bind(py).call1((array,))?;
    let np = py.import("numpy")?;
    let answer = np.call_method1("asarray", (answer, np.getattr("int64")?))?;
    let answer: numpy::PyReadonlyArrayDyn<'_, i64> = answer.extract()?;
    let values = answer.to_vec().map_err(to_py)?;
    if values.len() != actions.len() {
        return Err(wdrq_error(format!(
            "policy: returned {} actions for {} states",
            values.len(),
            actions.len()
        )));
    }
    for (a, &v) in actions.iter_mut().zip(&values) {
        *a = usize::try_from(v)
            .ok()
            .filter(|&a| a < policy_core::actions::ACTION_COUNT)
            .ok_or_else(|| wdrq_error(format!("policy: action {v} is not in 0..9")))?;
    }
    Ok(())
}
