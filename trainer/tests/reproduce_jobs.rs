//! `wdrq reproduce` as jobs: the `tiny` plan run by two workers (`xargs -P 2` over
//! `--run-job`, stage by stage) merges to the single-process study's numbers; a killed
//! training job and two workers racing on one job both end in the uninterrupted model; the
//! `paper` plan's structure and predicted makespan.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{run, temp_dir, wdrq};
use trainer::reproduce::{Plan, Results};

fn run_ok(cmd: &mut Command) -> String {
    let (ok, stdout, stderr) = run(cmd);
    assert!(ok, "stdout:\n{stdout}\nstderr:\n{stderr}");
    stdout
}

/// The results with what differs between any two runs (clocks, the command, the paths in
/// the training commands) blanked.
fn comparable(dir: &Path) -> Results {
    let text = std::fs::read_to_string(dir.join("results.json")).unwrap();
    let mut r: Results = serde_json::from_str(&text).unwrap();
    r.command.clear();
    r.finished_utc.clear();
    r.wall_seconds = 0.0;
    r.train_seconds_total = 0.0;
    let dir_text = dir.display().to_string();
    for m in &mut r.models {
        m.train_seconds = 0.0;
        m.train_command = m.train_command.replace(&dir_text, "DIR");
    }
    if let Some(o) = &mut r.oracle {
        o.seconds = 0.0;
    }
    r
}

fn plan_of(dir: &Path) -> Plan {
    serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap()
}

#[test]
fn tiny_plan_by_two_workers_merges_to_the_single_process_study() {
    let root = temp_dir("jobs-tiny");
    let (single, jobs) = (root.join("single"), root.join("jobs"));
    let common_args = ["reproduce", "--preset", "tiny", "--authors-weights"];
    // An empty weights directory: the authors' rows are tested in reproduce.rs.
    let weights = root.join("no-weights");
    std::fs::create_dir_all(&weights).unwrap();
    run_ok(
        wdrq()
            .args(common_args)
            .arg(&weights)
            .arg("--out")
            .arg(&single),
    );
    let printed = run_ok(
        wdrq()
            .args(common_args)
            .arg(&weights)
            .arg("--plan")
            .arg(&jobs),
    );
    assert!(printed.contains("critical path") && printed.contains("makespan on 512 cores"));
    let bin = env!("CARGO_BIN_EXE_wdrq");
    for stage in ["train", "eval", "oracle", "merge"] {
        let list = jobs.join(format!("jobs-{stage}.txt"));
        let status = Command::new("xargs")
            .args(["-P", "2", "-n", "1", bin, "reproduce", "--run-job"])
            .arg(&jobs)
            .stdin(std::fs::File::open(&list).unwrap())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .unwrap();
        assert!(status.success(), "stage {stage} failed");
    }
    assert_eq!(comparable(&single), comparable(&jobs));
    // A finished job is skipped, and the merge can be repeated.
    let (ok, _, stderr) = run(wdrq()
        .args(["reproduce", "--run-job"])
        .arg(&jobs)
        .arg("eval-dqn-0"));
    assert!(ok && stderr.contains("already done"), "{stderr}");
    run_ok(wdrq().args(["reproduce", "--merge"]).arg(&jobs));
    assert_eq!(comparable(&single), comparable(&jobs));
    // A job whose dependency has not run is refused, naming it.
    let fresh = root.join("fresh");
    run_ok(
        wdrq()
            .args(common_args)
            .arg(&weights)
            .arg("--plan")
            .arg(&fresh),
    );
    let (ok, _, stderr) = run(wdrq()
        .args(["reproduce", "--run-job"])
        .arg(&fresh)
        .arg("eval-dqn-0"));
    assert!(!ok && stderr.contains("needs job train-dqn"), "{stderr}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_killed_or_raced_training_job_ends_in_the_uninterrupted_model() {
    let root = temp_dir("jobs-kill");
    let job = "train-drdqn-dual";
    let model = "models/drdqn-dual.wdrq";
    let dirs = ["whole", "killed", "raced"].map(|d| root.join(d));
    for d in &dirs {
        run_ok(
            wdrq()
                .args(["reproduce", "--preset", "tiny", "--plan"])
                .arg(d),
        );
    }
    let run_job = |dir: &Path| {
        let mut c = wdrq();
        c.args(["reproduce", "--run-job"])
            .arg(dir)
            .arg(job)
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        c
    };
    assert!(run_job(&dirs[0]).status().unwrap().success());
    let whole = std::fs::read(dirs[0].join(model)).unwrap();

    // Killed part way (or, on a fast machine, after it finished: the rerun must agree either
    // way), then run again.
    let mut child = run_job(&dirs[1]).spawn().unwrap();
    let started = Instant::now();
    while started.elapsed() < Duration::from_millis(700) && child.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    assert!(run_job(&dirs[1]).status().unwrap().success());
    assert_eq!(std::fs::read(dirs[1].join(model)).unwrap(), whole);

    // Two workers on the same job at once: each renames a whole file of its own into place.
    let a = run_job(&dirs[2]).spawn().unwrap();
    let b = run_job(&dirs[2]).spawn().unwrap();
    for mut w in [a, b] {
        assert!(w.wait().unwrap().success());
    }
    assert_eq!(std::fs::read(dirs[2].join(model)).unwrap(), whole);
    let leftovers: Vec<_> = std::fs::read_dir(dirs[2].join("models"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn paper_plan_with_five_seeds_is_a_sound_graph_under_two_hours_on_512_cores() {
    let root = temp_dir("jobs-paper");
    let dir = root.join("paper");
    let printed = run_ok(
        wdrq()
            .args(["reproduce", "--preset", "paper", "--seeds", "5", "--plan"])
            .arg(&dir),
    );
    let plan = plan_of(&dir);
    assert_eq!(plan.seeds, vec![0, 1, 2, 3, 4]);
    let trains = plan
        .jobs
        .iter()
        .filter(|j| j.id.starts_with("train-"))
        .count();
    assert_eq!(trains, 5 * plan.spec.models.len());
    let mut outputs = std::collections::HashSet::new();
    for (k, job) in plan.jobs.iter().enumerate() {
        // Dependencies come first; nothing is written by two jobs; every input is an output
        // of a dependency.
        for d in &job.deps {
            let at = plan.jobs.iter().position(|j| &j.id == d).unwrap();
            assert!(at < k, "{} before its dependency {d}", job.id);
        }
        for o in &job.outputs {
            assert!(outputs.insert(o.clone()), "{o} written by two jobs");
        }
        for i in &job.inputs {
            assert!(
                job.deps
                    .iter()
                    .any(|d| plan.job(d).unwrap().outputs.contains(i)),
                "{} reads {i}, which no dependency writes",
                job.id
            );
        }
        assert!(job.cpu_seconds > 0.0 && job.threads >= 1);
    }
    let (critical, path) = plan.critical_path();
    let on_512 = plan.makespan(512);
    assert!(
        on_512 >= critical - 1e-6 && on_512 < 2.0 * 3600.0,
        "{on_512} s"
    );
    assert!(plan.makespan(64) > on_512 && plan.makespan(2) > plan.makespan(64));
    assert!(path.first().unwrap().starts_with("train-") && path.last().unwrap() == "merge");
    assert!(printed.contains(&format!("{:.2} h", on_512 / 3600.0)));
    let _ = std::fs::remove_dir_all(&root);
}
