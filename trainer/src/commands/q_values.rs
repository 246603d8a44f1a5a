//! `wdrq q-values`: a model's Q-values and greedy actions for states from a file, the
//! reference the Python package and other front ends are checked against.

use std::path::Path;

use policy_core::network::INPUTS;
use serde_json::json;

use crate::cli::QValuesArgs;
use crate::model_file::{load_network, read_model};
use crate::CliResult;

/// Reads a CSV of states: 8 finite numbers a line, `#` comments and blank lines skipped.
pub fn read_states(path: &Path) -> CliResult<Vec<[f32; INPUTS]>> {
    let text = crate::files::read_regular_to_string(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut states = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = |what: String| format!("{}:{}: {what}", path.display(), n + 1);
        let values: Vec<&str> = line.split(',').map(str::trim).collect();
        if values.len() != INPUTS {
            return Err(at(format!(
                "expected {INPUTS} comma-separated values, got {}",
                values.len()
            )));
        }
        let mut state = [0.0_f32; INPUTS];
        for (k, (slot, text)) in state.iter_mut().zip(values).enumerate() {
            *slot = text
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| at(format!("value {} ({text:?}) is not a finite number", k + 1)))?;
        }
        states.push(state);
    }
    if states.is_empty() {
        return Err(format!("{}: no states", path.display()));
    }
    Ok(states)
}

/// Runs `wdrq q-values`.
pub fn run(a: &QValuesArgs) -> CliResult<()> {
    let file = read_model(&a.model)?;
    let net = load_network(&file)?;
    let states = read_states(&a.states)?;
    let answers: Vec<_> = states
        .iter()
        .map(|s| net.answer_with_integers(s, false))
        .collect();
    if a.json {
        let integer = answers.first().is_some_and(|(_, ints)| ints.is_some());
        let doc = json!({
            "model": a.model.display().to_string(),
            "quant": policy_core::model::ModelView::from_bytes(&file)
                .map_err(|e| e.to_string())?
                .header()
                .quant
                .name(),
            "q": answers.iter().map(|(ans, _)| ans.q.to_vec()).collect::<Vec<_>>(),
            // The exact values: a decimal read back as f64 and then rounded to f32 can differ.
            "q_bits": answers
                .iter()
                .map(|(ans, _)| ans.q.map(f32::to_bits).to_vec())
                .collect::<Vec<_>>(),
            "q_integers": integer.then(|| answers
                .iter()
                .map(|(_, ints)| ints.map(|q| q.to_vec()).unwrap_or_default())
                .collect::<Vec<_>>()),
            "actions": answers.iter().map(|(ans, _)| ans.action).collect::<Vec<_>>(),
        });
        println!("{doc}");
    } else {
        for (ans, _) in &answers {
            let q: Vec<String> = ans.q.iter().map(|v| format!("{v:e}")).collect();
            println!("{} {}", ans.action, q.join(" "));
        }
    }
    Ok(())
}
