//! `wdrq train`: the main job.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use policy_core::model::Algorithm;
use policy_core::radius::DiameterRule;
use serde::{Deserialize, Serialize};

use super::common::{eval_noise_cov, scene_generator, training_noise, with_policy, CliResult};
use crate::cli::{
    AlgoArg, DiameterArg, DrTargetArg, LipschitzArg, LossArg, RecipeArg, RewardLipArg, TrainArgs,
};
use crate::env::{evaluate, EvalReport, SceneGenerator};
use crate::export::{to_model, ExportMeta};
use crate::lipschitz::LipschitzMethod;
use crate::nn::loss::LossKind;
use crate::train::checkpoint;
use crate::train::{
    Algo, DrTarget, DualConfig, RadiusChoice, RewardLipschitz, TrainConfig, Trainer,
};
use crate::train::{TrainError, TrainLog};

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
    let algo = match a.algo {
        AlgoArg::Dqn => Algo::Dqn,
        AlgoArg::Drdqn => Algo::DrDqn,
    };
    let mut c = TrainConfig::paper(algo);
    c.seed = a.seed;
    c.steps = a.steps.unwrap_or(match algo {
        Algo::Dqn => MAIN_JOB_DQN_STEPS,
        Algo::DrDqn => MAIN_JOB_DRDQN_STEPS,
    });
    c.radius = radius_from_args(a).unwrap_or(RadiusChoice::Given(0.067));
    c.lipschitz = match a.lipschitz {
        LipschitzArg::Naive => LipschitzMethod::Naive,
        LipschitzArg::NaivePosition => LipschitzMethod::NaivePosition,
        LipschitzArg::LipsdpLayer => LipschitzMethod::LipSdpLayer,
    };
    c.reward_lipschitz = match a.reward_lipschitz {
        RewardLipArg::Paper => RewardLipschitz::Paper,
        RewardLipArg::Valid => RewardLipschitz::Valid,
    };
    c.dr_target = match a.dr_target {
        DrTargetArg::Lipschitz => DrTarget::Lipschitz,
        DrTargetArg::Dual => DrTarget::Dual,
    };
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

/// The radius `--epsilon` or `--beta` (with `--diameter`) asks for, if either is given.
pub fn radius_from_args(a: &TrainArgs) -> Option<RadiusChoice> {
    match (a.epsilon, a.beta) {
        (Some(e), _) => Some(RadiusChoice::Given(e)),
        (None, Some(beta)) => Some(RadiusChoice::Beta {
            beta,
            rule: match a.diameter {
                DiameterArg::Exact => DiameterRule::Exact,
                DiameterArg::Authors => DiameterRule::AuthorsInfNorm,
            },
        }),
        (None, None) => None,
    }
}

/// The training progress bar (hidden for `--quiet` and `--json`), at `done` of `steps`.
pub fn progress_bar(a: &TrainArgs, steps: u64, done: u64) -> CliResult<ProgressBar> {
    let bar = if a.quiet || a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(steps)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} train {bar:30} {pos}/{len} steps {per_sec} eta {eta} {msg}",
        )
        .map_err(|e| e.to_string())?,
    );
    bar.set_position(done);
    Ok(bar)
}

/// Refuses a checkpoint whose run had other settings than the flags ask for.
pub fn same_settings<C: PartialEq>(ckpt: &Path, stored: &C, wanted: &C) -> CliResult<()> {
    if stored == wanted {
        Ok(())
    } else {
        Err(format!(
            "{}: the checkpoint was made with other settings; rerun with the same flags \
             (or delete it to start over)",
            ckpt.display()
        ))
    }
}

/// `wdrq train`'s evaluation of the written model (`--eval-episodes`, 0 skips) on its own
/// seeds, `seed + 1_000_003`: never the validation seeds.
pub fn final_eval(
    a: &TrainArgs,
    bytes: &[u8],
    generator: &SceneGenerator,
    noise: &crate::noise::NoiseSource,
    reward: &policy_core::reward::RewardParams,
    dynamics: &policy_core::dynamics::Dynamics,
) -> CliResult<Option<EvalReport>> {
    if a.eval_episodes == 0 {
        return Ok(None);
    }
    let report = with_policy(bytes, |policy| {
        super::common::in_pool(a.threads, || {
            evaluate(
                policy,
                a.eval_episodes,
                generator,
                noise,
                reward,
                dynamics,
                a.seed.wrapping_add(1_000_003),
            )
        })
    })??
    .map_err(|e| e.to_string())?;
    Ok(Some(report))
}

/// Extensions of the files written next to the model (`m.json`, `m.ckpt`, `m.curves/`).
pub const SIDE_EXTENSIONS: [&str; 3] = ["json", "ckpt", "curves"];

/// The side file `ext` of model `out`: its name with the extension replaced.
pub fn side_file(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

/// Refuses an `--out` that a side file or a temporary file would overwrite, or that is a
/// directory, and creates its parent directory. Runs before any work starts.
pub fn check_out_path(out: &Path) -> CliResult<()> {
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    if SIDE_EXTENSIONS.contains(&ext) || ext == "tmp" {
        return Err(format!(
            "--out {}: the .{ext} name is taken by a file written next to the model;              choose another extension (e.g. .wdrq)",
            out.display()
        ));
    }
    if out.is_dir() {
        return Err(format!("--out {}: is a directory", out.display()));
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    // A directory that cannot take the model must fail now, not after the training.
    let probe = crate::train::checkpoint::temporary_path(out);
    std::fs::write(&probe, b"")
        .map_err(|e| format!("--out {}: cannot write there ({e})", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Refuses an `--eval-episodes` the evaluation would refuse after training.
pub fn check_eval_episodes(episodes: usize) -> CliResult<()> {
    if episodes <= crate::env::eval::MAX_EPISODES {
        Ok(())
    } else {
        Err(format!(
            "--eval-episodes must be at most {}, got {episodes}",
            crate::env::eval::MAX_EPISODES
        ))
    }
}

/// Duration between checkpoints from `--checkpoint-minutes` (0 to a week).
pub fn checkpoint_every(minutes: f64) -> CliResult<Duration> {
    if minutes.is_finite() && (0.0..=10_080.0).contains(&minutes) {
        Ok(Duration::from_secs_f64(minutes.max(0.05) * 60.0))
    } else {
        Err(format!(
            "--checkpoint-minutes must be between 0 and 10080 (a week), got {minutes}"
        ))
    }
}

/// Where a run stands, as a program that embeds the trainer (the Python package) sees it
/// after every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainProgress {
    /// Steps done.
    pub step: u64,
    /// Steps the run will take.
    pub steps: u64,
    /// Goal rate of the recent training episodes (paper recipe) or of the last validation
    /// (fitted recipe), once there is one.
    pub goal_rate: Option<f64>,
}

/// Called after every training step; [`ControlFlow::Break`] stops the run at the next point a
/// checkpoint resumes exactly (the end of the episode for the paper recipe, at once for the
/// fitted one), which writes its checkpoint and fails with [`TrainError::Stopped`].
pub type ProgressHook<'a> = dyn FnMut(&TrainProgress) -> ControlFlow<()> + Send + 'a;

/// What a finished run reports (also written next to the model as JSON).
#[derive(Debug)]
pub enum Finished {
    /// `--recipe paper`.
    Paper(Box<TrainSummary>),
    /// `--recipe fitted`.
    Fitted(Box<super::train_fitted::FittedSummary>),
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

/// Runs `wdrq train`: the fitted recipe by default, the paper's with `--recipe paper`.
pub fn run(a: &TrainArgs) -> CliResult<()> {
    let finished = run_with(a, &mut |_| ControlFlow::Continue(()))?;
    if a.json {
        println!("{}", finished.to_json()?);
    } else {
        match &finished {
            Finished::Paper(s) => print_summary(s),
            Finished::Fitted(s) => super::train_fitted::print_summary(s),
        }
    }
    Ok(())
}

/// Trains, writes the model and its side files, and returns the summary without printing
/// it; `hook` is told of every step and may stop the run (keeping its checkpoint).
pub fn run_with(a: &TrainArgs, hook: &mut ProgressHook<'_>) -> CliResult<Finished> {
    if a.recipe == RecipeArg::Fitted {
        return super::train_fitted::run_with(a, hook);
    }
    let used = super::train_fitted::fitted_only_flags(a);
    if !used.is_empty() {
        return Err(format!(
            "{} only apply to the fitted recipe (the default); --recipe paper does not read them",
            used.join(", ")
        ));
    }
    if a.algo == AlgoArg::Dqn && (a.epsilon.is_some() || a.beta.is_some()) {
        return Err(
            "--epsilon and --beta set the DRDQN radius; --algo dqn has none \
             (its robust counterpart is --algo drdqn)"
                .into(),
        );
    }
    if a.full_samples && a.dr_target == DrTargetArg::Dual {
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
    check_out_path(&a.out)?;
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
    let result = super::common::in_pool(a.threads, || {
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
    write_atomic(&a.out, &bytes)?;
    let curves = side_file(&a.out, "curves");
    std::fs::create_dir_all(&curves).map_err(|e| format!("{}: {e}", curves.display()))?;
    for (name, text) in state.log.to_csv() {
        write_atomic(&curves.join(name), text.as_bytes())?;
    }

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
    write_atomic(&side_file(&a.out, "json"), finished.to_json()?.as_bytes())?;
    // The finished model supersedes the checkpoint.
    let _ = std::fs::remove_file(&ckpt);
    Ok(finished)
}

fn print_summary(s: &TrainSummary) {
    println!(
        "trained {} for {} steps in {:.1} s -> {}",
        s.algo,
        s.steps,
        s.train_seconds,
        s.model.display()
    );
    if let (Some(p), Some(l)) = (s.final_penalty, s.final_l_h) {
        match (s.config.dr_target, s.log.dr.last()) {
            (DrTarget::Dual, Some(d)) => println!(
                "  dual target: epsilon {:.4}, robust gap {:.4} a step (batch max {:.4}), lambda* {:.3}; \
                 the Lipschitz penalty would be {p:.4} (L_h {l:.3})",
                s.epsilon, d.robust_gap, d.robust_gap_max, d.mean_lambda
            ),
            _ => println!(
                "  epsilon {:.4}, L_h {:.3}, penalty eps*L_h {:.4} per step",
                s.epsilon, l, p
            ),
        }
    }
    println!(
        "  training goal rate (last windows): {:.3}",
        s.recent_train_goal_rate
    );
    if let Some(e) = &s.eval {
        super::eval::print_report(e);
    }
}

/// Writes a file through a temporary name and a rename, so readers never see half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> CliResult<()> {
    let tmp = crate::train::checkpoint::temporary_path(path);
    std::fs::write(&tmp, bytes).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}
