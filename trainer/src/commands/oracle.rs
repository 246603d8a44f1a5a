//! `wdrq oracle`: the value-iteration oracle's flat-cost study and the learned-vs-oracle gap.

use policy_core::dynamics::Dynamics;
use policy_core::model::ModelView;
use policy_core::reward::RewardParams;
use policy_core::scene::Scene;
use serde::Serialize;

use crate::cli::OracleSolveArgs;
use crate::cli::{OracleArgs, OracleCommand, OracleCompareArgs, OracleFlatCostArgs};
use crate::env::EvalConfig;
use crate::model_file::{read_model, with_policy};
use crate::noise::{NoiseDist, NoiseSource};
use crate::oracle::{
    compare, flat_cost_table, CompareConfig, CompareReport, FlatCostRow, OracleConfig, Policy,
};
use crate::pool::in_pool;
use crate::settings::scene_generator;
use crate::CliResult;

/// Runs `wdrq oracle ...`.
pub fn run(a: &OracleArgs) -> CliResult<()> {
    match &a.command {
        OracleCommand::FlatCost(a) => flat_cost(a),
        OracleCommand::Compare(a) => compare_models(a),
    }
}

/// `--noise SPEC` as the evaluation's true noise.
fn true_noise(spec: &str) -> CliResult<NoiseSource> {
    let dist = spec
        .parse::<NoiseDist>()
        .map_err(|e| format!("--noise {spec:?}: {e}"))?;
    Ok(NoiseSource::Dist(dist))
}

/// The oracle settings of the shared flags at grid spacing `grid`.
fn oracle_config(s: &OracleSolveArgs, grid: f32) -> CliResult<OracleConfig> {
    let config = OracleConfig {
        grid,
        samples: s.samples,
        gamma: s.gamma,
        flat_cost: 0.0,
        tolerance: s.tolerance,
        max_iterations: s.max_iterations,
        seed: s.seed,
    };
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

/// `wdrq oracle flat-cost --json` output.
#[derive(Debug, Serialize)]
struct FlatCostOutput {
    scene: String,
    noise: String,
    oracle: OracleConfig,
    episodes: usize,
    seed: u64,
    rows: Vec<FlatCostRow>,
}

fn flat_cost(a: &OracleFlatCostArgs) -> CliResult<()> {
    let (scene, dynamics, scene_name) = match &a.scene {
        Some(path) => {
            let (s, d) = crate::scene_file::load_scene2(path).map_err(|e| e.to_string())?;
            (s, d, path.display().to_string())
        }
        None => (Scene::paper_default(), Dynamics::default(), "paper".into()),
    };
    let noise = true_noise(&a.solve.noise)?;
    let oracle = oracle_config(&a.solve, a.grid)?;
    let reward = a.reward.params();
    if a.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    if let Some(c) = a.costs.iter().find(|c| !c.is_finite()) {
        return Err(format!("--costs: {c} is not finite"));
    }
    let eval = EvalConfig::new(a.episodes, a.solve.seed);
    let rows = in_pool(a.solve.threads, || {
        flat_cost_table(&a.costs, &scene, &noise, &reward, &dynamics, &oracle, &eval)
    })?
    .map_err(|e| e.to_string())?;
    if a.solve.json {
        let out = FlatCostOutput {
            scene: scene_name,
            noise: a.solve.noise.clone(),
            oracle,
            episodes: a.episodes,
            seed: a.solve.seed,
            rows,
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "oracle on {scene_name}: noise {}, {} samples, h = {}, gamma = {}, {} episodes, seed {}",
        a.solve.noise, oracle.samples, oracle.grid, oracle.gamma, a.episodes, a.solve.seed
    );
    println!();
    println!(
        "| flat cost | reached % | collided % | wandered % | mean return | VI sweeps | VI s |"
    );
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {}{} | {:.2} |",
            r.flat_cost,
            100.0 * r.outcome.reached,
            100.0 * r.outcome.collided,
            100.0 * r.outcome.wandered,
            r.outcome.reward_mean,
            r.solve.iterations,
            if r.solve.converged {
                ""
            } else {
                " (not converged)"
            },
            r.solve.seconds
        );
    }
    Ok(())
}

/// Calls `f` with every model's policy, loading them the way `wdrq eval` does.
fn with_policies<T>(
    models: &[Vec<u8>],
    done: &[&Policy<'_>],
    f: &mut dyn FnMut(&[&Policy<'_>]) -> T,
) -> CliResult<T> {
    match models.split_first() {
        None => Ok(f(done)),
        Some((first, rest)) => with_policy(first, |p| {
            let mut all: Vec<&Policy<'_>> = done.to_vec();
            all.push(p);
            with_policies(rest, &all, f)
        })?,
    }
}

/// `wdrq oracle compare --json` output.
#[derive(Debug, Serialize)]
struct CompareOutput {
    models: Vec<String>,
    generator: String,
    noise: String,
    config: CompareConfig,
    report: CompareReport,
}

fn compare_models(a: &OracleCompareArgs) -> CliResult<()> {
    let mut files = Vec::with_capacity(a.models.len());
    let mut reward_dynamics: Option<(RewardParams, Dynamics)> = None;
    for path in &a.models {
        let bytes = read_model(path)?;
        let header = ModelView::from_bytes(&bytes)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .header()
            .clone();
        match reward_dynamics {
            None => reward_dynamics = Some((header.reward, header.dynamics)),
            Some((r, d)) if r != header.reward || d != header.dynamics => {
                return Err(format!(
                    "{}: its reward or dynamics differ from {}; the oracle needs one MDP",
                    path.display(),
                    a.models[0].display()
                ))
            }
            Some(_) => {}
        }
        files.push(bytes);
    }
    let (reward, model_dynamics) =
        reward_dynamics.ok_or_else(|| "give at least one --model".to_string())?;
    let (generator, scene_dynamics) = scene_generator(&a.generator)?;
    let dynamics = scene_dynamics.unwrap_or(model_dynamics);
    let noise = true_noise(&a.solve.noise)?;
    let mut config = CompareConfig::new(a.scenes, a.episodes_per_scene, a.solve.seed);
    config.oracle = oracle_config(&a.solve, a.grid)?;
    let names: Vec<String> = a.models.iter().map(|p| p.display().to_string()).collect();
    let report = with_policies(&files, &[], &mut |policies| {
        let named: Vec<(&str, &Policy<'_>)> = names
            .iter()
            .map(String::as_str)
            .zip(policies.iter().copied())
            .collect();
        in_pool(a.solve.threads, || {
            compare(&named, &generator, &noise, &reward, &dynamics, &config)
        })
    })??
    .map_err(|e| e.to_string())?;
    if a.solve.json {
        let out = CompareOutput {
            models: names,
            generator: a.generator.clone(),
            noise: a.solve.noise.clone(),
            config,
            report,
        };
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "{} scenes ({}) x {} episodes, noise {}, oracle h = {}, {} samples",
        report.scenes,
        a.generator,
        report.episodes_per_scene,
        a.solve.noise,
        config.oracle.grid,
        config.oracle.samples
    );
    println!();
    println!("| policy | reached % | collided % | wandered % | mean return | gap (pp) |");
    println!("|---|---:|---:|---:|---:|---:|");
    let o = &report.oracle;
    println!(
        "| oracle | {:.2} | {:.2} | {:.2} | {:.3} | 0 |",
        100.0 * o.reached,
        100.0 * o.collided,
        100.0 * o.wandered,
        o.reward_mean
    );
    for p in &report.policies {
        let r = &p.outcome;
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} |",
            p.name,
            100.0 * r.reached,
            100.0 * r.collided,
            100.0 * r.wandered,
            r.reward_mean,
            100.0 * p.gap
        );
    }
    println!();
    println!(
        "VI sweeps per scene: mean {:.1}, max {} ({} not converged); {:.2} s total, {:.3} s per scene",
        report.iterations_mean,
        report.iterations_max,
        report.unconverged_scenes,
        report.seconds,
        report.seconds_per_scene
    );
    Ok(())
}
