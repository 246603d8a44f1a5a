//! Faults with real processes: a server killed with SIGKILL mid-stream, and clients killed
//! with SIGKILL while the server keeps serving the others.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    connect_when_ready, fixture, test_client_config, unique_service, Reference, ServerProcess, EXE,
};

const STATE: [f32; 8] = [-8.0, -8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];

#[test]
fn server_killed_mid_stream_client_errors_in_time_then_recovers() {
    let service = unique_service("kill-server");
    let model = fixture("f32");
    let bytes = std::fs::read(&model).expect("fixture");
    let reference = Reference::new(&bytes);
    let server = ServerProcess::start(&model, &service, &["--wait", "spin"]);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    let timeout = test_client_config().timeout;
    // Generous: the bounds below tell "errors after its timeout" from "hangs", and must hold on
    // a loaded machine where a thread can wait seconds for a core. They are no latency claim.
    let slack = Duration::from_secs(10);

    let killer = std::thread::spawn(move || {
        let mut server = server;
        std::thread::sleep(Duration::from_millis(300));
        server.child.kill().expect("SIGKILL the server");
        let killed_at = Instant::now();
        let _ = server.child.wait();
        killed_at
    });
    let mut answered = 0u64;
    let guard = Instant::now() + Duration::from_secs(60);
    let (err, failed_at, call_time) = loop {
        let t0 = Instant::now();
        match client.act(STATE) {
            Ok(_) => answered += 1,
            Err(e) => break (e, Instant::now(), t0.elapsed()),
        }
        assert!(
            Instant::now() < guard,
            "the client never noticed the dead server"
        );
    };
    let killed_at = killer.join().expect("killer thread");
    assert!(answered > 0, "no answers before the kill");
    assert!(err.is_server_unavailable(), "unexpected error {err}");
    assert!(
        call_time <= timeout + slack,
        "the failing call took {call_time:?}"
    );
    let noticed = failed_at.saturating_duration_since(killed_at);
    assert!(
        noticed <= timeout + slack,
        "noticed the kill after {noticed:?}"
    );
    // Further calls fail fast instead of hanging.
    for _ in 0..3 {
        let t0 = Instant::now();
        let e = client.act(STATE).expect_err("no server is running");
        assert!(e.is_server_unavailable(), "{e}");
        assert!(t0.elapsed() <= timeout + slack);
    }
    eprintln!("{answered} answers before the kill; error after {noticed:?}: {err}");

    // A new server on the same service: the same client object recovers by itself.
    let _server = ServerProcess::start(&model, &service, &[]);
    let deadline = Instant::now() + Duration::from_secs(60);
    let action = loop {
        match client.act(STATE) {
            Ok(a) => break a,
            Err(e) => assert!(Instant::now() < deadline, "never reconnected: {e}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (index, vector, q) = reference.answer(&STATE);
    assert_eq!(
        (action.index as u32, action.vector, action.q),
        (index, vector, q)
    );
    for _ in 0..100 {
        assert!(client.act(STATE).is_ok());
    }
}

/// Starts `wdrq-host query --repeat 0` and returns it once it printed its first answer.
fn streaming_client(service: &str) -> std::process::Child {
    let mut child = Command::new(EXE)
        .args([
            "query",
            "--service",
            service,
            "--repeat",
            "0",
            "--timeout-ms",
            "2000",
        ])
        .arg("--state=-8,-8,6,5,-3.5,0,3.5,0")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn wdrq-host query");
    let stdout = child.stdout.take().expect("stdout");
    let mut first = String::new();
    BufReader::new(stdout)
        .read_line(&mut first)
        .expect("read first answer");
    assert!(first.starts_with("action "), "unexpected output {first:?}");
    child
}

#[test]
fn clients_killed_mid_stream_do_not_disturb_the_server() {
    let service = unique_service("kill-client");
    let model = fixture("i16");
    // Few client slots: dead clients must be cleaned up for new ones to get in.
    let mut server = ServerProcess::start(&model, &service, &["--max-clients", "3"]);
    let mut survivor = connect_when_ready(&service, Duration::from_secs(60));
    let expected = survivor.act(STATE).expect("answer");
    for round in 0..5 {
        let mut victim = streaming_client(&service);
        std::thread::sleep(Duration::from_millis(100)); // let it stream for a while
        victim.kill().expect("SIGKILL the client");
        let _ = victim.wait();
        for _ in 0..20 {
            let a = survivor
                .act(STATE)
                .unwrap_or_else(|e| panic!("round {round}: {e}"));
            assert_eq!(a.q, expected.q);
        }
        assert!(server.is_alive(), "server died in round {round}");
    }
    // Five clients died holding slots of three. Two brand-new clients beside the survivor
    // fill all three slots, which is possible only if every dead client's slot was reclaimed.
    // Who reclaimed it is not asserted: iceoryx2's dead-node cleanup is machine-wide, and the
    // server, a connecting client or another test's process may each get there first.
    let mut late = connect_when_ready(&service, Duration::from_secs(30));
    let mut later = connect_when_ready(&service, Duration::from_secs(30));
    assert_eq!(late.act(STATE).expect("answer").q, expected.q);
    assert_eq!(later.act(STATE).expect("answer").q, expected.q);
    assert_eq!(survivor.act(STATE).expect("answer").q, expected.q);
    assert!(server.is_alive());
}

#[test]
fn a_new_server_replaces_a_killed_one_without_manual_cleanup() {
    let service = unique_service("replace-server");
    let model = fixture("f32");
    let mut first = ServerProcess::start(&model, &service, &["--wait", "event"]);
    drop(connect_when_ready(&service, Duration::from_secs(60)));
    first.child.kill().expect("SIGKILL the server");
    let _ = first.child.wait();
    // No client is left to clean up: the new server removes the dead one's resources itself
    // (otherwise `max_servers = 1` would refuse its server port).
    let mut second = ServerProcess::start(&model, &service, &["--wait", "event"]);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    // The property is that the second server serves; whether its own start-up cleanup or
    // another process removed the dead server's node first is a race, so it is not asserted.
    assert!(client.act(STATE).is_ok());
    assert!(second.is_alive());
}

#[test]
fn a_stats_interval_that_is_no_duration_is_refused_not_a_panic() {
    let model = fixture("f32");
    for bad in ["nan", "inf", "-1", "0"] {
        let out = Command::new(EXE)
            .args(["serve", "--model"])
            .arg(&model)
            .args(["--service", &unique_service("stats-interval")])
            .arg(format!("--stats-interval={bad}"))
            .output()
            .expect("run wdrq-host");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{bad}");
        assert!(
            err.contains("--stats-interval") && !err.contains("panicked"),
            "{bad}: {err}"
        );
    }
}
