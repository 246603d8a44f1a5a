//! Shared by the extreme-value CLI tests of `wdrq` (trainer/tests/cli_extremes.rs) and
//! `wdrq-host` (runtime-host/tests/host_extremes.rs), which include this file with `#[path]`:
//! they live in two packages because only a package's own tests get its binary's path.
//!
//! A flag is driven with each of [`EXTREMES`], the eight runs at once (each with its own
//! outputs or service); a run that does real work with a valid value is stopped after a while and only
//! what it printed until then is checked (a panic prints at once), so the outcome does not
//! depend on the machine's speed or load.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The values every numeric flag is given.
pub const EXTREMES: [&str; 8] = [
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "18446744073709551615",
    "-1",
    "0",
];

/// `base` with its own value of `flag` (if any) dropped and `flag=value` appended.
pub fn with_flag(base: &[String], flag: &str, value: &str) -> Vec<String> {
    let mut args = Vec::new();
    let mut i = 0;
    while i < base.len() {
        if base[i] == flag {
            i += 2;
            continue;
        }
        args.push(base[i].clone());
        i += 1;
    }
    args.push(format!("{flag}={value}"));
    args
}

/// Runs every argument vector of `runs` at once, each through `command` and capped by
/// `limit` as [`run_capped`] does; returns (args, exit code if it ended by itself, stderr) in
/// the order of `runs`.
pub fn run_each_capped(
    runs: &[Vec<String>],
    command: impl Fn(&[String]) -> Command + Sync,
    limit: Duration,
) -> Vec<(Vec<String>, Option<i32>, String)> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = runs
            .iter()
            .map(|args| {
                let command = &command;
                scope.spawn(move || {
                    let (code, err) = run_capped(&mut command(args), limit);
                    (args.clone(), code, err)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a run's thread"))
            .collect()
    })
}

/// Runs `cmd` for at most `limit`, then SIGTERMs it (a server shuts down and removes its
/// services) and, after up to 20 s more, kills it; returns (exit code if it ended by itself,
/// stderr).
pub fn run_capped(cmd: &mut Command, limit: Duration) -> (Option<i32>, String) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the binary");
    let started = Instant::now();
    let code = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status.code();
        }
        if started.elapsed() > limit {
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let deadline = Instant::now() + Duration::from_secs(20);
            while child.try_wait().expect("wait").is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    (code, err)
}

/// Asserts that a run did not panic and that a failure said why.
pub fn check_outcome(args: &[String], code: Option<i32>, err: &str) {
    assert!(
        !err.contains("panicked") && code != Some(101),
        "{args:?} panicked: {err}"
    );
    if code.is_some_and(|c| c != 0) {
        assert!(
            err.to_lowercase().contains("error") || err.contains("rejected"),
            "{args:?} failed without an error message: {err}"
        );
    }
}
