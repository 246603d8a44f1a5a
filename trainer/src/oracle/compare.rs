//! Oracle versus learned policies over many scenes, and the flat-cost study.
//!
//! Episodes run through [`evaluate_with`] on a [`SceneGenerator::Fixed`] scene, i.e. the
//! exact mechanics of `wdrq eval` (start uniform in the scene's free space, 50 steps,
//! smoothed reward, noise drawn per step from the episode's own generator). Every policy
//! of a scene gets the same evaluation seed, so all of them face the same starts and the
//! same noise sequence.
//!
//! The scenes of [`compare`] are drawn from the given generator; the start that comes
//! with each draw is discarded and the scene's episodes start uniformly in its free space
//! (so with `authors` the goal is not conditioned on each start as in `wdrq eval`). Every
//! scene's oracle uses the same true-noise sample set (`config.oracle.seed`), like a
//! learner's fixed sample set.

use super::solve::{solve, SolveReport};
use super::{OracleConfig, OracleError};
use crate::env::episode::STATE_LEN;
use crate::env::eval::MAX_EPISODES;
use crate::env::{
    episode_rng, evaluate_with, EvalConfig, EvalReport, SceneGenerator, EPISODE_STEPS, EVAL_LAMBDA,
};
use crate::noise::NoiseSource;
use crate::rng::mix64;
use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use policy_core::scene::Scene;
use rayon::prelude::*;
use std::time::Instant;

/// Salt of the scene-drawing stream, distinct from every episode stream.
const SCENE_SALT: u64 = 0x6f72_6163_6c65_0002;

/// A policy over the simulator's 8-float state, as [`evaluate_with`] takes it.
pub type Policy<'a> = dyn Fn(&[f32; STATE_LEN]) -> usize + Sync + 'a;

/// Settings of [`compare`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CompareConfig {
    /// Scenes drawn from the generator (>= 1).
    pub scenes: usize,
    /// Episodes per scene and policy (>= 1).
    pub episodes_per_scene: usize,
    /// Goal-distance bound passed to the generator.
    pub lambda: f32,
    /// Step limit per episode.
    pub max_steps: usize,
    /// Master seed of scenes and episodes.
    pub seed: u64,
    /// The per-scene value iteration.
    pub oracle: OracleConfig,
}

impl CompareConfig {
    /// Evaluation defaults (`lambda = 20`, 50 steps) and a 0.25 grid for many scenes.
    pub fn new(scenes: usize, episodes_per_scene: usize, seed: u64) -> Self {
        Self {
            scenes,
            episodes_per_scene,
            lambda: EVAL_LAMBDA,
            max_steps: EPISODE_STEPS,
            seed,
            oracle: OracleConfig {
                grid: 0.25,
                ..OracleConfig::default()
            },
        }
    }
}

/// Outcome fractions of one policy over all its episodes.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PolicyOutcome {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that ended in the goal.
    pub reached: f64,
    /// Fraction that ended in an obstacle or outside the map.
    pub collided: f64,
    /// Fraction that hit the step limit.
    pub wandered: f64,
    /// Mean total undiscounted smoothed reward per episode.
    pub reward_mean: f64,
}

impl PolicyOutcome {
    /// The fractions of one evaluation report.
    pub fn from_report(r: &EvalReport) -> Self {
        Self::default().merged(r)
    }

    /// This outcome with report `r`'s episodes added (fractions re-weighted by episodes).
    pub fn merged(self, r: &EvalReport) -> Self {
        let n = self.episodes + r.episodes;
        let (a, b) = (self.episodes as f64, r.episodes as f64);
        let mix = |x: f64, y: f64| {
            if n == 0 {
                0.0
            } else {
                (a * x + b * y) / n as f64
            }
        };
        Self {
            episodes: n,
            reached: mix(self.reached, r.reached),
            collided: mix(self.collided, r.collided),
            wandered: mix(self.wandered, r.wandered),
            reward_mean: mix(self.reward_mean, r.reward_mean),
        }
    }
}

/// One learned policy's outcome and its gap to the oracle.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolicyGap {
    /// The name it was given.
    pub name: String,
    /// Its outcome.
    pub outcome: PolicyOutcome,
    /// Oracle reached fraction minus this policy's reached fraction.
    pub gap: f64,
}

/// Result of [`compare`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CompareReport {
    /// Scenes evaluated.
    pub scenes: usize,
    /// Episodes per scene and policy.
    pub episodes_per_scene: usize,
    /// The oracle's outcome.
    pub oracle: PolicyOutcome,
    /// Each learned policy, in the order given.
    pub policies: Vec<PolicyGap>,
    /// Mean value-iteration sweeps per scene.
    pub iterations_mean: f64,
    /// Most sweeps any scene needed.
    pub iterations_max: usize,
    /// Scenes whose value iteration hit `max_iterations` before the tolerance.
    pub unconverged_scenes: usize,
    /// Wall time of the whole comparison.
    pub seconds: f64,
    /// Wall time per scene (`seconds / scenes`; scenes run in parallel).
    pub seconds_per_scene: f64,
}

/// One scene's reports: the oracle's first, then one per learned policy.
struct SceneResult {
    reports: Vec<EvalReport>,
    solve: SolveReport,
}

/// Most scenes one comparison solves: each is a full value iteration (about a second on
/// the 0.25 grid), so 1e5 is already a day of work.
pub const MAX_SCENES: usize = 100_000;
/// Longest episode a comparison runs.
const MAX_EPISODE_STEPS: usize = 1_000_000;

fn check_counts(config: &CompareConfig) -> Result<(), OracleError> {
    let bad = |name, reason: &str| OracleError::InvalidConfig {
        name,
        reason: reason.into(),
    };
    if config.scenes == 0 || config.scenes > MAX_SCENES {
        return Err(bad("scenes", &format!("need 1 to {MAX_SCENES} scenes")));
    }
    if config.episodes_per_scene == 0 || config.episodes_per_scene > MAX_EPISODES {
        return Err(bad(
            "episodes_per_scene",
            &format!("need 1 to {MAX_EPISODES} episodes"),
        ));
    }
    if config.max_steps > MAX_EPISODE_STEPS {
        return Err(bad(
            "max_steps",
            &format!("at most {MAX_EPISODE_STEPS} steps"),
        ));
    }
    if config.max_steps == 0 {
        return Err(bad("max_steps", "an episode needs at least one step"));
    }
    if !(config.lambda.is_finite() && config.lambda >= 0.0) {
        return Err(bad("lambda", "must be finite and >= 0"));
    }
    config.oracle.validate()
}

/// The evaluation settings of scene `index`: one seed shared by every policy.
fn scene_eval(config: &CompareConfig, index: usize) -> EvalConfig {
    EvalConfig {
        episodes: config.episodes_per_scene,
        lambda: config.lambda,
        max_steps: config.max_steps,
        seed: mix64(config.seed ^ mix64(index as u64 + 1)),
    }
}

/// Solves `config.scenes` scenes from `generator` with the true `noise` and evaluates the
/// oracle and every named policy on each; deterministic given `config.seed`.
pub fn compare(
    policies: &[(&str, &Policy<'_>)],
    generator: &SceneGenerator,
    noise: &NoiseSource,
    reward: &RewardParams,
    dynamics: &Dynamics,
    config: &CompareConfig,
) -> Result<CompareReport, OracleError> {
    let start = Instant::now();
    check_counts(config)?;
    generator.validate()?;
    noise
        .validate()
        .map_err(|e| OracleError::Noise(e.to_string()))?;
    let results: Vec<Result<SceneResult, OracleError>> = (0..config.scenes)
        .into_par_iter()
        .map(|index| {
            let mut rng = episode_rng(config.seed ^ SCENE_SALT, index as u64);
            let (scene, _) = generator.sample(&mut rng, config.lambda)?;
            let sol = solve(&scene, dynamics, reward, noise, &config.oracle)?;
            let fixed = SceneGenerator::Fixed(scene);
            let eval = scene_eval(config, index);
            let oracle_policy = sol.policy();
            let mut reports = Vec::with_capacity(policies.len() + 1);
            for policy in std::iter::once(&oracle_policy as &Policy<'_>)
                .chain(policies.iter().map(|(_, p)| *p))
            {
                reports.push(evaluate_with(
                    policy, &eval, &fixed, noise, reward, dynamics,
                )?);
            }
            Ok(SceneResult {
                reports,
                solve: *sol.report(),
            })
        })
        .collect();
    let mut outcomes = vec![PolicyOutcome::default(); policies.len() + 1];
    let (mut iterations, mut iterations_max, mut unconverged) = (0_usize, 0_usize, 0_usize);
    for result in results {
        let scene = result?;
        for (o, r) in outcomes.iter_mut().zip(&scene.reports) {
            *o = o.merged(r);
        }
        iterations += scene.solve.iterations;
        iterations_max = iterations_max.max(scene.solve.iterations);
        unconverged += usize::from(!scene.solve.converged);
    }
    let oracle = outcomes[0];
    let policies = policies
        .iter()
        .zip(&outcomes[1..])
        .map(|((name, _), outcome)| PolicyGap {
            name: (*name).to_string(),
            outcome: *outcome,
            gap: oracle.reached - outcome.reached,
        })
        .collect();
    let seconds = start.elapsed().as_secs_f64();
    Ok(CompareReport {
        scenes: config.scenes,
        episodes_per_scene: config.episodes_per_scene,
        oracle,
        policies,
        iterations_mean: iterations as f64 / config.scenes as f64,
        iterations_max,
        unconverged_scenes: unconverged,
        seconds,
        seconds_per_scene: seconds / config.scenes as f64,
    })
}

/// One row of the flat-cost study.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlatCostRow {
    /// The flat cost subtracted per step.
    pub flat_cost: f32,
    /// The greedy oracle's outcome.
    pub outcome: PolicyOutcome,
    /// The value iteration behind it.
    pub solve: SolveReport,
}

/// The optimal greedy policy's outcome on `scene` for each flat cost; every cost is
/// evaluated with the same episodes (`eval`'s seed), so rows differ only by the policy.
pub fn flat_cost_table(
    costs: &[f32],
    scene: &Scene<2>,
    noise: &NoiseSource,
    reward: &RewardParams,
    dynamics: &Dynamics,
    oracle: &OracleConfig,
    eval: &EvalConfig,
) -> Result<Vec<FlatCostRow>, OracleError> {
    if costs.is_empty() {
        return Err(OracleError::InvalidConfig {
            name: "costs",
            reason: "need at least one flat cost".into(),
        });
    }
    if eval.episodes == 0 {
        return Err(OracleError::InvalidConfig {
            name: "episodes",
            reason: "need at least one episode".into(),
        });
    }
    let fixed = SceneGenerator::Fixed(scene.clone());
    costs
        .iter()
        .map(|&flat_cost| {
            let config = OracleConfig {
                flat_cost,
                ..*oracle
            };
            let sol = solve(scene, dynamics, reward, noise, &config)?;
            let report = evaluate_with(&sol.policy(), eval, &fixed, noise, reward, dynamics)?;
            Ok(FlatCostRow {
                flat_cost,
                outcome: PolicyOutcome::from_report(&report),
                solve: *sol.report(),
            })
        })
        .collect()
}
