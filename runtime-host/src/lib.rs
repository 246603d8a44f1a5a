//! `runtime-host`: serves a learned wdrq policy over iceoryx2 shared memory to control
//! processes that ask "state in, action out" at kHz rates, and the client library they link.
//!
//! - [`wire`]: the request/response payloads and service names (the contract other languages
//!   implement; see the crate README for the byte layout);
//! - [`engine`]: model loading and request evaluation with policy-core;
//! - [`server`]: the serving loop (wait modes, hot reload, statistics);
//! - [`control`]: shutdown/reload flags, signals, watched path, dead-node cleanup;
//! - [`client`]: [`client::PolicyClient`] for control processes;
//! - [`bench`](mod@bench): the latency benchmark against a Unix-domain-socket baseline;
//! - [`stats`]: latency histograms; [`logging`]: tracing setup.
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod bench;
pub mod client;
pub mod control;
pub mod engine;
pub mod logging;
pub mod server;
pub mod stats;
pub mod wire;
