//! A training run as `wdrq train` and the Python package start it: flags to configuration,
//! outputs checked before any work, checkpoints and resume, the final evaluation, and the model
//! and summary written next to each other. The paper's recipe is here, the fitted one (the
//! default) in [`fitted`]; printing is the command's (`commands::train`).

pub mod common;
pub mod fitted;

use std::path::PathBuf;
use std::time::Instant;

use policy_core::model::Algorithm;
use serde::{Deserialize, Serialize};

use crate::cli::{LossArg, RecipeArg, TrainArgs};
use crate::env::EvalReport;
use crate::export::{to_model, ExportMeta};
use crate::files::side_file;
use crate::nn::loss::LossKind;
use crate::settings::{eval_noise_cov, scene_generator, training_noise};
use crate::train::checkpoint;
use crate::train::{Algo, DrTarget, DualConfig, RadiusChoice, TrainConfig, Trainer};
use crate::train::{TrainError, TrainLog};
use crate::CliResult;
use common::{
    check_eval_episodes, check_train_outputs, checkpoint_every, final_eval, progress_bar,
    radius_from_args, same_settings, write_train_outputs,
};
pub use common::{ProgressHook, TrainProgress};

/// Steps of the main job's DRDQN run (about ten minutes on two cores; see the README).
pub const MAIN_JOB_DRDQN_STEPS: u64 = 60_000;
/// Steps of a default DQN run.
pub const MAIN_JOB_DQN_STEPS: u64 = 300_000;
/// Noise atoms the main job compresses the 1e4 samples into.
pub const MAIN_JOB_ATOMS: usize = 64;

/// What `wdrq train` reports at the end (and writes next to the model as JSON).
#[derive(Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Model written.
    pub model: PathBuf,
    /// Learner.
    pub algo: String,
    /// Steps trained.
    pub steps: u64,
    /// Wall time of training in seconds.
    pub train_seconds: f64,
    /// Radius used (before atom transport).
    pub epsilon: f32,
    /// Final penalty `eps * L_h` (DRDQN).
    pub final_penalty: Option<f64>,
    /// Final `L_h` (DRDQN).
    pub final_l_h: Option<f64>,
    /// Goal rate of the last 10 training windows.
    pub recent_train_goal_rate: f64,
    /// Post-training evaluation.
    pub eval: Option<EvalReport>,
    /// The full configuration.
    pub config: TrainConfig,
    /// The training curves (episode windows, losses, Lipschitz syncs, DR diagnostics).
    #[serde(default)]
    pub log: TrainLog,
}

/// Builds the configuration from flags on top of the paper's defaults.
pub fn config_from_args(a: &TrainArgs) -> TrainConfig {
    let algo = a.algo;
    let mut c = TrainConfig::paper(algo);
    c.seed = a.seed;
    c.steps = a.steps.unwrap_or(match algo {
        Algo::Dqn => MAIN_JOB_DQN_STEPS,
        Algo::DrDqn => MAIN_JOB_DRDQN_STEPS,
    });
    c.radius = radius_from_args(a).unwrap_or(RadiusChoice::Given(0.067));
    c.lipschitz = a.lipschitz;
    c.reward_lipschitz = a.reward_lipschitz;
    c.dr_target = a.dr_target;
    c.dual = DualConfig {
        witness_depths: a.dual_depths.clone(),
        grid: a.dual_grid,
        grid_spacing: a.dual_grid_spacing,
    };
    c.dr_samples = a.dr_samples;
    c.noise_atoms = if a.full_samples || a.dr_samples.is_some() {
        a.noise_atoms
    } else {
        Some(a.noise_atoms.unwrap_or(MAIN_JOB_ATOMS))
    };
    if let Some(v) = a.lr {
        c.lr = v;
    }
    if let Some(v) = a.batch {
        c.batch = v;
    }
    if let Some(v) = a.sync_every {
        c.sync_every = v;
    }
    if let Some(v) = a.replay {
        c.replay_capacity = v;
    }
    if let Some(v) = a.warmup {
        c.warmup = v;
    }
    if let Some(l) = a.loss {
        c.loss = match l {
            LossArg::Mse => LossKind::Mse,
            LossArg::Huber => LossKind::huber(),
        };
    }
    if a.dueling {
        c.dueling = true;
    }
    if a.no_dueling {
        c.dueling = false;
    }
    c.double_dqn = !a.no_double;
    c.uniform_replay = a.uniform_replay;
    c
}

/// What a finished run reports (also written next to the model as JSON).
#[derive(Debug)]
pub enum Finished {
    /// `--recipe paper`.
    Paper(Box<TrainSummary>),
    /// `--recipe fitted`.
    Fitted(Box<fitted::FittedSummary>),
}

impl Finished {
    /// The summary as `--json` prints it.
    pub fn to_json(&self) -> CliResult<String> {
        match self {
            Self::Paper(s) => serde_json::to_string_pretty(s),
            Self::Fitted(s) => serde_json::to_string_pretty(s),
        }
        .map_err(|e| e.to_string())
    }
}

/// Trains, writes the model and its side files, and returns the summary without printing
/// it; `hook` is told of every step and may stop the run (keeping its checkpoint).
pub fn run_with(a: &TrainArgs, hook: &mut ProgressHook<'_>) -> CliResult<Finished> {
    if a.recipe == RecipeArg::Fitted {
        return fitted::run_with(a, hook).map(|s| Finished::Fitted(Box::new(s)));
    }
    let used = fitted::fitted_only_flags(a);
    if !used.is_empty() {
        return Err(format!(
            "{} only apply to the fitted recipe (the default); --recipe paper does not read them",
            used.join(", ")
        ));
    }
    if a.algo == Algo::Dqn && (a.epsilon.is_some() || a.beta.is_some()) {
        return Err(
            "--epsilon and --beta set the DRDQN radius; --algo dqn has none \
             (its robust counterpart is --algo drdqn)"
                .into(),
        );
    }
    if a.full_samples && a.dr_target == DrTarget::Dual {
        return Err(format!(
            "--full-samples averages over all noise samples, but the dual target takes at most \
             {} atoms: use --dr-target lipschitz, or --noise-atoms K / --dr-samples K with the dual",
            crate::train::target::MAX_DUAL_ATOMS
        ));
    }
    let (generator, scene_dynamics) = scene_generator(&a.scenes)?;
    let mut config = config_from_args(a);
    if let Some(d) = scene_dynamics {
        config.dynamics = d;
    }
    config
        .validate()
        .map_err(|e| format!("invalid training configuration: {e}"))?;
    let eval_noise = eval_noise_cov(a.eval_noise_cov)?;
    check_eval_episodes(a.eval_episodes)?;
    let every = checkpoint_every(a.checkpoint_minutes)?;
    check_train_outputs(&a.out, &TrainLog::default().to_csv(), a.resume)?;
    let (samples, env_noise) = training_noise(&a.noise, a.seed)?;
    let ckpt = side_file(&a.out, "ckpt");
    let mut trainer = if a.resume && ckpt.exists() {
        let state = checkpoint::load(&ckpt).map_err(|e| e.to_string())?;
        same_settings(&ckpt, &state.config, &config)?;
        eprintln!("resuming from {} at step {}", ckpt.display(), state.step);
        Trainer::from_state(state, generator.clone(), samples, env_noise)
    } else {
        Trainer::new(config.clone(), generator.clone(), samples, env_noise)
    }
    .map_err(|e| e.to_string())?;

    let bar = progress_bar(a, config.steps, trainer.state().step)?;
    let mut last_ckpt = Instant::now();
    let mut stopping = false;
    let result = crate::pool::in_pool(a.threads, || {
        trainer.run(|t, outcome| {
            bar.inc(1);
            if outcome.episode_done && t.state().step % 500 < 50 {
                let s = t.state();
                bar.set_message(format!(
                    "goal {:.2} penalty {:.3}",
                    s.log.recent_goal_rate(5),
                    s.lipschitz.penalty
                ));
            }
            if outcome.at_boundary && last_ckpt.elapsed() >= every {
                checkpoint::save(&ckpt, &t.checkpoint_state())?;
                last_ckpt = Instant::now();
            }
            let s = t.state();
            let progress = TrainProgress {
                step: s.step,
                steps: config.steps,
                goal_rate: (!s.log.episodes.is_empty()).then(|| s.log.recent_goal_rate(5)),
            };
            // A checkpoint resumes exactly only at an episode boundary: stop at the next one.
            stopping |= hook(&progress).is_break();
            if stopping && outcome.at_boundary {
                checkpoint::save(&ckpt, &t.checkpoint_state())?;
                return Err(TrainError::Stopped { step: s.step });
            }
            Ok(())
        })
    })?;
    result.map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let train_seconds = trainer.seconds();

    let state = trainer.state();
    let meta = ExportMeta {
        algorithm: match config.algo {
            Algo::Dqn => Algorithm::Dqn,
            Algo::DrDqn => Algorithm::DrDqn,
        },
        epsilon: if config.algo == Algo::DrDqn {
            trainer.epsilon()
        } else {
            0.0
        },
        gamma: config.gamma,
        seed: config.seed,
        steps: state.step,
        label: match config.algo {
            Algo::Dqn => "dqn".into(),
            Algo::DrDqn => format!("drdqn {}", config.lipschitz),
        },
        scene: generator.header_scene(),
        reward: config.reward,
        dynamics: config.dynamics,
    };
    let model = to_model(trainer.network(), trainer.norm(), &meta).map_err(|e| e.to_string())?;
    let bytes = model.encode().map_err(|e| e.to_string())?;
    let eval = final_eval(
        a,
        &bytes,
        &generator,
        &eval_noise,
        &config.reward,
        &config.dynamics,
    )?;
    let summary = TrainSummary {
        model: a.out.clone(),
        algo: config.algo.name().into(),
        steps: state.step,
        train_seconds,
        epsilon: trainer.epsilon(),
        final_penalty: (config.algo == Algo::DrDqn).then_some(state.lipschitz.penalty),
        final_l_h: (config.algo == Algo::DrDqn).then_some(state.lipschitz.l_h),
        recent_train_goal_rate: state.log.recent_goal_rate(10),
        eval,
        config: config.clone(),
        log: state.log.clone(),
    };
    let finished = Finished::Paper(Box::new(summary));
    write_train_outputs(&a.out, &bytes, state.log.to_csv(), &finished.to_json()?)?;
    Ok(finished)
}
