//! `wdrq train --recipe fitted` (the default): the fitted-Q recipe of docs/LEARNING.md.

use std::time::Instant;

use policy_core::model::Algorithm;
use serde::{Deserialize, Serialize};

use super::common::{
    check_eval_episodes, check_train_outputs, checkpoint_every, final_eval, progress_bar,
    radius_from_args, same_settings, write_train_outputs, ProgressHook, TrainProgress,
};
use crate::cli::{ShapingArg, TrainArgs, TrainPresetArg};
use crate::env::EvalReport;
use crate::export::{to_model, ExportMeta};
use crate::files::side_file;
use crate::fitted::shaping::DEFAULT_GEODESIC_MARGIN;
use crate::fitted::{
    FittedConfig, FittedLog, FittedState, FittedTrainer, Shaping, ValidationRecord,
};
use crate::settings::{eval_noise_cov, scene_generator, training_noise};
use crate::train::checkpoint::{load_with, save_with, FITTED_MAGIC};
use crate::train::Algo;
use crate::train::TrainError;
use crate::CliResult;

pub use crate::fitted::config::{LONG_FITTED_STEPS, MAIN_JOB_FITTED_STEPS};

/// What `wdrq train --recipe fitted` reports (and writes next to the model as JSON).
#[derive(Debug, Serialize, Deserialize)]
pub struct FittedSummary {
    /// Model written.
    pub model: std::path::PathBuf,
    /// `fitted`.
    pub recipe: String,
    /// Gradient steps trained.
    pub steps: u64,
    /// Training seconds, over every resume.
    pub train_seconds: f64,
    /// Radius from the flags or Lemma 1 (before the atoms' transport).
    pub epsilon: f32,
    /// Radius of the robust target around the atoms (0: nominal target).
    pub target_radius: f32,
    /// The validation that selected the exported network.
    pub selected: Option<ValidationRecord>,
    /// Post-training evaluation (its own seeds, never used for selection).
    pub eval: Option<EvalReport>,
    /// The full configuration.
    pub config: FittedConfig,
    /// Curves.
    pub log: FittedLog,
}

/// Flags that only the paper recipe reads; naming one with the fitted recipe is an error.
fn paper_only_flags(a: &TrainArgs) -> Vec<&'static str> {
    let mut used = Vec::new();
    let mut note = |on: bool, name: &'static str| {
        if on {
            used.push(name);
        }
    };
    note(a.algo == Algo::Dqn, "--algo dqn");
    note(a.sync_every.is_some(), "--sync-every");
    note(a.replay.is_some(), "--replay");
    note(a.warmup.is_some(), "--warmup");
    note(a.loss.is_some(), "--loss");
    note(a.dueling, "--dueling");
    note(a.no_dueling, "--no-dueling");
    note(a.uniform_replay, "--uniform-replay");
    note(a.dr_samples.is_some(), "--dr-samples");
    note(a.full_samples, "--full-samples");
    note(a.dual_grid != 0, "--dual-grid");
    used
}

/// Flags that only the fitted recipe reads; naming one with `--recipe paper` is an error.
pub fn fitted_only_flags(a: &TrainArgs) -> Vec<&'static str> {
    [
        (a.lr_end.is_some(), "--lr-end"),
        (a.updates.is_some(), "--updates"),
        (a.memory_batches.is_some(), "--memory-batches"),
        (a.walkers.is_some(), "--walkers"),
        (a.walker_epsilon.is_some(), "--walker-epsilon"),
        (
            a.near_obstacle_fraction.is_some(),
            "--near-obstacle-fraction",
        ),
        (a.fresh_lambda.is_some(), "--fresh-lambda"),
        (a.tau.is_some(), "--tau"),
        (a.transport_radius, "--transport-radius"),
        (a.shaping.is_some(), "--shaping"),
        (a.scale_floor.is_some(), "--scale-floor"),
        (a.shaping_margin.is_some(), "--shaping-margin"),
        (a.bootstrap_cap.is_some(), "--bootstrap-cap"),
        (a.terminal_goal, "--terminal-goal"),
        (a.preset != TrainPresetArg::Main, "--preset"),
        (a.no_bootstrap_cap, "--no-bootstrap-cap"),
        (a.gap_weight.is_some(), "--gap-weight"),
        (a.features.is_some(), "--features"),
        (a.validate_every.is_some(), "--validate-every"),
        (a.validate_episodes.is_some(), "--validate-episodes"),
        (a.collision_weight.is_some(), "--collision-weight"),
    ]
    .into_iter()
    .filter_map(|(on, name)| on.then_some(name))
    .collect()
}

/// Builds the fitted configuration from flags on top of the recipe's defaults.
pub fn fitted_config_from_args(a: &TrainArgs) -> CliResult<FittedConfig> {
    let used = paper_only_flags(a);
    if !used.is_empty() {
        return Err(format!(
            "{} only apply to --recipe paper (the fitted recipe has no replay memory, \
             target syncs or DQN variant; its non-robust run is --epsilon 0)",
            used.join(", ")
        ));
    }
    let preset_steps = match a.preset {
        TrainPresetArg::Main => MAIN_JOB_FITTED_STEPS,
        TrainPresetArg::Long => LONG_FITTED_STEPS,
    };
    let mut c = FittedConfig::recipe(a.steps.unwrap_or(preset_steps));
    c.seed = a.seed;
    c.radius = radius_from_args(a).unwrap_or(c.radius);
    c.witness_depths = a.dual_depths.clone();
    if let Some(k) = a.noise_atoms {
        c.atoms = k;
    }
    if let Some(v) = a.lr {
        c.lr_start = v;
    }
    if let Some(v) = a.lr_end {
        c.lr_end = v;
    }
    if let Some(v) = a.batch {
        c.batch = v;
    }
    if let Some(v) = a.walkers {
        c.walkers = v;
    }
    if let Some(v) = a.updates {
        c.updates = v;
    }
    if let Some(v) = a.memory_batches {
        c.memory_batches = v;
    }
    if let Some(v) = a.walker_epsilon {
        c.walker_epsilon = v;
    }
    if let Some(v) = a.near_obstacle_fraction {
        c.near_obstacle_fraction = v;
    }
    if let Some(v) = a.fresh_lambda {
        c.fresh_lambda = v;
    }
    if let Some(v) = a.tau {
        c.tau = v;
    }
    c.transport_in_radius = a.transport_radius;
    if let Some(f) = a.scale_floor {
        c.scale_floor = Some(f);
    }
    if let Some(choice) = a.shaping {
        c.shaping = match choice {
            ShapingArg::Off => Shaping::Off,
            ShapingArg::Straight => Shaping::Straight,
            ShapingArg::Geodesic => Shaping::Geodesic {
                margin: DEFAULT_GEODESIC_MARGIN,
            },
        };
    }
    match (&mut c.shaping, a.shaping_margin) {
        (Shaping::Geodesic { margin }, Some(m)) => *margin = m,
        (_, Some(_)) => {
            return Err("--shaping-margin only applies to --shaping geodesic".into());
        }
        (_, None) => {}
    }
    c.double_q = !a.no_double;
    if a.terminal_goal {
        c.absorbing_goal = false;
    }
    if a.no_bootstrap_cap {
        c.bootstrap_cap = None;
    } else if let Some(v) = a.bootstrap_cap {
        c.bootstrap_cap = Some(v);
    }
    if let Some(v) = a.gap_weight {
        c.gap_weight = v;
    }
    if let Some(f) = a.features {
        c.features = f;
    }
    if let Some(v) = a.validate_every {
        c.validate_every = v;
    }
    if let Some(v) = a.validate_episodes {
        c.validate_episodes = v;
    }
    if let Some(v) = a.collision_weight {
        c.collision_weight = v;
    }
    c.validate()
        .map_err(|e| format!("invalid training configuration: {e}"))?;
    Ok(c)
}

/// Runs `wdrq train --recipe fitted` with `hook` told of every step (it may stop the run).
pub fn run_with(a: &TrainArgs, hook: &mut ProgressHook<'_>) -> CliResult<FittedSummary> {
    let (generator, scene_dynamics) = scene_generator(&a.scenes)?;
    let mut config = fitted_config_from_args(a)?;
    if let Some(d) = scene_dynamics {
        config.dynamics = d;
    }
    config
        .validate()
        .map_err(|e| format!("invalid training configuration: {e}"))?;
    let eval_noise = eval_noise_cov(a.eval_noise_cov)?;
    check_eval_episodes(a.eval_episodes)?;
    let every = checkpoint_every(a.checkpoint_minutes)?;
    check_train_outputs(&a.out, &FittedLog::default().to_csv(), a.resume)?;
    let (samples, env_noise) = training_noise(&a.noise, a.seed)?;
    let ckpt = side_file(&a.out, "ckpt");
    let mut trainer = if a.resume && ckpt.exists() {
        let state: FittedState = load_with(&ckpt, FITTED_MAGIC).map_err(|e| e.to_string())?;
        same_settings(&ckpt, &state.config, &config)?;
        eprintln!("resuming from {} at step {}", ckpt.display(), state.step);
        FittedTrainer::from_state(state, generator.clone(), samples, env_noise)
    } else {
        FittedTrainer::new(config.clone(), generator.clone(), samples, env_noise)
    }
    .map_err(|e| e.to_string())?;

    let bar = progress_bar(a, config.steps, trainer.step_count())?;
    let mut last_ckpt = Instant::now();
    let result = crate::pool::in_pool(a.threads, || {
        trainer.run(|t| {
            bar.inc(1);
            if let Some(v) = t
                .log()
                .validations
                .last()
                .filter(|v| v.step == t.step_count())
            {
                bar.set_message(format!(
                    "validation {}: reached {:.3} collided {:.3}",
                    v.net, v.reached, v.collided
                ));
            }
            if last_ckpt.elapsed() >= every {
                save_with(&ckpt, FITTED_MAGIC, &t.state())?;
                last_ckpt = Instant::now();
            }
            let progress = TrainProgress {
                step: t.step_count(),
                steps: config.steps,
                goal_rate: t.log().validations.last().map(|v| v.reached),
            };
            if hook(&progress).is_break() {
                save_with(&ckpt, FITTED_MAGIC, &t.state())?;
                return Err(TrainError::Stopped {
                    step: t.step_count(),
                });
            }
            Ok(())
        })
    })?;
    result.map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let train_seconds = trainer.seconds();

    let net = trainer.network().map_err(|e| e.to_string())?;
    let meta = ExportMeta {
        algorithm: Algorithm::DrDqn,
        epsilon: trainer.epsilon(),
        gamma: config.gamma,
        seed: config.seed,
        steps: trainer.step_count(),
        label: format!("drdqn fitted eps {}", trainer.epsilon()),
        scene: generator.header_scene(),
        reward: config.reward,
        dynamics: config.dynamics,
    };
    let model = to_model(&net, trainer.norm(), &meta).map_err(|e| e.to_string())?;
    let bytes = model.encode().map_err(|e| e.to_string())?;
    let eval = final_eval(
        a,
        &bytes,
        &generator,
        &eval_noise,
        &config.reward,
        &config.dynamics,
    )?;
    let summary = FittedSummary {
        model: a.out.clone(),
        recipe: "fitted".into(),
        steps: trainer.step_count(),
        train_seconds,
        epsilon: trainer.epsilon(),
        target_radius: trainer.target_radius(),
        selected: trainer.best_record().cloned(),
        eval,
        config: config.clone(),
        log: trainer.log().clone(),
    };
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    write_train_outputs(&a.out, &bytes, trainer.log().to_csv(), &json)?;
    Ok(summary)
}
