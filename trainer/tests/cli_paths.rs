//! Paths the CLI must not trust: a FIFO where a file is read (an open would wait for a writer
//! forever), outputs that something else stands in the way of (refused before the run, the
//! old model kept, no temporary left), and names in a study plan that would lead out of its
//! directory.
//!
//! Every run that could hang without the fix is bounded with the extreme-value test's runner
//! (tests/support/cli_extremes.rs): stopped after a generous while, it counts as not refused.

mod common;
// Only the bounded runners are used here.
#[allow(dead_code)]
#[path = "../../tests/support/cli_extremes.rs"]
mod extremes;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::{fixture, run, temp_dir, wdrq};
use extremes::{run_capped, run_each_capped};

/// Long enough for any refusal on a loaded machine; only a run that hangs reaches it.
const BOUND: Duration = Duration::from_secs(60);

fn mkfifo(path: &Path) {
    let status = Command::new("mkfifo").arg(path).status().expect("mkfifo");
    assert!(status.success(), "mkfifo {}", path.display());
}

fn text(path: &Path) -> String {
    path.to_str().expect("utf-8 path").to_string()
}

/// The names of the temporary files (`*.tmp`) anywhere under `dir`.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in std::fs::read_dir(&d).unwrap().filter_map(Result::ok) {
            let path = entry.path();
            if path.is_dir() {
                todo.push(path);
            } else if path.to_string_lossy().ends_with(".tmp") {
                found.push(path);
            }
        }
    }
    found
}

#[test]
fn a_fifo_as_any_input_file_is_refused_not_waited_on() {
    let dir = temp_dir("fifo-inputs");
    let fifo = dir.join("in.fifo");
    mkfifo(&fifo);
    let study = dir.join("study");
    std::fs::create_dir_all(&study).unwrap();
    mkfifo(&study.join("plan.json"));
    let (f, model, out) = (
        text(&fifo),
        text(&fixture("dqn-f32.wdrq")),
        text(&dir.join("o")),
    );
    let s = text(&study);
    let cases: Vec<Vec<&str>> = vec![
        vec!["inspect", &f],
        vec!["eval", "--model", &f, "--episodes", "1"],
        vec!["export", "--model", &f, "--quant", "i8", "--out", &out],
        vec!["q-values", "--model", &f, "--states", &f],
        vec!["q-values", "--model", &model, "--states", &f],
        vec![
            "eval",
            "--model",
            &model,
            "--episodes",
            "1",
            "--noise-file",
            &f,
        ],
        vec!["eval", "--model", &model, "--episodes", "1", "--scenes", &f],
        vec![
            "train",
            "--scenes",
            &f,
            "--steps",
            "1",
            "--eval-episodes",
            "0",
            "--out",
            &out,
        ],
        vec!["import", &f, "--preset", "wdrq", "--out", &out],
        vec!["report", "--results", &f, "--out", &out],
        vec!["reproduce", "--run-job", &s, "train-dqn"],
        vec!["reproduce", "--merge", &s],
    ];
    let runs: Vec<Vec<String>> = cases
        .iter()
        .map(|c| c.iter().map(|a| a.to_string()).collect())
        .collect();
    let command = |args: &[String]| {
        let mut cmd = wdrq();
        cmd.args(args);
        cmd
    };
    for (args, code, err) in run_each_capped(&runs, command, BOUND) {
        assert!(
            code.is_some_and(|c| c != 0),
            "{args:?} did not end with an error (stopped after {BOUND:?}): {err}"
        );
        let named = if args[0] == "reproduce" {
            "plan.json"
        } else {
            "in.fifo"
        };
        assert!(
            err.contains(named) && err.contains("not a regular file") && err.contains("FIFO"),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A tiny `wdrq train` of `out`, bounded.
fn train(out: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let mut cmd = wdrq();
    cmd.args([
        "train",
        "--steps",
        "30",
        "--batch",
        "8",
        "--walkers",
        "4",
        "--noise-atoms",
        "4",
        "--validate-every",
        "10",
        "--validate-episodes",
        "4",
        "--eval-episodes",
        "0",
        "--threads",
        "1",
        "--quiet",
    ])
    .args(extra)
    .arg("--out")
    .arg(out);
    run_capped(&mut cmd, BOUND)
}

#[test]
fn an_output_in_the_way_is_refused_before_the_run_and_the_old_model_kept() {
    let dir = temp_dir("outputs-in-the-way");
    let old = std::fs::read(fixture("dqn-f32.wdrq")).unwrap();
    let model = dir.join("m.wdrq");
    // (what stands in the way, whether it is a directory, what the error says about it)
    let cases = [
        ("m.curves", false, "is a file, but a directory"),
        ("m.json", true, "is a directory, but a file"),
        (
            "m.curves/validation.csv",
            true,
            "is a directory, but a file",
        ),
        ("m.ckpt", false, "not a checkpoint"),
    ];
    for (name, is_dir, why) in cases {
        std::fs::write(&model, &old).unwrap();
        let blocker = dir.join(name);
        std::fs::create_dir_all(blocker.parent().unwrap()).unwrap();
        if is_dir {
            std::fs::create_dir_all(&blocker).unwrap();
        } else {
            std::fs::write(&blocker, b"notes").unwrap();
        }
        let (code, err) = train(&model, &[]);
        assert!(code.is_some_and(|c| c != 0), "{name}: {err}");
        assert!(err.contains(name) && err.contains(why), "{name}: {err}");
        assert_eq!(
            std::fs::read(&model).unwrap(),
            old,
            "{name}: model replaced"
        );
        assert!(blocker.exists(), "{name} removed");
        if name == "m.ckpt" {
            assert_eq!(std::fs::read(&blocker).unwrap(), b"notes", "m.ckpt changed");
        }
        assert_eq!(temporaries(&dir), Vec::<PathBuf>::new(), "{name}");
        let _ = std::fs::remove_dir_all(dir.join("m.curves"));
        let _ = std::fs::remove_dir_all(dir.join("m.json"));
        let _ = std::fs::remove_file(dir.join("m.ckpt"));
        let _ = std::fs::remove_file(dir.join("m.curves"));
    }
    // With the way clear the same run writes everything and leaves no temporary.
    let (code, err) = train(&model, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert_ne!(std::fs::read(&model).unwrap(), old);
    assert!(dir.join("m.json").is_file() && dir.join("m.curves/validation.csv").is_file());
    assert_eq!(temporaries(&dir), Vec::<PathBuf>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plot_whose_svg_is_in_the_way_writes_nothing() {
    let dir = temp_dir("plot-in-the-way");
    std::fs::create_dir_all(dir.join("p.svg")).unwrap();
    let (ok, _, err) = run(wdrq()
        .args([
            "plot",
            "--rollouts",
            "1",
            "--arrows",
            "4",
            "--heat-cells",
            "4",
        ])
        .args(["--noise-count", "16", "--model"])
        .arg(fixture("dqn-f32.wdrq"))
        .arg("--out")
        .arg(dir.join("p.png")));
    assert!(!ok);
    assert!(
        err.contains("p.svg") && err.contains("is a directory"),
        "{err}"
    );
    assert!(!dir.join("p.png").exists());
    assert_eq!(temporaries(&dir), Vec::<PathBuf>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes the `tiny` study's plan under `study` (no authors' weights) and returns it as JSON.
fn tiny_plan(study: &Path) -> serde_json::Value {
    let weights = study.with_file_name("no-weights");
    std::fs::create_dir_all(&weights).unwrap();
    let (ok, _, err) = run(wdrq()
        .args(["reproduce", "--preset", "tiny", "--authors-weights"])
        .arg(&weights)
        .arg("--plan")
        .arg(study));
    assert!(ok, "{err}");
    serde_json::from_str(&std::fs::read_to_string(study.join("plan.json")).unwrap()).unwrap()
}

fn save(study: &Path, plan: &serde_json::Value) {
    std::fs::write(study.join("plan.json"), plan.to_string()).unwrap();
}

#[test]
fn plan_names_that_would_leave_the_study_directory_are_refused() {
    let root = temp_dir("plan-traversal");
    let study = root.join("x").join("study");
    let pristine = tiny_plan(&study);
    // The case: a model id that climbs out (models/../../../escape.wdrq is root's).
    let mut plan = pristine.clone();
    let jobs = plan["jobs"].as_array_mut().unwrap();
    let train = jobs
        .iter_mut()
        .find(|j| j["job"]["kind"] == "train")
        .expect("a training job");
    let (job_id, model) = (
        train["id"].as_str().unwrap().to_string(),
        train["job"]["model"].as_str().unwrap().to_string(),
    );
    train["job"]["model"] = "../../../escape".into();
    for m in plan["spec"]["models"].as_array_mut().unwrap() {
        if m["id"] == model.as_str() {
            m["id"] = "../../../escape".into();
        }
    }
    save(&study, &plan);
    let (code, err) = run_capped(
        wdrq()
            .arg("reproduce")
            .arg("--run-job")
            .arg(&study)
            .arg(&job_id),
        BOUND,
    );
    assert!(code.is_some_and(|c| c != 0), "{err}");
    assert!(
        err.contains("plan.json")
            && err.contains(&job_id)
            && err.contains("`model`")
            && err.contains("../../../escape"),
        "{err}"
    );
    for ext in ["wdrq", "json", "curves", "ckpt"] {
        assert!(!root.join(format!("escape.{ext}")).exists(), "escape.{ext}");
    }
    // Every other name that becomes a path: an instance, an output, an empty id.
    let mut plan = pristine.clone();
    let eval = plan["jobs"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|j| j["job"]["kind"] == "eval")
        .expect("an evaluation job");
    eval["job"]["instance"] = "a/b".into();
    save(&study, &plan);
    let (ok, _, err) = run(wdrq().arg("reproduce").arg("--merge").arg(&study));
    assert!(!ok);
    assert!(err.contains("`instance`") && err.contains("a/b"), "{err}");
    let mut plan = pristine.clone();
    let merge = plan["jobs"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|j| j["job"]["kind"] == "merge")
        .expect("the merge job");
    merge["outputs"][0] = "/tmp/results.json".into();
    save(&study, &plan);
    let (ok, _, err) = run(wdrq().arg("reproduce").arg("--merge").arg(&study));
    assert!(!ok);
    assert!(
        err.contains("\"merge\"") && err.contains("`outputs`") && err.contains("/tmp/results.json"),
        "{err}"
    );
    let mut plan = pristine.clone();
    plan["spec"]["models"][0]["id"] = "".into();
    save(&study, &plan);
    let (ok, _, err) = run(wdrq().arg("reproduce").arg("--merge").arg(&study));
    assert!(!ok);
    assert!(
        err.contains("spec.models[0]") && err.contains("empty"),
        "{err}"
    );
    // The merge's own outputs are checked before it gathers anything.
    save(&study, &pristine);
    std::fs::create_dir_all(study.join("tables.md")).unwrap();
    let (ok, _, err) = run(wdrq().arg("reproduce").arg("--merge").arg(&study));
    assert!(!ok);
    assert!(
        err.contains("tables.md") && err.contains("is a directory"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn more_dual_depths_than_the_limit_are_refused() {
    let dir = temp_dir("dual-depths");
    let depths = vec!["1"; 17].join(",");
    for recipe in [
        &["--recipe", "fitted"][..],
        &["--recipe", "paper", "--algo", "drdqn"],
    ] {
        let mut cmd = wdrq();
        cmd.arg("train")
            .args(recipe)
            .args(["--steps", "2", "--eval-episodes", "0", "--quiet"])
            .arg(format!("--dual-depths={depths}"))
            .arg("--out")
            .arg(dir.join("m.wdrq"));
        let (code, err) = run_capped(&mut cmd, BOUND);
        assert!(code.is_some_and(|c| c != 0), "{recipe:?}: {err}");
        assert!(
            err.contains("--dual-depths") && err.contains("at most 16") && err.contains("17"),
            "{recipe:?}: {err}"
        );
        assert!(!dir.join("m.wdrq").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
