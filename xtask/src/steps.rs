//! The CI step runner: named steps, per-step headers and wall time, fail-fast, summary table.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// Shared inputs for every step.
pub struct Context {
    /// Root of the Cargo workspace (the directory holding the top-level `Cargo.toml`).
    pub root: PathBuf,
}

/// What a step returns: `Err` carries a human-readable reason.
pub type StepResult = Result<(), String>;

/// One named CI step.
pub struct Step {
    /// Short name used by `--skip` and in the summary.
    pub name: &'static str,
    /// One-line description printed by `--list` and in the step header.
    pub about: &'static str,
    /// The work itself.
    pub run: fn(&Context) -> StepResult,
}

/// How a step ended, for the summary table.
enum Outcome {
    Passed(Duration),
    Failed(Duration),
    Skipped,
    NotRun,
}

/// Prints every step's name and description, in run order.
pub fn list(steps: &[Step]) {
    let width = name_width(steps);
    for (i, step) in steps.iter().enumerate() {
        println!("{:>2}. {:<width$}  {}", i + 1, step.name, step.about);
    }
}

/// Checks that every name in `skip` is a known step.
pub fn validate_skips(steps: &[Step], skip: &[String]) -> Result<(), String> {
    for name in skip {
        if !steps.iter().any(|s| s.name == name) {
            let known: Vec<&str> = steps.iter().map(|s| s.name).collect();
            return Err(format!(
                "unknown step `{name}` in --skip; known steps: {}",
                known.join(", ")
            ));
        }
    }
    Ok(())
}

/// Runs `steps` in order, skipping those named in `skip`, stopping at the first failure.
///
/// Always prints the summary table; the error names the step that failed.
pub fn run_all(ctx: &Context, steps: &[Step], skip: &[String]) -> Result<(), String> {
    validate_skips(steps, skip)?;
    let total = steps.len();
    let started = Instant::now();
    let mut outcomes: Vec<Outcome> = Vec::with_capacity(total);
    let mut failure: Option<(&str, String)> = None;

    for (i, step) in steps.iter().enumerate() {
        if failure.is_some() {
            outcomes.push(Outcome::NotRun);
            continue;
        }
        if skip.iter().any(|s| s == step.name) {
            println!("\n==> [{}/{total}] {}: skipped (--skip)", i + 1, step.name);
            outcomes.push(Outcome::Skipped);
            continue;
        }
        println!("\n==> [{}/{total}] {}: {}", i + 1, step.name, step.about);
        let t0 = Instant::now();
        let result = (step.run)(ctx);
        let dt = t0.elapsed();
        match result {
            Ok(()) => {
                println!("<== {} ok in {}", step.name, fmt_duration(dt));
                outcomes.push(Outcome::Passed(dt));
            }
            Err(msg) => {
                println!("<== {} FAILED after {}", step.name, fmt_duration(dt));
                outcomes.push(Outcome::Failed(dt));
                failure = Some((step.name, msg));
            }
        }
    }

    print_summary(steps, &outcomes, started.elapsed());
    match failure {
        Some((name, msg)) => Err(format!("CI step `{name}` failed: {msg}")),
        None => Ok(()),
    }
}

fn print_summary(steps: &[Step], outcomes: &[Outcome], total: Duration) {
    let width = name_width(steps).max("step".len());
    println!("\nSummary");
    println!("{:<width$}  {:<8}  {:>9}", "step", "status", "time");
    println!("{:-<width$}  {:-<8}  {:->9}", "", "", "");
    for (step, outcome) in steps.iter().zip(outcomes) {
        let (status, time) = match outcome {
            Outcome::Passed(d) => ("ok", fmt_duration(*d)),
            Outcome::Failed(d) => ("FAILED", fmt_duration(*d)),
            Outcome::Skipped => ("skipped", String::new()),
            Outcome::NotRun => ("not run", String::new()),
        };
        println!("{:<width$}  {:<8}  {:>9}", step.name, status, time);
    }
    println!("{:-<width$}  {:-<8}  {:->9}", "", "", "");
    println!("{:<width$}  {:<8}  {:>9}", "total", "", fmt_duration(total));
}

fn name_width(steps: &[Step]) -> usize {
    steps.iter().map(|s| s.name.len()).max().unwrap_or(0)
}

/// Formats a duration as seconds with one decimal, or minutes and seconds past a minute.
pub fn fmt_duration(d: Duration) -> String {
    let secs = d.as_secs_f64();
    if secs < 60.0 {
        format!("{secs:.1}s")
    } else {
        let whole = d.as_secs();
        format!("{}m{:02}s", whole / 60, whole % 60)
    }
}

/// Renders a command line for display, e.g. `cargo fmt --all -- --check`.
pub fn display_command(program: &OsStr, args: &[&OsStr]) -> String {
    let mut parts = vec![program.to_string_lossy().into_owned()];
    parts.extend(args.iter().map(|a| a.to_string_lossy().into_owned()));
    parts.join(" ")
}

/// Runs a prepared command with inherited stdio, echoing it first; non-zero exit is an error.
pub fn run_command(cmd: &mut Command) -> StepResult {
    let args: Vec<&OsStr> = cmd.get_args().collect();
    let shown = display_command(cmd.get_program(), &args);
    println!("$ {shown}");
    let status = cmd
        .status()
        .map_err(|e| format!("could not start `{shown}`: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{shown}` exited with {status}"))
    }
}

/// Runs `cargo args...` in `dir` (see [`run_command`]), without incremental compilation.
///
/// These builds start from nothing and are thrown away, so incremental state is only disk: it
/// was 1.1 GB of a clean CI run's 6.1 GB. An explicit `CARGO_INCREMENTAL` in the environment wins.
pub fn cargo<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> StepResult {
    run_command(&mut cargo_command(dir, args))
}

/// The command [`cargo`] runs, for a caller that adds environment variables first.
pub fn cargo_command<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> Command {
    let mut cmd = Command::new("cargo");
    cmd.args(args).current_dir(dir);
    if std::env::var_os("CARGO_INCREMENTAL").is_none() {
        cmd.env("CARGO_INCREMENTAL", "0");
    }
    cmd
}

/// Builds `wdrq` (release) and returns its path.
pub fn build_wdrq(root: &Path) -> Result<PathBuf, String> {
    cargo(
        root,
        &["build", "--release", "-p", "trainer", "--bin", "wdrq"],
    )?;
    Ok(target_dir(root).join("release").join("wdrq"))
}

/// Which debug `wdrq` a step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DebugCli {
    /// Build it for this step alone (`cargo build -p trainer --bin wdrq`).
    Own,
    /// Take the one the `test` step built (`cargo test --workspace --all-targets`, a no-op
    /// after that step). Any other selection resolves the dependencies' features differently
    /// (dev-dependencies and other members unify them) and recompiles some 30 crates: a minute
    /// of CI.
    AfterTests,
}

/// Builds the debug `wdrq` as `how` says and returns its path.
pub fn debug_wdrq(root: &Path, how: DebugCli) -> Result<PathBuf, String> {
    match how {
        DebugCli::Own => cargo(root, &["build", "-p", "trainer", "--bin", "wdrq"])?,
        DebugCli::AfterTests => cargo(root, &["test", "--workspace", "--all-targets", "--no-run"])?,
    }
    Ok(target_dir(root).join("debug").join("wdrq"))
}

/// Cargo's target directory: `CARGO_TARGET_DIR` or `target/` under the root.
pub fn target_dir(root: &Path) -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(t) if !t.is_empty() => root.join(t),
        _ => root.join("target"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(_: &Context) -> StepResult {
        Ok(())
    }
    fn fail(_: &Context) -> StepResult {
        Err("boom".into())
    }

    fn ctx() -> Context {
        Context {
            root: PathBuf::from("."),
        }
    }

    #[test]
    fn stops_at_first_failure_and_names_it() {
        let steps = [
            Step {
                name: "a",
                about: "",
                run: ok,
            },
            Step {
                name: "b",
                about: "",
                run: fail,
            },
            Step {
                name: "c",
                about: "",
                run: |_| panic!("must not run"),
            },
        ];
        let err = run_all(&ctx(), &steps, &[]).unwrap_err();
        assert!(err.contains("`b`") && err.contains("boom"), "{err}");
    }

    #[test]
    fn skip_and_unknown_skip() {
        let steps = [
            Step {
                name: "a",
                about: "",
                run: ok,
            },
            Step {
                name: "b",
                about: "",
                run: fail,
            },
        ];
        assert!(run_all(&ctx(), &steps, &["b".into()]).is_ok());
        let err = run_all(&ctx(), &steps, &["nope".into()]).unwrap_err();
        assert!(err.contains("nope") && err.contains("a, b"), "{err}");
    }

    #[test]
    fn durations() {
        assert_eq!(fmt_duration(Duration::from_millis(1234)), "1.2s");
        assert_eq!(fmt_duration(Duration::from_secs(125)), "2m05s");
    }
}
