//! Every numeric flag of `wdrq-host serve`, `query` and `bench` driven with extreme values
//! (NaN, infinities, 1e300, u64::MAX, negatives, zero): the binary answers with a clear error
//! or does the work, and never panics (iceoryx2 panics on oversized service limits, so the
//! limits are checked first).
//!
//! The runner and the checks are shared with `wdrq`'s test (tests/support/cli_extremes.rs).

mod common;
#[path = "../../tests/support/cli_extremes.rs"]
mod extremes;

use std::process::Command;
use std::time::Duration;

use common::{connect_when_ready, fixture, unique_service, ServerProcess, EXE};
use extremes::{check_outcome, run_each_capped, with_flag, EXTREMES};

/// Drives `flag` of `base` with every extreme value, the runs side by side; `fresh_service`
/// gives each run its own service name (the value after `--service`) so that no run meets
/// another's server.
fn drive(base: &[String], flag: &str, fresh_service: bool, tried: &mut usize) {
    let runs: Vec<Vec<String>> = EXTREMES
        .iter()
        .map(|value| {
            let mut args = with_flag(base, flag, value);
            if fresh_service {
                if let Some(i) = args.iter().position(|a| a == "--service") {
                    args[i + 1] = unique_service("extremes");
                }
            }
            args
        })
        .collect();
    let command = |args: &[String]| {
        let mut cmd = Command::new(EXE);
        cmd.args(args).env("WDRQ_LOG", "warn");
        cmd
    };
    for (args, code, err) in run_each_capped(&runs, command, Duration::from_secs(3)) {
        check_outcome(&args, code, &err);
        *tried += 1;
    }
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

#[test]
fn extreme_numbers_on_every_numeric_flag_never_panic() {
    let model = fixture("f32");
    let model = model.to_str().expect("utf-8 path");
    let mut tried = 0;
    let serve = strings(&["serve", "--model", model, "--service", "x"]);
    for flag in [
        "--spin-us",
        "--max-clients",
        "--max-active-requests",
        "--stats-interval",
        "--cpu",
    ] {
        drive(&serve, flag, true, &mut tried);
    }

    let service = unique_service("extremes-query");
    let _server = ServerProcess::start(std::path::Path::new(model), &service, &[]);
    drop(connect_when_ready(&service, Duration::from_secs(60)));
    let query = strings(&[
        "query",
        "--service",
        &service,
        "--state=-8,-8,6,5,-3.5,0,3.5,0",
    ]);
    for flag in ["--timeout-ms", "--repeat"] {
        drive(&query, flag, false, &mut tried);
    }

    let bench = strings(&[
        "bench",
        "--model",
        model,
        "--service",
        "x",
        "--modes",
        "event",
        "--iterations",
        "10",
        "--warmup",
        "0",
    ]);
    for flag in ["--iterations", "--warmup", "--pace-us"] {
        drive(&bench, flag, true, &mut tried);
    }
    assert_eq!(tried, 8 * 10);
}

#[test]
fn out_of_range_intervals_and_unknown_log_levels_are_refused_not_clamped_or_ignored() {
    let model = fixture("f32");
    let model = model.to_str().expect("utf-8 path");
    let serve = |extra: &[&str]| {
        let mut args = strings(&["serve", "--model", model, "--service"]);
        args.push(unique_service("refused"));
        args.extend(strings(extra));
        args
    };
    let mut runs = vec![
        serve(&["--stats-interval=1e300"]),
        serve(&["--stats-interval=86401"]),
        serve(&["--stats-interval=0.01"]),
        serve(&["--log-level", "bogus"]),
    ];
    // The last run is valid on the command line but names an unknown level in WDRQ_LOG.
    runs.push(serve(&[]));
    let env_case = runs.len() - 1;
    let command = |args: &[String]| {
        let mut cmd = Command::new(EXE);
        cmd.args(args);
        if args == runs[env_case].as_slice() {
            cmd.env("WDRQ_LOG", "loud");
        }
        cmd
    };
    // A server that accepted the value would serve until stopped: the bound ends it, and the
    // assertion below then fails instead of the test hanging.
    for (args, code, err) in run_each_capped(&runs, command, Duration::from_secs(60)) {
        assert!(
            code.is_some_and(|c| c != 0),
            "{args:?} was not refused: {err}"
        );
        if args.iter().any(|a| a.starts_with("--stats-interval")) {
            assert!(
                err.contains("--stats-interval") && err.contains("between 0.1 and 86400"),
                "{args:?}: {err}"
            );
        } else if *args == runs[env_case] {
            assert!(
                err.contains("WDRQ_LOG=\"loud\"")
                    && err.contains("error, warn, info, debug or trace"),
                "{args:?}: {err}"
            );
        } else {
            assert!(
                err.contains("--log-level")
                    && err.contains("bogus")
                    && err.contains("error, warn, info, debug or trace"),
                "{args:?}: {err}"
            );
        }
    }
}
