//! `wdrq reproduce` and `wdrq report`: the paper's study in one command, and its results page.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use clap::Parser;
use policy_core::model::ModelView;

use super::common::{in_pool, read_model, with_policy, CliResult};
use super::train::{write_atomic, TrainSummary};
use super::train_fitted::FittedSummary;
use crate::cli::RecipeArg;
use crate::cli::{Cli, Command, PresetArg, ReportArgs, ReproduceArgs};
use crate::env::{evaluate, EvalReport, SceneGenerator};
use crate::noise::{NoiseDist, NoiseSamples, NoiseSource};
use crate::reproduce::render::{gaussian_label, results_md, tables_md};
use crate::reproduce::{
    EvalNoise, EvalRow, Machine, ModelResult, ModelSpec, Preset, PresetSpec, Results,
};
use crate::train::log::WINDOW;

/// Pixel size of the study's policy figure (three models side by side).
pub const POLICY_FIGURE_SIZE: (u32, u32) = (1560, 1440);
/// Pixel size of the study's training-curve figure.
pub const CURVES_FIGURE_SIZE: (u32, u32) = (1200, 1300);

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Tiny => Self::Tiny,
            PresetArg::Quick => Self::Quick,
            PresetArg::Medium => Self::Medium,
            PresetArg::Paper => Self::Paper,
        }
    }
}

fn shell_words(words: &[String]) -> String {
    words
        .iter()
        .map(|w| {
            if w.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./:,=".contains(c))
            {
                w.clone()
            } else {
                format!("'{}'", w.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The `wdrq train` argument vector for one model of the study.
fn train_argv(m: &ModelSpec, model_path: &Path, a: &ReproduceArgs) -> Vec<String> {
    let mut argv = vec!["wdrq".to_string(), "train".to_string()];
    argv.extend(m.train_flags.iter().cloned());
    argv.extend(
        [
            "--seed",
            &a.seed.to_string(),
            "--out",
            &model_path.display().to_string(),
            "--eval-episodes",
            "0",
            "--checkpoint-minutes",
            "1",
            "--quiet",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    if let Some(t) = a.threads {
        argv.extend(["--threads".to_string(), t.to_string()]);
    }
    argv
}

/// What a study row's training left: the paper recipe's summary or the fitted one's.
enum Trained {
    Paper(TrainSummary),
    Fitted(FittedSummary),
}

impl Trained {
    fn train_seconds(&self) -> f64 {
        match self {
            Self::Paper(s) => s.train_seconds,
            Self::Fitted(s) => s.train_seconds,
        }
    }
}

/// Trains one model unless a finished model and its summary are already there.
fn train_model(
    m: &ModelSpec,
    dir: &Path,
    a: &ReproduceArgs,
) -> CliResult<(Trained, String, PathBuf)> {
    let model_path = dir.join("models").join(format!("{}.wdrq", m.id));
    let summary_path = model_path.with_extension("json");
    let argv = train_argv(m, &model_path, a);
    let command = shell_words(&argv);
    let mut resumable = argv.clone();
    resumable.push("--resume".into());
    let cli = Cli::try_parse_from(&resumable).map_err(|e| format!("{}: {e}", m.id))?;
    let Command::Train(args) = &cli.command else {
        return Err(format!("{}: not a train command", m.id));
    };
    let reuse = model_path.exists() && summary_path.exists();
    if reuse {
        eprintln!("reproduce: {} already trained, reusing it", m.id);
    } else {
        eprintln!("reproduce: training {} ({command})", m.id);
        super::train::run(args)?;
    }
    let text = std::fs::read_to_string(&summary_path)
        .map_err(|e| format!("{}: {e}", summary_path.display()))?;
    let other = || {
        format!(
            "{}: was trained with other settings than `{command}` (another preset or seed?); \
             use another --out or delete the model and its .json",
            summary_path.display()
        )
    };
    let dynamics = super::common::scene_generator(&args.scenes)?.1;
    let trained = if args.recipe == RecipeArg::Fitted {
        let summary: FittedSummary =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", summary_path.display()))?;
        let mut expected = super::train_fitted::fitted_config_from_args(args)?;
        if let Some(d) = dynamics {
            expected.dynamics = d;
        }
        if summary.config != expected {
            return Err(other());
        }
        Trained::Fitted(summary)
    } else {
        let summary: TrainSummary =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", summary_path.display()))?;
        // A model left by another preset or seed in the same directory must not pass as this one.
        let mut expected = super::train::config_from_args(args);
        if let Some(d) = dynamics {
            expected.dynamics = d;
        }
        if summary.config != expected {
            return Err(other());
        }
        Trained::Paper(summary)
    };
    Ok((trained, command, model_path))
}

fn noise_source(n: &EvalNoise) -> CliResult<NoiseSource> {
    if n.is_file {
        let s = NoiseSamples::load(Path::new(&n.spec)).map_err(|e| e.to_string())?;
        return Ok(NoiseSource::Samples(s));
    }
    let dist: NoiseDist = n
        .spec
        .parse()
        .map_err(|e| format!("noise {:?}: {e}", n.spec))?;
    dist.validate().map_err(|e| e.to_string())?;
    Ok(NoiseSource::Dist(dist))
}

/// Every evaluation column: the paper's Gaussian covariances, then the robustness settings.
fn columns(spec: &PresetSpec) -> Vec<EvalNoise> {
    let mut cols: Vec<EvalNoise> = spec
        .paper_covs
        .iter()
        .map(|&c| EvalNoise {
            label: gaussian_label(c),
            spec: if c == 0.0 {
                "zero".into()
            } else {
                format!("gaussian:{c}")
            },
            is_file: false,
        })
        .collect();
    cols.extend(spec.robustness.iter().cloned());
    cols
}

/// Every column of the study for one model file.
pub fn evaluate_model(
    bytes: &[u8],
    spec: &PresetSpec,
    threads: Option<usize>,
) -> CliResult<Vec<EvalRow>> {
    let view = ModelView::from_bytes(bytes).map_err(|e| e.to_string())?;
    let header = view.header().clone();
    let mut rows: Vec<EvalRow> = Vec::new();
    for col in columns(spec) {
        // Equal specs (Sigma 0.15 and "Gaussian 0.15") are the same episodes: run them once.
        let report: EvalReport = match rows.iter().find(|r| r.spec == col.spec) {
            Some(r) => r.report.clone(),
            None => {
                let noise = noise_source(&col)?;
                with_policy(bytes, |policy| {
                    in_pool(threads, || {
                        evaluate(
                            policy,
                            spec.eval_episodes,
                            &SceneGenerator::Authors,
                            &noise,
                            &header.reward,
                            &header.dynamics,
                            spec.eval_seed,
                        )
                    })
                })??
                .map_err(|e| e.to_string())?
            }
        };
        rows.push(EvalRow {
            noise: col.label.clone(),
            spec: col.spec.clone(),
            report,
        });
    }
    Ok(rows)
}

/// Mean of `f` over the DR records of the last quarter of training.
fn late_mean(s: &TrainSummary, f: impl Fn(&crate::train::log::DrRecord) -> f64) -> Option<f64> {
    let from = s.steps * 3 / 4;
    let late: Vec<f64> = s
        .log
        .dr
        .iter()
        .filter(|d| d.step >= from.min(s.steps.saturating_sub(WINDOW)))
        .map(f)
        .collect();
    (!late.is_empty()).then(|| late.iter().sum::<f64>() / late.len() as f64)
}

fn model_result(
    m: &ModelSpec,
    trained: &Trained,
    command: String,
    model_file: String,
    evals: Vec<EvalRow>,
) -> ModelResult {
    let s = match trained {
        Trained::Paper(s) => s,
        Trained::Fitted(f) => return fitted_result(m, f, command, model_file, evals),
    };
    let dr = s.algo == "drdqn";
    let c = &s.config;
    ModelResult {
        id: m.id.clone(),
        label: m.label.clone(),
        short: m.short.clone(),
        paper_row: m.paper_row.clone(),
        train_command: command,
        algo: s.algo.clone(),
        dr_target: dr.then(|| c.dr_target.name().to_string()),
        lipschitz_method: dr.then(|| c.lipschitz.to_string()),
        radius_rule: dr.then(|| c.radius.describe()),
        epsilon: s.epsilon as f64,
        final_l_h: s.final_l_h,
        final_penalty: s.final_penalty,
        late_robust_gap: if dr {
            late_mean(s, |d| d.robust_gap)
        } else {
            None
        },
        late_lambda: if dr {
            late_mean(s, |d| d.mean_lambda)
        } else {
            None
        },
        steps: s.steps,
        train_seconds: s.train_seconds,
        model_file,
        evals,
    }
}

fn fitted_result(
    m: &ModelSpec,
    s: &FittedSummary,
    command: String,
    model_file: String,
    evals: Vec<EvalRow>,
) -> ModelResult {
    let from = s.steps * 3 / 4;
    let late: Vec<f64> = s
        .log
        .steps
        .iter()
        .filter(|r| r.step > from)
        .map(|r| r.robust_gap)
        .collect();
    ModelResult {
        id: m.id.clone(),
        label: m.label.clone(),
        short: m.short.clone(),
        paper_row: m.paper_row.clone(),
        train_command: command,
        algo: "fitted".into(),
        dr_target: Some(
            if s.target_radius > 0.0 {
                "fitted dual"
            } else {
                "fitted mean"
            }
            .into(),
        ),
        lipschitz_method: None,
        radius_rule: Some(s.config.radius.describe()),
        epsilon: s.epsilon as f64,
        final_l_h: None,
        final_penalty: None,
        late_robust_gap: (!late.is_empty()).then(|| late.iter().sum::<f64>() / late.len() as f64),
        late_lambda: None,
        steps: s.steps,
        train_seconds: s.train_seconds,
        model_file,
        evals,
    }
}

/// Runs `wdrq reproduce`.
pub fn run(a: &ReproduceArgs) -> CliResult<()> {
    let started = Instant::now();
    let mut spec = PresetSpec::of(a.preset.into());
    for f in &a.eval_noise_file {
        NoiseSamples::load(f).map_err(|e| e.to_string())?;
        spec.robustness.push(EvalNoise {
            label: format!("file {}", f.display()),
            spec: f.display().to_string(),
            is_file: true,
        });
    }
    let dir = &a.out;
    for sub in ["models", "figures"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let mut models = Vec::new();
    let mut train_total = 0.0;
    for m in &spec.models {
        let (summary, command, path) = train_model(m, dir, a)?;
        train_total += summary.train_seconds();
        let bytes = read_model(&path)?;
        eprintln!("reproduce: evaluating {}", m.id);
        let evals = evaluate_model(&bytes, &spec, a.threads)?;
        let rel = format!("models/{}.wdrq", m.id);
        models.push(model_result(m, &summary, command, rel, evals));
    }
    let weights = super::reproduce_authors::weights_dir(a.authors_weights.as_deref())?;
    let (authors, notes) =
        super::reproduce_authors::rows(weights.as_deref(), dir, &spec, a.threads)?;
    for n in &notes {
        eprintln!("reproduce: {n}");
    }
    models.extend(authors);
    let oracle = if a.no_oracle {
        None
    } else {
        Some(super::reproduce_extras::oracle(
            &spec, &models, dir, a.threads,
        )?)
    };
    let figures = super::reproduce_extras::figures(&spec, &models, dir)?;
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // The program as `wdrq`, not this machine's path to it.
    let mut argv: Vec<String> = std::env::args().collect();
    if let Some(first) = argv.first_mut() {
        *first = "wdrq".into();
    }
    let command = shell_words(&argv);
    let results = Results {
        spec,
        command,
        finished_utc: crate::reproduce::results::utc_string(now),
        wall_seconds: started.elapsed().as_secs_f64(),
        train_seconds_total: train_total,
        machine: Machine::this(),
        models,
        oracle,
        figures,
        notes,
    };
    let json = serde_json::to_string_pretty(&results).map_err(|e| e.to_string())?;
    write_atomic(&dir.join("results.json"), json.as_bytes())?;
    write_atomic(&dir.join("tables.md"), tables_md(&results).as_bytes())?;
    println!(
        "reproduce: wrote {} and {} in {:.0} s",
        dir.join("results.json").display(),
        dir.join("tables.md").display(),
        results.wall_seconds
    );
    Ok(())
}

/// Runs `wdrq report`: `docs/RESULTS.md` (or `--out`) from a `results.json`, with its PNG
/// figures and a copy of the results copied to `results-figures/` beside the page.
pub fn report(a: &ReportArgs) -> CliResult<()> {
    let text =
        std::fs::read_to_string(&a.results).map_err(|e| format!("{}: {e}", a.results.display()))?;
    let results: Results =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", a.results.display()))?;
    let study_dir = a.results.parent().unwrap_or(Path::new("."));
    let out_dir = a
        .out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let fig_dir_name = "results-figures";
    let fig_dir = out_dir.join(fig_dir_name);
    std::fs::create_dir_all(&fig_dir).map_err(|e| format!("{}: {e}", fig_dir.display()))?;
    // The page embeds the PNGs; they and a copy of results.json go beside it, so the page can
    // be regenerated from what is committed (`--results <dir>/results-figures/results.json`).
    let mut copied = results.clone();
    copied.figures.clear();
    for f in results.figures.iter().filter(|f| f.ends_with(".png")) {
        let from = study_dir.join(f);
        let name = Path::new(f).file_name().ok_or_else(|| {
            format!(
                "{}: figure path {f:?} has no file name",
                a.results.display()
            )
        })?;
        let to = fig_dir.join(name);
        let same = match (from.canonicalize(), to.canonicalize()) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        };
        if !same {
            std::fs::copy(&from, &to).map_err(|e| format!("{}: {e}", from.display()))?;
        }
        copied.figures.push(name.to_string_lossy().into_owned());
    }
    let json = serde_json::to_string_pretty(&copied).map_err(|e| e.to_string())?;
    write_atomic(&fig_dir.join("results.json"), json.as_bytes())?;
    let page = results_md(&copied, &format!("{fig_dir_name}/"));
    write_atomic(&a.out, page.as_bytes())?;
    println!("report: wrote {}", a.out.display());
    Ok(())
}
