//! The study's oracle comparison and figures (built on `crate::oracle` and `crate::plot`).

use std::path::Path;
use std::time::Instant;

use policy_core::actions::policy_action;
use policy_core::dynamics::Dynamics;
use policy_core::model::ModelView;
use policy_core::network::{HIDDEN, INPUTS, OUTPUTS};
use policy_core::reward::RewardParams;
use policy_core::scene::Scene;

use super::study::{CURVES_FIGURE_SIZE, POLICY_FIGURE_SIZE};
use crate::env::{EvalConfig, SceneGenerator};
use crate::model_file::{load_network, read_model};
use crate::noise::{NoiseDist, NoiseSource};
use crate::oracle::{compare, flat_cost_table, CompareConfig, OracleConfig, Policy};
use crate::plot::{
    policy_figure, read_curves_dir, training_curves, ImageSize, NamedLog, PlotModel,
    PolicyFigureOptions,
};
use crate::pool::in_pool;
use crate::reproduce::{FlatCostRow, ModelResult, OracleResults, OracleRow, PresetSpec};
use crate::train::TrainLog;
use crate::CliResult;

/// The flat costs a step of the study: 0, the paper's eps times L_r = 5 at a tenth and in
/// full, and the authors' code's effective scale.
pub const FLAT_COSTS: [f32; 4] = [0.0, 0.0335, 0.335, 2.0];

/// The noise the oracle plans with and every policy is compared under.
const ORACLE_NOISE: &str = "gaussian:0.15";

/// Runs the oracle comparison and the flat-cost study.
pub fn oracle(
    spec: &PresetSpec,
    models: &[ModelResult],
    dir: &Path,
    threads: Option<usize>,
) -> CliResult<OracleResults> {
    let started = Instant::now();
    let dist: NoiseDist = ORACLE_NOISE.parse().map_err(|e| format!("{e}"))?;
    let noise = NoiseSource::Dist(dist);
    let files: Vec<Vec<u8>> = models
        .iter()
        .map(|m| read_model(&dir.join(&m.model_file)))
        .collect::<CliResult<_>>()?;
    let views: Vec<ModelView<'_>> = files
        .iter()
        .map(|b| ModelView::from_bytes(b).map_err(|e| e.to_string()))
        .collect::<CliResult<_>>()?;
    let nets = views
        .iter()
        .map(|v| {
            v.f32_mlp::<INPUTS, HIDDEN, HIDDEN, OUTPUTS>()
                .map_err(|e| e.to_string())
        })
        .collect::<CliResult<Vec<_>>>()?;
    let policies: Vec<Box<Policy<'_>>> = nets
        .iter()
        .map(|net| {
            Box::new(move |s: &[f32; 8]| policy_action(&net.q_values(s), false)) as Box<Policy<'_>>
        })
        .collect();
    let named: Vec<(&str, &Policy<'_>)> = models
        .iter()
        .zip(&policies)
        .map(|(m, p)| (m.label.as_str(), p.as_ref()))
        .collect();
    let (reward, dynamics): (RewardParams, Dynamics) = views
        .first()
        .map(|v| (v.header().reward, v.header().dynamics))
        .unwrap_or_default();
    let mut config = CompareConfig::new(
        spec.oracle_scenes,
        spec.oracle_episodes_per_scene,
        spec.eval_seed,
    );
    config.oracle.grid = spec.oracle_grid;
    eprintln!(
        "reproduce: oracle on {} scenes ({} m grid)",
        spec.oracle_scenes, spec.oracle_grid
    );
    let report = in_pool(threads, || {
        compare(
            &named,
            &SceneGenerator::Authors,
            &noise,
            &reward,
            &dynamics,
            &config,
        )
    })?
    .map_err(|e| e.to_string())?;
    let o = &report.oracle;
    let mut rows = vec![OracleRow {
        label: "oracle (value iteration, true noise)".into(),
        reached: o.reached,
        collided: o.collided,
        wandered: o.wandered,
        mean_return: o.reward_mean,
        gap_pp: 0.0,
    }];
    rows.extend(report.policies.iter().map(|p| OracleRow {
        label: p.name.clone(),
        reached: p.outcome.reached,
        collided: p.outcome.collided,
        wandered: p.outcome.wandered,
        mean_return: p.outcome.reward_mean,
        gap_pp: 100.0 * p.gap,
    }));
    eprintln!(
        "reproduce: flat-cost study ({} m grid)",
        spec.flat_cost_grid
    );
    let flat = in_pool(threads, || {
        flat_cost_table(
            &FLAT_COSTS,
            &Scene::<2>::paper_default(),
            &noise,
            &reward,
            &dynamics,
            &OracleConfig {
                grid: spec.flat_cost_grid,
                ..OracleConfig::default()
            },
            &EvalConfig::new(spec.flat_cost_episodes, spec.eval_seed),
        )
    })?
    .map_err(|e| e.to_string())?;
    Ok(OracleResults {
        scenes: report.scenes,
        episodes_per_scene: report.episodes_per_scene,
        grid: spec.oracle_grid,
        noise: ORACLE_NOISE.into(),
        rows,
        seconds: started.elapsed().as_secs_f64(),
        flat_cost: flat
            .iter()
            .map(|r| FlatCostRow {
                cost: r.flat_cost as f64,
                reached: r.outcome.reached,
                collided: r.outcome.collided,
                wandered: r.outcome.wandered,
            })
            .collect(),
        flat_cost_grid: spec.flat_cost_grid,
        flat_cost_episodes: spec.flat_cost_episodes,
    })
}

/// A model's Q-values as a closure, as the plot module takes them.
type QFn<'a> = dyn Fn(&[f32; 8]) -> [f32; 9] + Sync + 'a;

/// The models drawn side by side in the policy figure (the paper's Figure 1 and the dual).
const FIGURE_MODELS: [&str; 3] = ["dqn", "drdqn-lipschitz-lipsdp", "drdqn-dual"];

/// Makes the policy and training-curve figures; returns their paths relative to `dir`.
pub fn figures(spec: &PresetSpec, models: &[ModelResult], dir: &Path) -> CliResult<Vec<String>> {
    let chosen: Vec<&ModelResult> = FIGURE_MODELS
        .iter()
        .filter_map(|id| models.iter().find(|m| m.is(id)))
        .collect();
    let files: Vec<Vec<u8>> = chosen
        .iter()
        .map(|m| read_model(&dir.join(&m.model_file)))
        .collect::<CliResult<_>>()?;
    let nets: Vec<policy_core::network::Network<'_>> = files
        .iter()
        .map(|b| load_network(b))
        .collect::<CliResult<_>>()?;
    let q_fns: Vec<Box<QFn<'_>>> = nets
        .iter()
        .map(|n| Box::new(move |s: &[f32; 8]| n.q_values(s)) as Box<_>)
        .collect();
    let plot_models: Vec<PlotModel<'_>> = chosen
        .iter()
        .zip(&q_fns)
        .map(|(m, q)| PlotModel {
            label: m.short.as_str(),
            q: q.as_ref(),
        })
        .collect();
    let mut out = Vec::new();
    let (w, h) = POLICY_FIGURE_SIZE;
    let first = files
        .first()
        .ok_or("the policy figure needs the dqn, drdqn-lipschitz-lipsdp or drdqn-dual model")?;
    let header = ModelView::from_bytes(first).map_err(|e| e.to_string())?;
    let options = PolicyFigureOptions {
        size: ImageSize::new(w, h),
        rollouts: spec.figure_rollouts,
        dynamics: header.header().dynamics,
        reward: header.header().reward,
        title: Some(format!(
            "Paper scene: greedy actions, max_a Q, {} rollouts under N(0, 0.15 I)",
            spec.figure_rollouts
        )),
        ..PolicyFigureOptions::default()
    };
    let policy_png = dir.join("figures/policy.png");
    policy_figure(
        &Scene::<2>::paper_default(),
        &plot_models,
        &options,
        &policy_png,
    )
    .map_err(|e| e.to_string())?;
    out.extend([
        "figures/policy.png".to_string(),
        "figures/policy.svg".into(),
    ]);

    // Only the paper recipe logs training episodes: the fitted recipe's validation curves are
    // in docs/LEARNING.md, and imported networks have no curves here.
    let models: Vec<&ModelResult> = models
        .iter()
        .filter(|m| m.algo == "dqn" || m.algo == "drdqn")
        .collect();
    let logs: Vec<TrainLog> = models
        .iter()
        .map(|m| {
            let curves = dir.join(&m.model_file).with_extension("curves");
            read_curves_dir(&curves).map_err(|e| e.to_string())
        })
        .collect::<CliResult<_>>()?;
    let named: Vec<NamedLog<'_>> = models
        .iter()
        .zip(&logs)
        .map(|(m, log)| NamedLog {
            label: m.short.as_str(),
            log,
        })
        .collect();
    let (w, h) = CURVES_FIGURE_SIZE;
    training_curves(
        &named,
        ImageSize::new(w, h),
        &dir.join("figures/curves.png"),
    )
    .map_err(|e| e.to_string())?;
    out.extend([
        "figures/curves.png".to_string(),
        "figures/curves.svg".into(),
    ]);
    Ok(out)
}
