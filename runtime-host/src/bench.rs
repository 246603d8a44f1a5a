//! `wdrq-host bench`: round-trip latency and throughput of every wait mode, beside a blocking
//! Unix-domain-socket round trip of the same 48/72-byte payloads measured in the same run.
//!
//! Each iceoryx2 mode runs against its own `wdrq-host serve` child process (this executable),
//! so the numbers include a real process boundary; so does the transport-only row (a
//! `wdrq-host echo-serve` child that answers without inference). The socket baseline's server
//! is a thread of the bench itself and runs the same [`Engine::evaluate`], so both sides do
//! identical work.

use std::fmt;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::client::{ClientConfig, ClientError, PolicyClient};
use crate::control::{pin_to_cpu, Control};
use crate::engine::{load_file, Engine, LoadError, QuantChoice};
use crate::server::WaitMode;
use crate::stats::exact_quantile;
use crate::wire::{
    status, ActionRequest, ActionResponse, REQUEST_BYTES, RESPONSE_BYTES, STATE_LEN,
};

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Service-name prefix; each mode serves on `<prefix>/<pid>-<mode>`.
    pub service: String,
    /// Model file served by every transport.
    pub model: PathBuf,
    /// Kernel selection.
    pub quant: QuantChoice,
    /// Measured round trips per transport.
    pub iterations: usize,
    /// Untimed round trips before each measurement.
    pub warmup: usize,
    /// Wait modes to measure.
    pub modes: Vec<WaitMode>,
    /// The `wdrq-host` executable started as server.
    pub exe: PathBuf,
    /// Pause between round trips (not timed); zero sends back to back. A pause longer than the
    /// hybrid spin window shows the wake-up latency of a parked server, as a 1 kHz loop sees it.
    pub pace: Duration,
    /// `(client CPU, server CPU)`: pin the bench to the first and every server to the second.
    pub pin: Option<(usize, usize)>,
}

/// Latency summary of one transport.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchResult {
    /// Transport label, e.g. `iceoryx2 spin`.
    pub label: String,
    /// Median round trip in ns.
    pub p50_ns: u64,
    /// 99th percentile in ns.
    pub p99_ns: u64,
    /// 99.9th percentile in ns.
    pub p999_ns: u64,
    /// Mean round trip in ns.
    pub mean_ns: f64,
    /// Round trips per second, back to back.
    pub per_second: f64,
}

impl BenchResult {
    fn from_samples(label: String, mut samples: Vec<u64>, elapsed: Duration) -> Self {
        samples.sort_unstable();
        let n = samples.len().max(1) as f64;
        Self {
            label,
            p50_ns: exact_quantile(&samples, 0.50),
            p99_ns: exact_quantile(&samples, 0.99),
            p999_ns: exact_quantile(&samples, 0.999),
            mean_ns: samples.iter().sum::<u64>() as f64 / n,
            per_second: n / elapsed.as_secs_f64().max(1e-9),
        }
    }
}

/// Why the benchmark could not run.
#[derive(Debug)]
#[non_exhaustive]
pub enum BenchError {
    /// The model could not be loaded.
    Load(LoadError),
    /// A server process or socket could not be set up.
    Io(std::io::Error),
    /// A query failed during measurement.
    Client(ClientError),
    /// The server child did not become ready in time.
    ServerNotReady(String),
}

impl fmt::Display for BenchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Load(e) => write!(f, "{e}"),
            Self::Io(e) => write!(f, "i/o: {e}"),
            Self::Client(e) => write!(f, "query failed: {e}"),
            Self::ServerNotReady(s) => write!(f, "server on {s} did not become ready"),
        }
    }
}

impl std::error::Error for BenchError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Load(e) => Some(e),
            Self::Io(e) => Some(e),
            Self::Client(e) => Some(e),
            Self::ServerNotReady(_) => None,
        }
    }
}

impl From<std::io::Error> for BenchError {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

impl From<ClientError> for BenchError {
    fn from(e: ClientError) -> Self {
        Self::Client(e)
    }
}

/// A fixed pool of valid states (robot anywhere on the paper map, paper goal and obstacles).
pub fn state_pool(n: usize, seed: u64) -> Vec<[f32; STATE_LEN]> {
    let mut rng = seed | 1;
    let mut unit = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| {
            [
                unit() * 20.0 - 10.0,
                unit() * 20.0 - 10.0,
                6.0,
                5.0,
                -3.5,
                0.0,
                3.5,
                0.0,
            ]
        })
        .collect()
}

/// A `wdrq-host serve` child that is stopped with SIGTERM (SIGKILL as a fallback) on drop.
struct ServerChild(Child);

impl Drop for ServerChild {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.0.id()) {
            let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `--cpu N` for a server child when pinning is on.
fn cpu_args(config: &BenchConfig) -> Vec<String> {
    config
        .pin
        .map(|(_, server)| vec!["--cpu".to_owned(), server.to_string()])
        .unwrap_or_default()
}

fn spawn_server(
    config: &BenchConfig,
    service: &str,
    mode: WaitMode,
) -> Result<ServerChild, BenchError> {
    let child = Command::new(&config.exe)
        .args(["serve", "--service", service, "--wait", &mode.to_string()])
        .args(cpu_args(config))
        .arg("--model")
        .arg(&config.model)
        .args(["--quant", &config.quant.to_string()])
        .env("WDRQ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()?;
    Ok(ServerChild(child))
}

fn connect_when_ready(service: &str) -> Result<PolicyClient, BenchError> {
    let config = ClientConfig {
        timeout: Duration::from_secs(1),
        ..ClientConfig::default()
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    let probe = state_pool(1, 7)[0];
    while Instant::now() < deadline {
        if let Ok(mut c) = PolicyClient::connect_with(service, config) {
            if c.act(probe).is_ok() {
                return Ok(c);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Err(BenchError::ServerNotReady(service.to_owned()))
}

/// How many round trips and how they are spaced.
#[derive(Clone, Copy)]
struct Plan {
    iterations: usize,
    warmup: usize,
    pace: Duration,
}

impl Plan {
    fn of(config: &BenchConfig) -> Self {
        Self {
            iterations: config.iterations,
            warmup: config.warmup,
            pace: config.pace,
        }
    }
}

fn measure(
    label: String,
    plan: Plan,
    states: &[[f32; STATE_LEN]],
    mut round_trip: impl FnMut(u64, &[f32; STATE_LEN]) -> Result<(), BenchError>,
) -> Result<BenchResult, BenchError> {
    let n = states.len().max(1);
    let state = |i: usize| states.get(i % n).copied().unwrap_or([0.0; STATE_LEN]);
    for i in 0..plan.warmup {
        round_trip(i as u64, &state(i))?;
    }
    let mut samples = Vec::with_capacity(plan.iterations);
    let mut busy = Duration::ZERO;
    for i in 0..plan.iterations {
        let s = state(i);
        let t0 = Instant::now();
        round_trip(i as u64, &s)?;
        let dt = t0.elapsed();
        busy += dt;
        samples.push(dt.as_nanos() as u64);
        if !plan.pace.is_zero() {
            std::thread::sleep(plan.pace);
        }
    }
    // Throughput counts only the time spent in round trips, so pacing does not dilute it.
    Ok(BenchResult::from_samples(label, samples, busy))
}

/// The transport baseline behind `wdrq-host echo-serve`: a busy-polling iceoryx2 server on
/// `service` that answers every request with status OK and no inference, until `control`
/// requests shutdown.
pub fn echo_server(service: &str, control: &Control) -> Result<(), BenchError> {
    let setup = |e: &dyn fmt::Display| BenchError::ServerNotReady(format!("{service}: {e}"));
    let name = ServiceName::new(service).map_err(|e| setup(&e))?;
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| setup(&e))?;
    let rr = node
        .service_builder(&name)
        .request_response::<ActionRequest, ActionResponse>()
        .open_or_create()
        .map_err(|e| setup(&e))?;
    let server = rr.server_builder().create().map_err(|e| setup(&e))?;
    while !control.shutdown_requested() {
        while let Ok(Some(active)) = server.receive() {
            let r = ActionResponse::rejected(active.payload().sequence, status::OK, 0);
            if let Ok(slot) = active.loan_uninit() {
                let _ = slot.write_payload(r).send();
            }
        }
        std::hint::spin_loop();
    }
    Ok(())
}

/// The iceoryx2 round trip alone, against an `echo-serve` child process.
fn iceoryx2_echo(
    config: &BenchConfig,
    states: &[[f32; STATE_LEN]],
) -> Result<BenchResult, BenchError> {
    let service = format!("{}/{}-echo", config.service, std::process::id());
    let child = Command::new(&config.exe)
        .args(["echo-serve", "--service", &service])
        .args(cpu_args(config))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()?;
    let _child = ServerChild(child);
    let mut client = connect_when_ready(&service)?;
    measure(
        "iceoryx2 echo, no inference".into(),
        Plan::of(config),
        states,
        |seq, state| {
            let req = ActionRequest::new(seq, *state);
            client.request(&req).map(|_| ()).map_err(BenchError::from)
        },
    )
}

fn uds_server(listener: UnixListener, model: Vec<u8>, cpu: Option<usize>) -> std::io::Result<()> {
    if let Some(cpu) = cpu {
        pin_to_cpu(cpu).map_err(std::io::Error::other)?;
    }
    let engine = Engine::new(&model).map_err(std::io::Error::other)?;
    let (mut stream, _) = listener.accept()?;
    let mut buf = [0u8; REQUEST_BYTES];
    loop {
        if stream.read_exact(&mut buf).is_err() {
            return Ok(()); // the bench closed the socket
        }
        let response = engine.evaluate(&ActionRequest::from_bytes(&buf));
        stream.write_all(&response.to_bytes())?;
    }
}

fn uds_baseline(
    config: &BenchConfig,
    model: Vec<u8>,
    states: &[[f32; STATE_LEN]],
) -> Result<BenchResult, BenchError> {
    let path = std::env::temp_dir().join(format!("wdrq-bench-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path)?;
    let cpu = config.pin.map(|(_, server)| server);
    let server = std::thread::spawn(move || uds_server(listener, model, cpu));
    let mut stream = UnixStream::connect(&path)?;
    let _ = std::fs::remove_file(&path);
    let mut out = [0u8; RESPONSE_BYTES];
    let result = measure(
        "unix socket (blocking)".into(),
        Plan::of(config),
        states,
        |seq, state| {
            stream.write_all(&ActionRequest::new(seq, *state).to_bytes())?;
            stream.read_exact(&mut out)?;
            let r = ActionResponse::from_bytes(&out);
            if r.sequence != seq {
                return Err(BenchError::Client(ClientError::SequenceMismatch {
                    expected: seq,
                    found: r.sequence,
                }));
            }
            Ok(())
        },
    );
    drop(stream);
    let _ = server.join();
    result
}

/// Runs every configured transport and returns their summaries (iceoryx2 modes, then the
/// Unix socket, then inference alone).
pub fn run(config: &BenchConfig) -> Result<Vec<BenchResult>, BenchError> {
    if let Some((client, _)) = config.pin {
        pin_to_cpu(client).map_err(|e| BenchError::Io(std::io::Error::other(e)))?;
    }
    let model = load_file(&config.model, config.quant).map_err(BenchError::Load)?;
    let states = state_pool(4096, 0x5eed);
    let mut results = Vec::new();
    for &mode in &config.modes {
        let service = format!("{}/{}-{mode}", config.service, std::process::id());
        let _child = spawn_server(config, &service, mode)?;
        let mut client = connect_when_ready(&service)?;
        let r = measure(
            format!("iceoryx2 {mode}"),
            Plan::of(config),
            &states,
            |_, state| client.act(*state).map(|_| ()).map_err(BenchError::from),
        )?;
        drop(client);
        results.push(r);
    }
    results.push(iceoryx2_echo(config, &states)?);
    results.push(uds_baseline(config, model.clone(), &states)?);
    let engine = Engine::new(&model).map_err(BenchError::Load)?;
    results.push(measure(
        "inference only (in process)".into(),
        Plan {
            pace: Duration::ZERO,
            ..Plan::of(config)
        },
        &states,
        |seq, state| {
            std::hint::black_box(
                engine.evaluate(&ActionRequest::new(seq, *std::hint::black_box(state))),
            );
            Ok(())
        },
    )?);
    Ok(results)
}

/// `nproc` and the CPU model, for the report header.
pub fn machine_summary() -> String {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpus} CPUs available, {model}")
}

/// The results as an aligned text table plus the spin-vs-socket speedup.
pub fn format_table(results: &[BenchResult], config: &BenchConfig) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut out = format!(
        "machine: {}\nmodel: {} (--quant {})\niterations per transport: {}, pause between round trips: {:?}, pinning (client, server): {:?}\n\n{:<30} {:>9} {:>9} {:>10} {:>9} {:>12}\n",
        machine_summary(),
        config.model.display(),
        config.quant,
        config.iterations,
        config.pace,
        config.pin,
        "transport",
        "p50 µs",
        "p99 µs",
        "p99.9 µs",
        "mean µs",
        "round trips/s"
    );
    for r in results {
        out.push_str(&format!(
            "{:<30} {:>9.2} {:>9.2} {:>10.2} {:>9.2} {:>12.0}\n",
            r.label,
            us(r.p50_ns),
            us(r.p99_ns),
            us(r.p999_ns),
            r.mean_ns / 1e3,
            r.per_second
        ));
    }
    let find = |prefix: &str| results.iter().find(|r| r.label.starts_with(prefix));
    if let (Some(spin), Some(uds)) = (find("iceoryx2 spin"), find("unix socket")) {
        out.push_str(&format!(
            "\nspin vs unix socket: p50 {:.2}x faster, p99 {:.2}x, throughput {:.2}x\n",
            uds.p50_ns as f64 / spin.p50_ns.max(1) as f64,
            uds.p99_ns as f64 / spin.p99_ns.max(1) as f64,
            spin.per_second / uds.per_second.max(1e-9)
        ));
    }
    out
}
