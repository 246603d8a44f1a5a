//! Every numeric flag of `wdrq-host serve`, `query` and `bench` driven with extreme values
//! (NaN, infinities, 1e300, u64::MAX, negatives, zero): the binary answers with a clear error
//! or does the work, and never panics (iceoryx2 panics on oversized service limits, so the
//! limits are checked first).
//!
//! A valid value may start a server or a long query; such a run is stopped after a while and
//! only what it printed until then is checked (a panic prints at once), so the outcome does not
//! depend on the machine's speed.

mod common;

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{connect_when_ready, fixture, unique_service, ServerProcess, EXE};

const EXTREMES: [&str; 8] = [
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "18446744073709551615",
    "-1",
    "0",
];

/// Runs `args` for at most `limit`, then SIGTERMs it (so a server shuts down and removes its
/// services) and waits; returns (exit code if it ended by itself, stderr).
fn run_capped(args: &[String], limit: Duration) -> (Option<i32>, String) {
    let mut child = Command::new(EXE)
        .args(args)
        .env("WDRQ_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn wdrq-host");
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

/// Drives `flag` of `base` (a command line whose own value of `flag`, if any, is replaced);
/// `fresh_service` gives each run its own service name so that no run meets another's server.
fn drive(base: &[String], flag: &str, fresh_service: bool, tried: &mut usize) {
    for value in EXTREMES {
        let mut args: Vec<String> = Vec::new();
        let mut i = 0;
        while i < base.len() {
            if base[i] == flag {
                i += 2;
                continue;
            }
            args.push(base[i].clone());
            if fresh_service && base[i] == "--service" {
                args.push(unique_service("extremes"));
                i += 2;
                continue;
            }
            i += 1;
        }
        args.push(format!("{flag}={value}"));
        let (code, err) = run_capped(&args, Duration::from_secs(3));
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
