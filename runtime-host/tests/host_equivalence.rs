//! Every answer of a real `wdrq-host serve` process equals policy-core's direct inference, and
//! malformed requests get status codes instead of crashing the server.

mod common;

use std::time::Duration;

use common::{
    connect_when_ready, fixture, random_states, unique_service, Reference, ServerProcess,
};
use runtime_host::wire::{
    status, ActionRequest, FLAG_AUTO_TERMINAL, FLAG_TERMINAL, RESP_GOAL, RESP_TERMINAL,
};

const STATES: usize = 10_000;

fn check_model(quant: &str, extra: &[&str], seed: u64) {
    let service = unique_service(&format!("equivalence-{quant}"));
    let model = fixture(quant);
    let bytes = std::fs::read(&model).expect("fixture");
    let reference = Reference::new(&bytes);
    let mut server = ServerProcess::start(&model, &service, extra);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    for (i, state) in random_states(STATES, seed).iter().enumerate() {
        let req = ActionRequest::new(i as u64 + 1, *state);
        let r = client.request(&req).expect("answer");
        assert_eq!(r.sequence, req.sequence);
        reference.check(state, &r);
    }
    assert!(server.is_alive());
}

#[test]
fn f32_answers_equal_direct_inference() {
    check_model("f32", &["--wait", "hybrid"], 11);
}

#[test]
fn i16_answers_equal_direct_inference() {
    check_model("i16", &["--wait", "event"], 12);
}

#[test]
fn i8_answers_equal_direct_inference() {
    check_model("i8", &["--wait", "yield", "--quant", "i8"], 13);
}

#[test]
fn bad_requests_get_status_codes_and_the_server_survives() {
    let service = unique_service("bad-requests");
    let model = fixture("f32");
    let mut server = ServerProcess::start(&model, &service, &[]);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    let good = [0.0, 8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
    let mut cases = Vec::new();
    for (i, bad) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .into_iter()
        .enumerate()
    {
        let mut s = good;
        s[i * 3 % 8] = bad;
        cases.push((ActionRequest::new(0, s), status::NON_FINITE_STATE));
    }
    for bad in [1e6, -20.5, f32::MAX] {
        let mut s = good;
        s[5] = bad;
        cases.push((ActionRequest::new(0, s), status::STATE_OUT_OF_RANGE));
    }
    for flags in [1 << 2, 1 << 31, u32::MAX] {
        let mut req = ActionRequest::new(0, good);
        req.flags = flags;
        cases.push((req, status::BAD_FLAGS));
    }
    let mut req = ActionRequest::new(0, good);
    req.reserved = 7;
    cases.push((req, status::BAD_FLAGS));
    for (k, (mut req, want)) in cases.into_iter().enumerate() {
        req.sequence = 100 + k as u64;
        let r = client.request(&req).expect("answer");
        assert_eq!(
            (r.sequence, r.status, r.action),
            (req.sequence, want, 8),
            "{req:?}"
        );
        assert_eq!(r.q, [0.0; 9]);
    }
    // Terminal handling: asserted by the client, or classified by the server.
    let mut req = ActionRequest::new(1, good);
    req.flags = FLAG_TERMINAL;
    let r = client.request(&req).expect("answer");
    assert_eq!(
        (r.status, r.action, r.flags),
        (status::OK, 8, RESP_TERMINAL)
    );
    let in_goal = [6.5, 5.5, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
    req = ActionRequest::new(2, in_goal);
    req.flags = FLAG_AUTO_TERMINAL;
    let r = client.request(&req).expect("answer");
    assert_eq!((r.action, r.flags), (8, RESP_TERMINAL | RESP_GOAL));
    req.flags = 0;
    assert!(client.request(&req).expect("answer").action < 8);
    // Still serving normally afterwards.
    assert!(client.act(good).is_ok());
    assert!(server.is_alive());
}
