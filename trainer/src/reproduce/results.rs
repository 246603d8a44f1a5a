//! `results.json`: everything a study measured, the one source the tables and the results
//! page are generated from.

use serde::{Deserialize, Serialize};

use crate::env::EvalReport;

use super::preset::PresetSpec;

/// The machine a study ran on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// Logical CPUs available to the process.
    pub cores: usize,
    /// `model name` from /proc/cpuinfo, or "unknown".
    pub cpu_model: String,
    /// `std::env::consts::OS` / `ARCH`.
    pub os: String,
}

impl Machine {
    /// Reads this machine's description.
    pub fn this() -> Self {
        let cpu_model = crate::files::read_regular_to_string(std::path::Path::new("/proc/cpuinfo"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|m| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        Self {
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            cpu_model,
            os: format!("{}-{}", std::env::consts::OS, std::env::consts::ARCH),
        }
    }
}

/// One evaluation of one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Column label.
    pub noise: String,
    /// The noise spec evaluated.
    pub spec: String,
    /// The outcome.
    pub report: EvalReport,
}

/// What training one model produced and how it did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelResult {
    /// Key (file stem).
    pub id: String,
    /// Row label.
    pub label: String,
    /// Short label for figures.
    #[serde(default)]
    pub short: String,
    /// Matching paper row.
    pub paper_row: Option<String>,
    /// The exact command that trained it.
    pub train_command: String,
    /// `dqn` or `drdqn`.
    pub algo: String,
    /// `lipschitz` or `dual` (DRDQN).
    pub dr_target: Option<String>,
    /// Lipschitz estimator (DRDQN).
    pub lipschitz_method: Option<String>,
    /// How the radius was chosen, e.g. `given 0.067`.
    pub radius_rule: Option<String>,
    /// Radius used, before the atoms' transport cost.
    pub epsilon: f64,
    /// `L_h` at the last sync (DRDQN).
    pub final_l_h: Option<f64>,
    /// `eps * L_h` at the last sync: the Lipschitz target's flat cost a step (DRDQN).
    pub final_penalty: Option<f64>,
    /// Mean robust gap (nominal minus target) over the last quarter of training, or the last
    /// window if that is longer (DRDQN).
    pub late_robust_gap: Option<f64>,
    /// Mean dual multiplier over the same late windows (DRDQN).
    pub late_lambda: Option<f64>,
    /// Steps trained.
    pub steps: u64,
    /// Training wall time in seconds.
    pub train_seconds: f64,
    /// Model file, relative to the study directory.
    pub model_file: String,
    /// Evaluations: the paper's Gaussian columns first, then the robustness columns.
    pub evals: Vec<EvalRow>,
    /// The preset model this row trained, when the study trained several seeds of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
    /// The training seed, when the study trained several seeds of each model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl ModelResult {
    /// Whether this row is preset model `id` (any of its seeds, when there are several).
    pub fn is(&self, id: &str) -> bool {
        self.id == id || self.group.as_deref() == Some(id)
    }

    /// The evaluation with column label `noise`.
    pub fn eval(&self, noise: &str) -> Option<&EvalReport> {
        self.evals
            .iter()
            .find(|e| e.noise == noise)
            .map(|e| &e.report)
    }
}

/// One row of the flat-cost study: the optimal policy under a constant cost a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlatCostRow {
    /// Cost subtracted every step.
    pub cost: f64,
    /// Fraction of episodes that reached the goal.
    pub reached: f64,
    /// Fraction that collided.
    pub collided: f64,
    /// Fraction that did neither.
    pub wandered: f64,
}

/// A learned policy against the value-iteration oracle on the same scenes and episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleRow {
    /// Row label (a model label, or "oracle").
    pub label: String,
    /// Fraction reached.
    pub reached: f64,
    /// Fraction collided.
    pub collided: f64,
    /// Fraction wandered.
    pub wandered: f64,
    /// Mean episode return.
    pub mean_return: f64,
    /// Oracle reached minus this row's reached, percentage points.
    pub gap_pp: f64,
}

/// The oracle part of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleResults {
    /// Scenes compared.
    pub scenes: usize,
    /// Episodes per scene.
    pub episodes_per_scene: usize,
    /// Grid spacing of the value iteration, metres.
    pub grid: f32,
    /// Noise the oracle planned with and every policy was evaluated under.
    pub noise: String,
    /// The oracle first, then every model.
    pub rows: Vec<OracleRow>,
    /// Wall time in seconds.
    pub seconds: f64,
    /// The flat-cost study on the paper scene.
    pub flat_cost: Vec<FlatCostRow>,
    /// Its grid spacing.
    pub flat_cost_grid: f32,
    /// Its episodes.
    pub flat_cost_episodes: usize,
}

/// Everything one `wdrq reproduce` run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// The preset and its full spec.
    pub spec: PresetSpec,
    /// The command line that produced this file.
    pub command: String,
    /// When the run finished (UTC, RFC 3339-like).
    pub finished_utc: String,
    /// Wall time of the invocation that finished the study, seconds.
    pub wall_seconds: f64,
    /// Sum of the models' training times, seconds; a model resumed from a checkpoint counts
    /// only the invocation that finished it.
    pub train_seconds_total: f64,
    /// The machine.
    pub machine: Machine,
    /// Per-model results in table order.
    pub models: Vec<ModelResult>,
    /// The oracle comparison and flat-cost study, if run.
    pub oracle: Option<OracleResults>,
    /// Figure files, relative to the study directory.
    pub figures: Vec<String>,
    /// What the run left out and why (e.g. the authors' networks were not found).
    #[serde(default)]
    pub notes: Vec<String>,
}

/// Column label of a Gaussian evaluation with covariance `cov`.
pub fn gaussian_label(cov: f32) -> String {
    if cov == 0.0 {
        "Sigma 0".into()
    } else {
        format!("Sigma {cov}")
    }
}

/// Formats a Unix time as `YYYY-MM-DD HH:MM:SS UTC` without a date crate.
pub fn utc_string(unix_seconds: u64) -> String {
    let days = unix_seconds / 86_400;
    let secs = unix_seconds % 86_400;
    // Civil-from-days (Howard Hinnant's algorithm), valid for the Gregorian calendar.
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        secs / 3600,
        secs % 3600 / 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_string_matches_known_dates() {
        assert_eq!(utc_string(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc_string(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc_string(1_797_188_400), "2026-12-13 19:00:00 UTC");
    }
}
