//! Progress when stderr is not a terminal (nohup, Slurm, a pipe): `wdrq train` (both
//! recipes) and `wdrq reproduce`'s trainings print plain lines, one at the start and one at
//! the end at least, in the format `trainer::progress` documents; `--quiet` prints none.

mod common;

use std::path::Path;

use common::{run, temp_dir, wdrq};
use trainer::progress::INTERVAL_ENV;

/// The fields of a plain progress line: (event, step, steps), after checking its format.
fn parse_line(line: &str) -> (String, u64, u64) {
    let (head, rest) = line
        .split_once(": step ")
        .unwrap_or_else(|| panic!("{line}"));
    let event = head
        .strip_prefix("train")
        .unwrap_or_else(|| panic!("{line}"));
    let (counts, rest) = rest.split_once(" (").unwrap_or_else(|| panic!("{line}"));
    let (step, steps) = counts.split_once('/').unwrap_or_else(|| panic!("{line}"));
    let (percent, rest) = rest
        .split_once("%), elapsed ")
        .unwrap_or_else(|| panic!("{line}"));
    percent.parse::<f64>().unwrap_or_else(|_| panic!("{line}"));
    let (clock, rest) = rest.split_once(", ").unwrap_or_else(|| panic!("{line}"));
    let clock: Vec<&str> = clock.split(':').collect();
    assert!(
        clock.len() == 3 && clock.iter().all(|c| c.parse::<u64>().is_ok()),
        "{line}"
    );
    let (rate, rest) = rest
        .split_once(" steps/s, eta ")
        .unwrap_or_else(|| panic!("{line}"));
    assert!(rate == "-" || rate.parse::<f64>().is_ok(), "{line}");
    let eta = rest.split(", ").next().unwrap_or("");
    assert!(eta == "-" || eta.split(':').count() == 3, "{line}");
    (
        event.trim().to_owned(),
        step.parse().unwrap_or_else(|_| panic!("{line}")),
        steps.parse().unwrap_or_else(|_| panic!("{line}")),
    )
}

/// The progress lines of `stderr`, parsed.
fn progress_lines(stderr: &str) -> Vec<(String, u64, u64)> {
    stderr
        .lines()
        .filter(|l| {
            l.starts_with("train start:") || l.starts_with("train:") || l.starts_with("train done:")
        })
        .map(parse_line)
        .collect()
}

/// Checks that `stderr` starts at step 0 and ends at `steps` of `steps`.
fn assert_start_and_end(stderr: &str, steps: u64) {
    let lines = progress_lines(stderr);
    assert!(lines.len() >= 2, "{stderr}");
    assert_eq!(lines[0], ("start".to_owned(), 0, steps), "{stderr}");
    assert_eq!(
        lines.last().unwrap(),
        &("done".to_owned(), steps, steps),
        "{stderr}"
    );
    let done = stderr
        .lines()
        .find(|l| l.starts_with("train done:"))
        .unwrap();
    assert!(
        done.contains(&format!("step {steps}/{steps} (100.0%)")),
        "{done}"
    );
}

fn train(dir: &Path, extra: &[&str], interval: &str) -> String {
    let (ok, _, err) = run(wdrq()
        .args(["train", "--eval-episodes", "0", "--out"])
        .arg(dir.join("m.wdrq"))
        .args(extra)
        .env(INTERVAL_ENV, interval));
    assert!(ok, "{err}");
    err
}

#[test]
fn the_paper_recipe_prints_start_steady_and_end_lines_off_a_terminal() {
    let dir = temp_dir("progress-paper");
    // Every step gets a line with interval 0, so each step's line is there in order.
    let err = train(&dir, &["--recipe", "paper", "--steps", "30"], "0");
    assert_start_and_end(&err, 30);
    let steps: Vec<u64> = progress_lines(&err).iter().map(|l| l.1).collect();
    assert!(steps.windows(2).all(|w| w[0] <= w[1]), "{steps:?}");
    assert!(steps.len() >= 30, "{err}");
    // The default interval (30 s) still gives the start and the end.
    let err = train(&dir, &["--recipe", "paper", "--steps", "30"], "30");
    assert_start_and_end(&err, 30);
    // --quiet and --json print none.
    for flag in ["--quiet", "--json"] {
        let err = train(&dir, &["--recipe", "paper", "--steps", "10", flag], "0");
        assert!(progress_lines(&err).is_empty(), "{flag}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_fitted_recipe_prints_its_validation_in_the_lines() {
    let dir = temp_dir("progress-fitted");
    let err = train(
        &dir,
        &[
            "--recipe",
            "fitted",
            "--steps",
            "6",
            "--batch",
            "32",
            "--walkers",
            "8",
            "--noise-atoms",
            "4",
            "--validate-every",
            "3",
            "--validate-episodes",
            "40",
        ],
        "0",
    );
    assert_start_and_end(&err, 6);
    assert!(
        err.lines().any(|l| l.starts_with("train")
            && l.contains(", validation ")
            && l.contains("reached")),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_interval_is_refused_before_training() {
    let dir = temp_dir("progress-bad");
    let out = dir.join("m.wdrq");
    let (ok, _, err) = run(wdrq()
        .args([
            "train",
            "--recipe",
            "paper",
            "--steps",
            "5",
            "--eval-episodes",
            "0",
            "--out",
        ])
        .arg(&out)
        .env(INTERVAL_ENV, "soon"));
    assert!(!ok);
    assert!(
        err.contains(INTERVAL_ENV) && err.contains("\"soon\""),
        "{err}"
    );
    assert!(!out.exists(), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_reproduce_training_job_prints_the_lines_off_a_terminal() {
    let dir = temp_dir("progress-reproduce");
    let (ok, _, err) = run(wdrq()
        .args(["reproduce", "--preset", "tiny", "--plan"])
        .arg(&dir));
    assert!(ok, "{err}");
    let plan: trainer::reproduce::Plan =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    let job = plan
        .jobs
        .iter()
        .map(|j| j.id.as_str())
        .find(|id| *id == "train-fitted")
        .unwrap_or_else(|| panic!("no train-fitted job in the tiny plan"));
    let (ok, _, err) = run(wdrq()
        .args(["reproduce", "--run-job"])
        .arg(&dir)
        .arg(job)
        .env(INTERVAL_ENV, "30"));
    assert!(ok, "{err}");
    assert_start_and_end(&err, 40);
    let _ = std::fs::remove_dir_all(&dir);
}
