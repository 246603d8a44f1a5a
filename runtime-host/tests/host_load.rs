//! Load: four clients (each on its own thread with its own iceoryx2 node) x 100,000 requests
//! against one `wdrq-host serve` process, checking every sequence number and every answer.
//!
//! About 30 s on a busy 2-core machine with the workspace's dev profile (opt-level 1, dependencies
//! at 3). `WDRQ_LOAD_REQUESTS` overrides the per-client count, e.g. for unoptimised builds.

mod common;

use std::collections::HashSet;
use std::time::{Duration, Instant};

use common::{
    connect_when_ready, connect_when_ready_with, fixture, random_states, test_client_config,
    unique_service, Reference, ServerProcess,
};
use runtime_host::client::ClientConfig;
use runtime_host::wire::ActionRequest;

const CLIENTS: usize = 4;

fn requests_per_client() -> u64 {
    std::env::var("WDRQ_LOAD_REQUESTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000)
}

#[test]
fn four_clients_no_lost_duplicated_or_mismatched_responses() {
    let n = requests_per_client();
    let service = unique_service("load");
    let model = fixture("i8");
    let bytes = std::fs::read(&model).expect("fixture");
    let mut server = ServerProcess::start(&model, &service, &["--max-clients", "8"]);
    drop(connect_when_ready(&service, Duration::from_secs(60)));
    // Expected answers for a pool of states, computed once with policy-core directly.
    let pool = random_states(512, 99);
    let reference = Reference::new(&bytes);
    let expected: Vec<_> = pool.iter().map(|s| reference.answer(s)).collect();
    let model_id = reference.model_id();
    let start = Instant::now();
    let workers: Vec<_> = (0..CLIENTS as u64)
        .map(|c| {
            let (service, pool, expected) = (service.clone(), pool.clone(), expected.clone());
            std::thread::spawn(move || {
                // Four clients and a server share two cores: yield instead of busy-polling.
                let config = ClientConfig {
                    spin: Duration::ZERO,
                    ..test_client_config()
                };
                let mut client = connect_when_ready_with(&service, Duration::from_secs(60), config);
                let mut seen = HashSet::with_capacity(n as usize);
                for i in 0..n {
                    // Disjoint sequence ranges per client make cross-talk detectable.
                    let sequence = (c << 48) | i;
                    let k = ((i * 7 + c * 131) % pool.len() as u64) as usize;
                    let r = client
                        .request(&ActionRequest::new(sequence, pool[k]))
                        .unwrap_or_else(|e| panic!("client {c} request {i}: {e}"));
                    assert_eq!(
                        r.sequence, sequence,
                        "client {c} got another request's answer"
                    );
                    assert!(seen.insert(r.sequence), "duplicate response {sequence}");
                    let (action, vector, q) = expected[k];
                    assert_eq!((r.status, r.model_id), (0, model_id));
                    assert_eq!((r.action, r.action_vector, r.q), (action, vector, q));
                }
                seen.len() as u64
            })
        })
        .collect();
    let answered: u64 = workers
        .into_iter()
        .map(|w| w.join().expect("client thread"))
        .sum();
    let elapsed = start.elapsed();
    assert_eq!(answered, n * CLIENTS as u64);
    eprintln!(
        "{CLIENTS} x {n} requests in {elapsed:.2?} ({:.0} req/s)",
        answered as f64 / elapsed.as_secs_f64()
    );
    assert!(server.is_alive());
    server.signal("TERM");
    let status = server.child.wait().expect("wait");
    assert!(status.success(), "server exit {status:?}");
    let log = server.log_text();
    let total = CLIENTS as u64 * n + CLIENTS as u64 + 1; // + readiness probes
    assert!(
        log.contains(&format!("server shut down requests={total}")),
        "request count missing from log:\n{log}"
    );
    assert!(log.contains("send_failures=0"), "{log}");
}
