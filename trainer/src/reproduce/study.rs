//! `wdrq reproduce` and `wdrq report`: the paper's study in one command, and its results page.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use clap::Parser;
use policy_core::model::ModelView;

use crate::cli::{Cli, Command, RecipeArg, ReportArgs, TrainArgs};
use crate::env::{evaluate, SceneGenerator};
use crate::files::write_atomic;
use crate::model_file::with_policy;
use crate::noise::{NoiseDist, NoiseSamples, NoiseSource};
use crate::pool::in_pool;
use crate::reproduce::provenance::PathBase;
use crate::reproduce::render::results_md;
use crate::reproduce::results::gaussian_label;
use crate::reproduce::{EvalNoise, EvalRow, ModelResult, ModelSpec, PresetSpec, Results};
use crate::train::log::WINDOW;
use crate::training::fitted::FittedSummary;
use crate::training::{Finished, TrainSummary};
use crate::CliResult;

/// Pixel size of the study's policy figure (three models side by side).
pub const POLICY_FIGURE_SIZE: (u32, u32) = (1560, 1440);
/// Pixel size of the study's training-curve figure.
pub const CURVES_FIGURE_SIZE: (u32, u32) = (1200, 1300);

/// `words` as one shell command line, quoting what needs it.
pub fn shell_words(words: &[String]) -> String {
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

/// The `wdrq train` argument vector for one model of the study trained with `seed`.
pub fn train_argv(
    m: &ModelSpec,
    model_path: &Path,
    seed: u64,
    threads: Option<usize>,
) -> Vec<String> {
    let mut argv = vec!["wdrq".to_string(), "train".to_string()];
    argv.extend(m.train_flags.iter().cloned());
    argv.extend(
        [
            "--seed",
            &seed.to_string(),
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
    if let Some(t) = threads {
        argv.extend(["--threads".to_string(), t.to_string()]);
    }
    argv
}

/// A `wdrq train` argument vector of model `id` as the CLI parses it: the study's flags have
/// one grammar, the CLI's.
pub fn parse_train(argv: &[String], id: &str) -> CliResult<TrainArgs> {
    let cli = Cli::try_parse_from(argv).map_err(|e| format!("{id}: {e}"))?;
    match cli.command {
        Command::Train(args) => Ok(*args),
        _ => Err(format!("{id}: not a train command")),
    }
}

/// Where the study keeps the model of `instance`, relative to its directory.
pub fn model_file(instance: &str) -> String {
    format!("models/{instance}.wdrq")
}

/// Trains `m` with `seed` as `instance` unless a finished model and its summary are already
/// there (a killed run resumes from its checkpoint); with `train` false it only reads them.
pub fn train_model(
    m: &ModelSpec,
    instance: &str,
    seed: u64,
    threads: Option<usize>,
    dir: &Path,
    train: bool,
) -> CliResult<(Finished, String, PathBuf)> {
    let model_path = dir.join(model_file(instance));
    let summary_path = model_path.with_extension("json");
    let argv = train_argv(m, &model_path, seed, threads);
    let command = shell_words(&argv);
    let mut resumable = argv.clone();
    resumable.push("--resume".into());
    let mut args = parse_train(&resumable, &m.id)?;
    // The study trains `--quiet` (its commands are recorded so): no bar on a terminal, where
    // its own lines say what runs; off one (nohup, Slurm) the plain progress lines, or a long
    // training says nothing for its whole run.
    args.quiet &= std::io::stderr().is_terminal();
    let args = &args;
    let reuse = model_path.exists() && summary_path.exists();
    if !reuse && !train {
        return Err(format!(
            "{}: not trained yet (run its train job first)",
            model_path.display()
        ));
    }
    if reuse {
        if train {
            eprintln!("reproduce: {instance} already trained, reusing it");
        }
    } else {
        eprintln!("reproduce: training {instance} ({command})");
        crate::training::run_with(args, &mut |_| std::ops::ControlFlow::Continue(()))?;
    }
    let text = crate::files::read_regular_to_string(&summary_path)
        .map_err(|e| format!("{}: {e}", summary_path.display()))?;
    let other = || {
        format!(
            "{}: was trained with other settings than `{command}` (another preset or seed?); \
             use another --out or delete the model and its .json",
            summary_path.display()
        )
    };
    let dynamics = crate::settings::scene_generator(&args.scenes)?.1;
    let trained = if args.recipe == RecipeArg::Fitted {
        let summary: FittedSummary =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", summary_path.display()))?;
        let mut expected = crate::training::fitted::fitted_config_from_args(args)?;
        if let Some(d) = dynamics {
            expected.dynamics = d;
        }
        if summary.config != expected {
            return Err(other());
        }
        Finished::Fitted(Box::new(summary))
    } else {
        let summary: TrainSummary =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", summary_path.display()))?;
        // A model left by another preset or seed in the same directory must not pass as this one.
        let mut expected = crate::training::config_from_args(args);
        if let Some(d) = dynamics {
            expected.dynamics = d;
        }
        if summary.config != expected {
            return Err(other());
        }
        Finished::Paper(Box::new(summary))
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
pub fn columns(spec: &PresetSpec) -> Vec<EvalNoise> {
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

/// The column whose episodes column `k` shares: equal specs (Sigma 0.15 and "Gaussian 0.15")
/// are the same episodes, evaluated once.
pub fn first_equal_column(cols: &[EvalNoise], k: usize) -> usize {
    cols.iter()
        .position(|c| c.spec == cols[k].spec)
        .unwrap_or(k)
}

/// Column `k` of the study for one model file.
pub fn evaluate_column(
    bytes: &[u8],
    spec: &PresetSpec,
    k: usize,
    threads: Option<usize>,
) -> CliResult<EvalRow> {
    let view = ModelView::from_bytes(bytes).map_err(|e| e.to_string())?;
    let header = view.header().clone();
    let cols = columns(spec);
    let col = cols
        .get(k)
        .ok_or_else(|| format!("no evaluation column {k}"))?;
    let noise = noise_source(col)?;
    let report = with_policy(bytes, |policy| {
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
    .map_err(|e| e.to_string())?;
    Ok(EvalRow {
        noise: col.label.clone(),
        spec: col.spec.clone(),
        report,
    })
}

/// Every column of the study for one model file.
pub fn evaluate_model(
    bytes: &[u8],
    spec: &PresetSpec,
    threads: Option<usize>,
) -> CliResult<Vec<EvalRow>> {
    let cols = columns(spec);
    let mut rows: Vec<EvalRow> = Vec::new();
    for k in 0..cols.len() {
        let first = first_equal_column(&cols, k);
        let row = if first < k {
            EvalRow {
                noise: cols[k].label.clone(),
                spec: cols[k].spec.clone(),
                report: rows[first].report.clone(),
            }
        } else {
            evaluate_column(bytes, spec, k, threads)?
        };
        rows.push(row);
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

/// The study row of `m` trained as `instance` (its model in [`model_file`]`(instance)`);
/// `seed` is set when the study trained several seeds.
pub fn model_result(
    m: &ModelSpec,
    instance: &str,
    trained: &Finished,
    command: String,
    evals: Vec<EvalRow>,
    seed: Option<u64>,
) -> ModelResult {
    let file = model_file(instance);
    let mut row = match trained {
        Finished::Paper(s) => paper_result(m, s, command, file, evals),
        Finished::Fitted(f) => fitted_result(m, f, command, file, evals),
    };
    row.id = instance.to_string();
    if let Some(s) = seed {
        row.label = format!("{}, seed {s}", m.label);
        row.group = Some(m.id.clone());
        row.seed = Some(s);
    }
    row
}

fn paper_result(
    m: &ModelSpec,
    s: &TrainSummary,
    command: String,
    model_file: String,
    evals: Vec<EvalRow>,
) -> ModelResult {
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
        group: None,
        seed: None,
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
        group: None,
        seed: None,
    }
}

/// Runs `wdrq report`: `docs/RESULTS.md` (or `--out`) from a `results.json`, with its PNG
/// figures and a copy of the results copied to `results-figures/` beside the page.
pub fn report(a: &ReportArgs) -> CliResult<()> {
    let text = crate::files::read_regular_to_string(&a.results)
        .map_err(|e| format!("{}: {e}", a.results.display()))?;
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
            let bytes = crate::files::read_regular(&from)
                .map_err(|e| format!("{}: {e}", from.display()))?;
            write_atomic(&to, &bytes)?;
        }
        copied.figures.push(name.to_string_lossy().into_owned());
    }
    let json = serde_json::to_string_pretty(&copied).map_err(|e| e.to_string())?;
    write_atomic(&fig_dir.join("results.json"), json.as_bytes())?;
    let base = PathBase::for_page(&a.out);
    let page = results_md(&copied, &format!("{fig_dir_name}/"), &base);
    write_atomic(&a.out, page.as_bytes())?;
    println!("report: wrote {}", a.out.display());
    Ok(())
}
