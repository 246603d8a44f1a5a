//! What both training recipes (the paper's in [`crate::training`], the fitted one in
//! [`crate::training::fitted`]) share: output and checkpoint paths checked before the run and
//! written together after it, flag checks, the progress bar and the final evaluation, and the
//! progress report an embedding program sees.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Duration;

use policy_core::radius::DiameterRule;

use crate::cli::{DiameterArg, TrainArgs};
use crate::env::{evaluate, EvalReport, SceneGenerator};
use crate::files::{check_output, side_file, OutputKind, StagedFiles};
use crate::model_file::with_policy;
use crate::progress::Progress;
use crate::train::{checkpoint, RadiusChoice};
use crate::CliResult;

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

/// The training progress (hidden for `--quiet` and `--json`), at `done` of `steps`: the bar
/// on a terminal, plain lines when stderr is not one ([`crate::progress`]).
pub fn progress_bar(a: &TrainArgs, steps: u64, done: u64) -> CliResult<Progress> {
    Progress::new("train", steps, done, !(a.quiet || a.json))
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
        crate::pool::in_pool(a.threads, || {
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

/// Refuses an `--out` that a side file or a temporary file would overwrite, or that is a
/// directory, and creates its parent directory. Runs before any work starts.
pub fn check_out_path(out: &Path) -> CliResult<()> {
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    if crate::files::SIDE_EXTENSIONS.contains(&ext) || ext == "tmp" {
        return Err(format!(
            "--out {}: the .{ext} name is taken by a file written next to the model; \
             choose another extension (e.g. .wdrq)",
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
    let probe = crate::files::temporary_path(out);
    std::fs::write(&probe, b"")
        .map_err(|e| format!("--out {}: cannot write there ({e})", out.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Refuses, before any work, every output of a training run that something else stands in
/// the way of: `--out` itself ([`check_out_path`]), the summary `.json`, the `.curves`
/// directory and the CSV files of `curves` (a log's `to_csv`: only the names matter), and a
/// `.ckpt` that is not a checkpoint (which the run would overwrite and then delete;
/// `--resume` reads it instead and says what is wrong).
pub fn check_train_outputs(out: &Path, curves: &[(&str, String)], resume: bool) -> CliResult<()> {
    check_out_path(out)?;
    check_output(out, OutputKind::File)?;
    check_output(&side_file(out, "json"), OutputKind::File)?;
    let dir = side_file(out, "curves");
    check_output(&dir, OutputKind::Dir)?;
    for (name, _) in curves {
        check_output(&dir.join(name), OutputKind::File)?;
    }
    let ckpt = side_file(out, "ckpt");
    check_output(&ckpt, OutputKind::File)?;
    if !resume && ckpt.exists() && !checkpoint::is_checkpoint(&ckpt) {
        return Err(format!(
            "{}: is not a checkpoint of wdrq train, and this run would replace it and delete \
             it at the end; move it away or choose another --out",
            ckpt.display()
        ));
    }
    Ok(())
}

/// Writes a finished run's outputs: the curves, the summary, and the model last, each
/// through a temporary file, so a failure leaves the old model and no temporary; then
/// deletes the checkpoint the model supersedes (only a checkpoint: anything else is kept).
pub fn write_train_outputs(
    out: &Path,
    model: &[u8],
    curves: Vec<(&str, String)>,
    summary_json: &str,
) -> CliResult<()> {
    let mut staged = StagedFiles::default();
    let dir = side_file(out, "curves");
    staged.create_dir(&dir)?;
    for (name, text) in curves {
        staged.write(&dir.join(name), text.as_bytes())?;
    }
    staged.write(&side_file(out, "json"), summary_json.as_bytes())?;
    staged.write(out, model)?;
    staged.commit()?;
    let ckpt = side_file(out, "ckpt");
    if checkpoint::is_checkpoint(&ckpt) {
        let _ = std::fs::remove_file(&ckpt);
    } else if ckpt.exists() {
        eprintln!(
            "warning: {} is not a checkpoint of wdrq train; kept it",
            ckpt.display()
        );
    }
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
/// fitted one), which writes its checkpoint and fails with [`crate::train::TrainError::Stopped`].
pub type ProgressHook<'a> = dyn FnMut(&TrainProgress) -> ControlFlow<()> + Send + 'a;
