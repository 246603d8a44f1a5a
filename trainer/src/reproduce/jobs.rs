//! `wdrq reproduce` as independent jobs: `--plan DIR`, `--run-job DIR ID`, `--merge DIR`, and
//! the single-process study, which runs the same jobs in plan order and merges them.
//!
//! Every job writes only its own outputs, each through a temporary file and a rename, so a
//! killed job leaves either nothing or a whole file, and two workers on the same job each
//! rename a whole file of their own into place. A job whose outputs are all there is skipped;
//! a killed training resumes from its checkpoint (`wdrq train --resume`, bit for bit).

use std::path::Path;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use super::authors;
use super::study::{
    columns, evaluate_column, first_equal_column, model_file, model_result, parse_train,
    shell_words, train_argv, train_model,
};
use crate::cli::ReproduceArgs;
use crate::files::{check_output, write_atomic, OutputKind, StagedFiles};
use crate::model_file::read_model;
use crate::noise::NoiseSamples;
use crate::reproduce::plan::{instance_id, Cost, PLAN_FILE, PLAN_VERSION};
use crate::reproduce::render::tables_md;
use crate::reproduce::{
    EvalNoise, EvalRow, Job, JobKind, Machine, ModelResult, OracleResults, Plan, PresetSpec,
    Results,
};
use crate::CliResult;

/// Most seeds `--seeds` takes.
pub const MAX_SEEDS: usize = 1000;

/// The stages a scheduler runs in order; each stage's jobs are independent of each other.
pub const STAGES: [&str; 4] = ["train", "eval", "oracle", "merge"];

/// Runs `wdrq reproduce` in the mode its flags ask for.
pub fn run(a: &ReproduceArgs) -> CliResult<()> {
    if a.seeds == 0 || a.seeds > MAX_SEEDS {
        return Err(format!("--seeds must be 1 to {MAX_SEEDS}, got {}", a.seeds));
    }
    if let Some(dir) = &a.plan {
        let plan = build_plan(a, dir)?;
        save_plan(&plan, dir)?;
        print_plan(&plan, dir);
        return Ok(());
    }
    if let Some(words) = &a.run_job {
        let [dir, id] = words.as_slice() else {
            return Err("--run-job takes DIR and a job ID".into());
        };
        let dir = Path::new(dir);
        return run_job(&load_plan(dir)?, dir, id);
    }
    if let Some(dir) = &a.merge {
        let plan = load_plan(dir)?;
        return merge(&plan, dir, None);
    }
    let started = Instant::now();
    let dir = &a.out;
    let plan = build_plan(a, dir)?;
    save_plan(&plan, dir)?;
    for job in plan.jobs.iter().filter(|j| j.job != JobKind::Merge) {
        run_job(&plan, dir, &job.id)?;
    }
    merge(&plan, dir, Some(started))
}

/// The study `a` asks for, as jobs writing under `dir`.
pub fn build_plan(a: &ReproduceArgs, dir: &Path) -> CliResult<Plan> {
    let mut spec = PresetSpec::of(a.preset);
    for f in &a.eval_noise_file {
        NoiseSamples::load(f).map_err(|e| e.to_string())?;
        spec.robustness.push(EvalNoise {
            label: format!("file {}", f.display()),
            spec: f.display().to_string(),
            is_file: true,
        });
    }
    let seeds: Vec<u64> = (0..a.seeds as u64)
        .map(|k| a.seed.wrapping_add(k))
        .collect();
    let weights = authors::weights_dir(a.authors_weights.as_deref())?;
    let (nets, notes) = authors::available(weights.as_deref());
    let dir_text = dir.display().to_string();
    let command = |id: &str| -> Vec<String> {
        ["wdrq", "reproduce", "--run-job", &dir_text, id]
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    let cols = columns(&spec);
    // Columns with the same noise share their episodes: one evaluation job for each.
    let distinct: Vec<usize> = (0..cols.len())
        .filter(|&k| first_equal_column(&cols, k) == k)
        .collect();
    let eval_cpu = spec.eval_episodes as f64 * Cost::EVAL_EPISODE;
    let eval_threads = spec.eval_episodes.div_ceil(64).clamp(1, 256);
    let mut jobs = Vec::new();
    let mut modelling = Vec::new();
    for m in &spec.models {
        for &seed in &seeds {
            let inst = instance_id(&m.id, seed, seeds.len());
            let file = model_file(&inst);
            let train_id = format!("train-{inst}");
            let mut detail = train_argv(m, &dir.join(&file), seed, a.threads);
            detail.push("--resume".into());
            let (cpu_seconds, threads) = Cost::train(&parse_train(&detail, &m.id)?, spec.preset);
            jobs.push(Job {
                id: train_id.clone(),
                job: JobKind::Train {
                    model: m.id.clone(),
                    seed,
                },
                command: command(&train_id),
                detail: Some(detail),
                inputs: Vec::new(),
                outputs: vec![file.clone(), file.replace(".wdrq", ".json")],
                deps: Vec::new(),
                cpu_seconds,
                threads,
            });
            modelling.push(train_id.clone());
            for &k in &distinct {
                let id = format!("eval-{inst}-{k}");
                jobs.push(Job {
                    id: id.clone(),
                    job: JobKind::Eval {
                        instance: inst.clone(),
                        column: k,
                    },
                    command: command(&id),
                    detail: None,
                    inputs: vec![file.clone()],
                    outputs: vec![eval_file(&inst, k)],
                    deps: vec![train_id.clone()],
                    cpu_seconds: eval_cpu,
                    threads: eval_threads,
                });
            }
        }
    }
    for stem in &nets {
        let id = format!("authors-{stem}");
        let row = authors::row_id(stem).unwrap_or(stem);
        jobs.push(Job {
            id: id.clone(),
            job: JobKind::Authors {
                net: stem.to_string(),
            },
            command: command(&id),
            detail: None,
            inputs: Vec::new(),
            outputs: vec![model_file(row), format!("evals/{row}.json")],
            deps: Vec::new(),
            cpu_seconds: eval_cpu * distinct.len() as f64,
            threads: eval_threads,
        });
        modelling.push(id);
    }
    if !a.no_oracle {
        let grid_work = (0.25 / f64::from(spec.oracle_grid)).powi(2);
        jobs.push(Job {
            id: "oracle".into(),
            job: JobKind::Oracle,
            command: command("oracle"),
            detail: None,
            inputs: Vec::new(),
            outputs: vec![ORACLE_FILE.into()],
            deps: modelling.clone(),
            cpu_seconds: spec.oracle_scenes as f64 * Cost::ORACLE_SCENE * grid_work,
            threads: spec.oracle_scenes.max(1),
        });
    }
    let all: Vec<String> = jobs.iter().map(|j| j.id.clone()).collect();
    jobs.push(Job {
        id: "merge".into(),
        job: JobKind::Merge,
        command: vec![
            "wdrq".into(),
            "reproduce".into(),
            "--merge".into(),
            dir_text.clone(),
        ],
        detail: None,
        inputs: Vec::new(),
        outputs: MERGE_OUTPUTS.iter().map(|o| o.to_string()).collect(),
        deps: all,
        cpu_seconds: Cost::MERGE,
        threads: 1,
    });
    Ok(Plan {
        version: PLAN_VERSION,
        spec,
        seeds,
        threads: a.threads,
        no_oracle: a.no_oracle,
        authors_weights: weights.map(|w| w.display().to_string()),
        notes,
        created_unix: unix_now(),
        jobs,
    })
}

/// The files the merge writes (besides the figures).
const MERGE_OUTPUTS: [&str; 2] = ["results.json", "tables.md"];

/// Where the oracle job writes its results.
const ORACLE_FILE: &str = "oracle.json";

/// Where the evaluation of `instance` on column `k` goes.
fn eval_file(instance: &str, k: usize) -> String {
    format!("evals/{instance}/{k}.json")
}

fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// The stage of a job: every job of a stage depends only on earlier stages.
pub fn stage(kind: &JobKind) -> &'static str {
    match kind {
        JobKind::Train { .. } => "train",
        JobKind::Eval { .. } | JobKind::Authors { .. } => "eval",
        JobKind::Oracle => "oracle",
        JobKind::Merge => "merge",
    }
}

/// Writes `plan.json`, `jobs-<stage>.txt` (one job id a line, for job arrays and xargs) and
/// `jobs.tsv` (each job's stage, cores, estimated CPU seconds and dependencies).
fn save_plan(plan: &Plan, dir: &Path) -> CliResult<()> {
    for sub in ["models", "figures", "evals"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let json = serde_json::to_string_pretty(plan).map_err(|e| e.to_string())?;
    write_atomic(&dir.join(PLAN_FILE), json.as_bytes())?;
    for s in STAGES {
        let ids: Vec<&str> = plan
            .jobs
            .iter()
            .filter(|j| stage(&j.job) == s)
            .map(|j| j.id.as_str())
            .collect();
        let mut text = ids.join("\n");
        text.push('\n');
        write_atomic(&dir.join(format!("jobs-{s}.txt")), text.as_bytes())?;
    }
    // For schedulers that size each job: stage, id, cores, estimated CPU seconds, deps.
    let mut tsv = String::from("stage\tid\tthreads\tcpu_seconds\tdeps\n");
    for j in &plan.jobs {
        tsv.push_str(&format!(
            "{}\t{}\t{}\t{:.0}\t{}\n",
            stage(&j.job),
            j.id,
            j.threads,
            j.cpu_seconds.ceil(),
            j.deps.join(",")
        ));
    }
    write_atomic(&dir.join("jobs.tsv"), tsv.as_bytes())
}

/// Reads `DIR/plan.json`.
pub fn load_plan(dir: &Path) -> CliResult<Plan> {
    let path = dir.join(PLAN_FILE);
    let text = crate::files::read_regular_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (write a plan with `wdrq reproduce --plan {}` first)",
            path.display(),
            dir.display()
        )
    })?;
    let plan: Plan = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    if plan.version != PLAN_VERSION {
        return Err(format!(
            "{}: plan format {} (this wdrq reads {PLAN_VERSION})",
            path.display(),
            plan.version
        ));
    }
    plan.check_names()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(plan)
}

/// Prints the plan's size, critical path and makespans.
fn print_plan(plan: &Plan, dir: &Path) {
    let hours = |s: f64| s / 3600.0;
    let (critical, path) = plan.critical_path();
    println!(
        "plan: {} jobs in {} ({} preset, seeds {:?})",
        plan.jobs.len(),
        dir.join(PLAN_FILE).display(),
        plan.spec.preset.name(),
        plan.seeds
    );
    for s in STAGES {
        let (n, cpu) = plan
            .jobs
            .iter()
            .filter(|j| stage(&j.job) == s)
            .fold((0, 0.0), |(n, c), j| (n + 1, c + j.cpu_seconds));
        println!(
            "  {s:<6} {n:>5} jobs, {:>9.2} CPU-hours (ids in jobs-{s}.txt)",
            hours(cpu)
        );
    }
    println!("  total  {:>9.2} CPU-hours", hours(plan.cpu_seconds()));
    println!(
        "  critical path {:.2} h: {}",
        hours(critical),
        path.join(" -> ")
    );
    for cores in [2, 64, 512] {
        println!(
            "  makespan on {cores:>3} cores: {:.2} h",
            hours(plan.makespan(cores))
        );
    }
    for n in &plan.notes {
        println!("  note: {n}");
    }
}

/// Runs job `id` of `plan` in `dir`, or skips it when its outputs are all there.
pub fn run_job(plan: &Plan, dir: &Path, id: &str) -> CliResult<()> {
    let job = plan.job(id).ok_or_else(|| {
        format!(
            "{}: no job {id:?} (the ids are in jobs-<stage>.txt)",
            dir.join(PLAN_FILE).display()
        )
    })?;
    for dep in &job.deps {
        let done = plan
            .job(dep)
            .is_some_and(|d| d.outputs.iter().all(|o| dir.join(o).exists()));
        if !done {
            return Err(format!("job {id} needs job {dep} to have finished first"));
        }
    }
    let done = job.outputs.iter().all(|o| dir.join(o).exists());
    let threads = plan.threads;
    match &job.job {
        JobKind::Train { model, seed } => {
            let m = model_spec(plan, model)?;
            let inst = plan.instance(model, *seed);
            // Also when done: a model left by other settings is refused, not reused.
            train_model(m, &inst, *seed, threads, dir, true)?;
            Ok(())
        }
        _ if done => {
            eprintln!("reproduce: job {id} already done");
            Ok(())
        }
        JobKind::Eval { instance, column } => {
            let bytes = read_model(&dir.join(model_file(instance)))?;
            eprintln!("reproduce: evaluating {instance} on column {column}");
            let row = evaluate_column(&bytes, &plan.spec, *column, threads)?;
            write_json(&dir.join(eval_file(instance, *column)), &row)
        }
        JobKind::Authors { net } => {
            let weights = plan
                .authors_weights
                .as_deref()
                .ok_or("the plan has no authors' weights directory")?;
            let row = authors::row(Path::new(weights), net, dir, &plan.spec, threads)?;
            write_json(&dir.join(format!("evals/{}.json", row.id)), &row)
        }
        JobKind::Oracle => {
            let models = assemble_models(plan, dir, false)?;
            let oracle = super::extras::oracle(&plan.spec, &models, dir, threads)?;
            write_json(&dir.join(ORACLE_FILE), &oracle)
        }
        JobKind::Merge => merge(plan, dir, None),
    }
}

fn model_spec<'a>(plan: &'a Plan, id: &str) -> CliResult<&'a crate::reproduce::ModelSpec> {
    plan.spec
        .models
        .iter()
        .find(|m| m.id == id)
        .ok_or_else(|| format!("the plan's preset has no model {id:?}"))
}

fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> CliResult<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| format!("{}: {e}", parent.display()))?;
    }
    let json = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    write_atomic(path, json.as_bytes())
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> CliResult<T> {
    let text = crate::files::read_regular_to_string(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Every row of the study in table order: each preset model for each seed, then the
/// authors' networks; with `evals` their evaluations, read from the jobs' outputs.
fn assemble_models(plan: &Plan, dir: &Path, evals: bool) -> CliResult<Vec<ModelResult>> {
    let cols = columns(&plan.spec);
    let several = plan.seeds.len() > 1;
    let mut models = Vec::new();
    for m in &plan.spec.models {
        for &seed in &plan.seeds {
            let inst = plan.instance(&m.id, seed);
            let (trained, command, _) = train_model(m, &inst, seed, plan.threads, dir, false)?;
            let mut rows: Vec<EvalRow> = Vec::new();
            if evals {
                for (k, col) in cols.iter().enumerate() {
                    let first = first_equal_column(&cols, k);
                    let stored: EvalRow = read_json(&dir.join(eval_file(&inst, first)))?;
                    rows.push(EvalRow {
                        noise: col.label.clone(),
                        spec: col.spec.clone(),
                        report: stored.report,
                    });
                }
            }
            models.push(model_result(
                m,
                &inst,
                &trained,
                command,
                rows,
                several.then_some(seed),
            ));
        }
    }
    for job in &plan.jobs {
        if let JobKind::Authors { net } = &job.job {
            let id = authors::row_id(net).unwrap_or(net);
            models.push(read_json(&dir.join(format!("evals/{id}.json")))?);
        }
    }
    Ok(models)
}

/// Gathers the jobs' outputs into `results.json` and `tables.md` (and the figures).
/// `started` is the single-process run's start; a merge of a plan counts from its creation.
fn merge(plan: &Plan, dir: &Path, started: Option<Instant>) -> CliResult<()> {
    for out in MERGE_OUTPUTS {
        check_output(&dir.join(out), OutputKind::File)?;
    }
    let models = assemble_models(plan, dir, true)?;
    let oracle: Option<OracleResults> = if plan.no_oracle {
        None
    } else {
        Some(read_json(&dir.join(ORACLE_FILE))?)
    };
    let figures = super::extras::figures(&plan.spec, &models, dir)?;
    let now = unix_now();
    // The program as `wdrq`, not this machine's path to it.
    let mut argv: Vec<String> = std::env::args().collect();
    if let Some(first) = argv.first_mut() {
        *first = "wdrq".into();
    }
    let results = Results {
        spec: plan.spec.clone(),
        command: shell_words(&argv),
        finished_utc: crate::reproduce::results::utc_string(now),
        wall_seconds: match started {
            Some(t) => t.elapsed().as_secs_f64(),
            None => now.saturating_sub(plan.created_unix) as f64,
        },
        train_seconds_total: models.iter().map(|m| m.train_seconds).sum(),
        machine: Machine::this(),
        models,
        oracle,
        figures,
        notes: plan.notes.clone(),
    };
    let json = serde_json::to_string_pretty(&results).map_err(|e| e.to_string())?;
    let [results_file, tables_file] = MERGE_OUTPUTS.map(|o| dir.join(o));
    // Both or neither: a merge is done when both are there.
    let mut staged = StagedFiles::default();
    staged.write(&results_file, json.as_bytes())?;
    staged.write(&tables_file, tables_md(&results).as_bytes())?;
    staged.commit()?;
    println!(
        "reproduce: wrote {} and {} in {:.0} s",
        results_file.display(),
        tables_file.display(),
        results.wall_seconds
    );
    Ok(())
}
