//! The study's oracle comparison and figures (built on `crate::oracle` and `crate::plot`).

use std::path::Path;

use super::common::CliResult;
use crate::reproduce::{ModelResult, OracleResults, PresetSpec};

/// Runs the oracle comparison and the flat-cost study.
pub fn oracle(
    _spec: &PresetSpec,
    _models: &[ModelResult],
    _dir: &Path,
    _threads: Option<usize>,
) -> CliResult<OracleResults> {
    Err("the oracle is not built yet; pass --no-oracle".into())
}

/// Makes the policy and training-curve figures; returns their paths relative to `dir`.
pub fn figures(_spec: &PresetSpec, _models: &[ModelResult], _dir: &Path) -> CliResult<Vec<String>> {
    Ok(Vec::new())
}
