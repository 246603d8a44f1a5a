//! The study's presets: which models to train with which `wdrq train` flags, and how much to
//! evaluate them.

use serde::{Deserialize, Serialize};

pub use crate::cli::Preset;

/// One model of the study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSpec {
    /// File stem and JSON key.
    pub id: String,
    /// Row label in the tables.
    pub label: String,
    /// Short label for figure panels and legends.
    pub short: String,
    /// The paper row it corresponds to, if any (`dqn`, `drdqn-0`, `drdqn-0.067`).
    pub paper_row: Option<String>,
    /// Flags after `wdrq train` (without `--out`).
    pub train_flags: Vec<String>,
}

/// An evaluation noise setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalNoise {
    /// Column label.
    pub label: String,
    /// `--noise` spec (`zero`, `gaussian:0.15`, ...) or a file path.
    pub spec: String,
    /// Whether the spec is a sample file.
    pub is_file: bool,
}

/// Everything a preset fixes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PresetSpec {
    /// Which preset.
    pub preset: Preset,
    /// Models in table order.
    pub models: Vec<ModelSpec>,
    /// Evaluation episodes per model and noise setting.
    pub eval_episodes: usize,
    /// Seed shared by every evaluation, so all models see the same episodes.
    pub eval_seed: u64,
    /// Gaussian covariances of the paper's tables (0 = no noise).
    pub paper_covs: Vec<f32>,
    /// Non-Gaussian settings with the same covariance 0.15 I (the robustness table).
    pub robustness: Vec<EvalNoise>,
    /// Scenes for the oracle comparison.
    pub oracle_scenes: usize,
    /// Episodes per oracle scene.
    pub oracle_episodes_per_scene: usize,
    /// Oracle grid spacing for the many-scene comparison, metres.
    pub oracle_grid: f32,
    /// Oracle grid spacing for the flat-cost study, metres.
    pub flat_cost_grid: f32,
    /// Episodes of the flat-cost study.
    pub flat_cost_episodes: usize,
    /// Rollouts drawn in the policy figure.
    pub figure_rollouts: usize,
}

fn model(
    id: &str,
    label: &str,
    short: &str,
    paper_row: Option<&str>,
    flags: Vec<String>,
) -> ModelSpec {
    ModelSpec {
        id: id.into(),
        label: label.into(),
        short: short.into(),
        paper_row: paper_row.map(Into::into),
        train_flags: flags,
    }
}

impl PresetSpec {
    /// The spec of `preset`.
    pub fn of(preset: Preset) -> Self {
        let (dqn_steps, dr_steps, episodes) = match preset {
            Preset::Tiny => ("3000", "1500", 400),
            Preset::Quick => ("100000", "15000", 10_000),
            Preset::Medium => ("300000", "60000", 100_000),
            Preset::Paper => ("10000000", "240000", 100_000),
        };
        // The fitted recipe's gradient steps: the main job's budget from `quick` on.
        let main_steps = crate::fitted::config::MAIN_JOB_FITTED_STEPS.to_string();
        let fitted_steps = match preset {
            Preset::Tiny => "40",
            _ => main_steps.as_str(),
        };
        let fitted = |extra: &[&str]| -> Vec<String> {
            let mut v: Vec<&str> = vec!["--recipe", "fitted", "--steps", fitted_steps];
            if preset == Preset::Tiny {
                v.extend_from_slice(&[
                    "--batch",
                    "64",
                    "--walkers",
                    "16",
                    "--validate-episodes",
                    "200",
                ]);
            }
            v.extend_from_slice(extra);
            v.iter().map(|s| s.to_string()).collect()
        };
        // The paper preset averages over all 1e4 samples; the dual's candidate set grows with
        // the square of the atom count, so it uses 256 k-means atoms (radius + transport).
        let (samples, dual_samples): (&[&str], &[&str]) = match preset {
            Preset::Paper => (&["--full-samples"], &["--noise-atoms", "256"]),
            _ => (&["--noise-atoms", "64"], &["--noise-atoms", "64"]),
        };
        let dr = |extra: &[&str], samples: &[&str]| -> Vec<String> {
            let mut v: Vec<&str> =
                vec!["--recipe", "paper", "--algo", "drdqn", "--steps", dr_steps];
            v.extend_from_slice(samples);
            v.extend_from_slice(extra);
            v.iter().map(|s| s.to_string()).collect()
        };
        let lipschitz = |method: &str| {
            dr(
                &[
                    "--epsilon",
                    "0.067",
                    "--dr-target",
                    "lipschitz",
                    "--lipschitz",
                    method,
                ],
                samples,
            )
        };
        let models = vec![
            model(
                "dqn",
                "DQN",
                "DQN",
                Some("dqn"),
                ["--recipe", "paper", "--algo", "dqn", "--steps", dqn_steps]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
            ),
            model(
                "drdqn-eps0",
                "DRDQN, eps 0",
                "DRDQN eps 0",
                Some("drdqn-0"),
                // At eps 0 both targets are the sample average; the Lipschitz path skips the
                // dual's candidate set.
                dr(&["--epsilon", "0", "--dr-target", "lipschitz"], samples),
            ),
            model(
                "drdqn-lipschitz-lipsdp",
                "DRDQN, eps 0.067, Lipschitz penalty (lipsdp-layer)",
                "DRDQN Lipschitz",
                Some("drdqn-0.067"),
                lipschitz("lipsdp-layer"),
            ),
            model(
                "drdqn-lipschitz-naivepos",
                "DRDQN, eps 0.067, Lipschitz penalty (naive-position)",
                "DRDQN Lipschitz naive",
                None,
                lipschitz("naive-position"),
            ),
            model(
                "drdqn-dual",
                "DRDQN, eps 0.067, Wasserstein dual",
                "DRDQN dual",
                None,
                dr(&["--epsilon", "0.067", "--dr-target", "dual"], dual_samples),
            ),
            model(
                "fitted-eps0",
                "Fitted recipe, eps 0 (sample average)",
                "fitted eps 0",
                None,
                fitted(&["--epsilon", "0"]),
            ),
            model(
                "fitted",
                "Fitted recipe, eps 0.067, Wasserstein dual (the wdrq train default)",
                "fitted",
                None,
                fitted(&[]),
            ),
        ];
        let noise = |label: &str, spec: &str| EvalNoise {
            label: label.into(),
            spec: spec.into(),
            is_file: false,
        };
        let (oracle_scenes, oracle_eps, oracle_grid, fc_grid, fc_eps) = match preset {
            Preset::Tiny => (2, 10, 0.5, 0.5, 200),
            Preset::Quick => (40, 10, 0.25, 0.1, 2_000),
            Preset::Medium => (200, 20, 0.25, 0.1, 10_000),
            Preset::Paper => (1_000, 20, 0.25, 0.1, 10_000),
        };
        Self {
            preset,
            models,
            eval_episodes: episodes,
            eval_seed: 20_261_213,
            paper_covs: vec![0.0, 0.15, 0.3],
            robustness: vec![
                noise("Gaussian 0.15", "gaussian:0.15"),
                noise("Laplace 0.15", "laplace:0.15"),
                noise("uniform 0.15", "uniform:0.15"),
                noise("mixture 0.15", "mixture:0.15"),
                noise("drift 0.15, bias (0.1, -0.1)", "drift:0.15:0.1,-0.1"),
                noise("Gaussian 0.3", "gaussian:0.3"),
            ],
            oracle_scenes,
            oracle_episodes_per_scene: oracle_eps,
            oracle_grid,
            flat_cost_grid: fc_grid,
            flat_cost_episodes: fc_eps,
            figure_rollouts: 24,
        }
    }
}
