//! The server as a library: `server::run` on a thread, stopped through `Control`, and a second
//! server on the same service refused.

mod common;

use std::time::{Duration, Instant};

use common::{connect_when_ready, fixture, unique_service};
use runtime_host::control::Control;
use runtime_host::server::{self, ServerConfig, ServerError, WaitMode};

#[test]
fn run_serves_until_shutdown_and_reports_totals() {
    let service = unique_service("inprocess");
    let config = ServerConfig {
        service: service.clone(),
        wait: WaitMode::Event,
        ..ServerConfig::new(fixture("i8"))
    };
    let control = Control::new();
    let server = {
        let (config, control) = (config.clone(), control.clone());
        std::thread::spawn(move || server::run(&config, &control))
    };
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    for _ in 0..25 {
        client
            .act([1.0, 1.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0])
            .expect("answer");
    }
    // Only one server per service.
    match server::run(&config, &Control::new()) {
        Err(ServerError::Ipc { what, .. }) => assert!(what.contains("server port"), "{what}"),
        other => panic!("second server started: {other:?}"),
    }
    assert!(client.act([0.0; 8]).is_ok(), "first server disturbed");
    // A parked (event mode) server notices the shutdown request without another request
    // waking it. The bound only turns a hang into a failure; it is no latency claim.
    let t0 = Instant::now();
    control.request_shutdown();
    let report = server.join().expect("server thread").expect("clean exit");
    assert!(
        t0.elapsed() < Duration::from_secs(60),
        "shutdown took {:?}",
        t0.elapsed()
    );
    assert_eq!(report.requests, 1 + 25 + 1);
    assert_eq!(
        (report.rejected, report.send_failures, report.reloads),
        (0, 0, 0)
    );
    let e = client.act([0.0; 8]).expect_err("server is gone");
    assert!(e.is_server_unavailable(), "{e}");
}

#[test]
fn service_limits_beyond_what_iceoryx2_can_size_are_a_config_error() {
    let over = [
        (0, 4),
        (server::MAX_CLIENTS + 1, 4),
        (usize::MAX, 4),
        (16, 0),
        (16, server::MAX_ACTIVE_REQUESTS + 1),
        (16, usize::MAX),
    ];
    for (max_clients, max_active_requests) in over {
        let config = ServerConfig {
            service: unique_service("limits"),
            max_clients,
            max_active_requests,
            ..ServerConfig::new(fixture("f32"))
        };
        match server::run(&config, &Control::new()) {
            Err(ServerError::Config(msg)) => {
                assert!(msg.contains("max clients"), "{msg}")
            }
            other => panic!("({max_clients}, {max_active_requests}) gave {other:?}"),
        }
    }
}
