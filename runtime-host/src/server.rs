//! The policy server: an iceoryx2 request-response server answering [`ActionRequest`]s with
//! policy-core inference, with selectable idle strategies, hot reload and periodic statistics.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::server::Server as IoxServer;
use iceoryx2::prelude::*;

use crate::control::{helper_loop, pin_to_cpu, Control, HelperConfig, ReloadRx};
use crate::engine::{load_file, Engine, LoadError, QuantChoice};
use crate::stats::Histogram;
use crate::wire::{status, wake_service_name, ActionRequest, ActionResponse, DEFAULT_SERVICE};

/// How the serving loop waits for the next request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum WaitMode {
    /// Busy-poll forever: lowest latency, one core at 100 %.
    Spin,
    /// Poll, yielding the CPU between polls: still 100 % of a core when idle, but polite.
    Yield,
    /// Busy-poll for the spin window after the last request, then block on the wake event.
    #[default]
    Hybrid,
    /// Always block on the wake event: no CPU at all while idle.
    Event,
}

impl WaitMode {
    /// Every mode, in the order the benchmark reports them.
    pub const ALL: [WaitMode; 4] = [Self::Spin, Self::Yield, Self::Hybrid, Self::Event];
}

impl std::str::FromStr for WaitMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "spin" => Ok(Self::Spin),
            "yield" => Ok(Self::Yield),
            "hybrid" => Ok(Self::Hybrid),
            "event" => Ok(Self::Event),
            other => Err(format!(
                "unknown wait mode {other:?} (use spin, yield, hybrid or event)"
            )),
        }
    }
}

impl fmt::Display for WaitMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Spin => "spin",
            Self::Yield => "yield",
            Self::Hybrid => "hybrid",
            Self::Event => "event",
        })
    }
}

/// Everything `wdrq-host serve` can be told.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Model file to serve (and to re-read on reload).
    pub model: PathBuf,
    /// Request-response service name.
    pub service: String,
    /// Kernel selection.
    pub quant: QuantChoice,
    /// Idle strategy.
    pub wait: WaitMode,
    /// Busy-poll window of [`WaitMode::Hybrid`].
    pub spin_window: Duration,
    /// Most clients connected at once.
    pub max_clients: usize,
    /// Most requests in flight per client.
    pub max_active_requests: usize,
    /// Reload when the model file changes on disk (checked every 250 ms).
    pub watch: bool,
    /// Period of the statistics log line.
    pub stats_interval: Duration,
    /// Period of the dead-node cleanup.
    pub cleanup_interval: Duration,
    /// Pin the serving thread (and the control thread) to this CPU.
    pub cpu: Option<usize>,
}

impl ServerConfig {
    /// Defaults for everything but the model path.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        Self {
            model: model.into(),
            service: DEFAULT_SERVICE.to_owned(),
            quant: QuantChoice::File,
            wait: WaitMode::default(),
            spin_window: Duration::from_micros(50),
            max_clients: 16,
            max_active_requests: 4,
            watch: false,
            stats_interval: Duration::from_secs(10),
            cleanup_interval: Duration::from_secs(2),
            cpu: None,
        }
    }
}

/// Most clients a server accepts: iceoryx2 sizes its shared memory by this (1,024 clients with
/// 1,024 requests each take about 160 MB) and panics on overflowing products far above it.
pub const MAX_CLIENTS: usize = 1024;
/// Most requests in flight per client; see [`MAX_CLIENTS`].
pub const MAX_ACTIVE_REQUESTS: usize = 1024;

/// Why the server could not start or had to stop.
#[derive(Debug)]
#[non_exhaustive]
pub enum ServerError {
    /// The initial model could not be loaded.
    Load(LoadError),
    /// A setting is invalid (e.g. the service name).
    Config(String),
    /// An iceoryx2 resource could not be created.
    Ipc {
        /// What was being set up.
        what: &'static str,
        /// The iceoryx2 error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The control thread could not be started.
    Thread(std::io::Error),
}

impl fmt::Display for ServerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Load(e) => write!(f, "{e}"),
            Self::Config(msg) => write!(f, "invalid configuration: {msg}"),
            Self::Ipc { what, source } => write!(f, "cannot create {what}: {source}"),
            Self::Thread(e) => write!(f, "cannot start the control thread: {e}"),
        }
    }
}

impl std::error::Error for ServerError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Load(e) => Some(e),
            Self::Ipc { source, .. } => Some(source.as_ref()),
            Self::Thread(e) => Some(e),
            Self::Config(_) => None,
        }
    }
}

fn ipc<E: std::error::Error + Send + Sync + 'static>(
    what: &'static str,
) -> impl Fn(E) -> ServerError {
    move |e| ServerError::Ipc {
        what,
        source: Box::new(e),
    }
}

/// Totals over a server's lifetime, returned when it shuts down.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunReport {
    /// Requests answered.
    pub requests: u64,
    /// Requests answered with a non-OK status.
    pub rejected: u64,
    /// Responses that could not be delivered (e.g. the client died).
    pub send_failures: u64,
    /// Models swapped in by hot reload.
    pub reloads: u64,
}

type RrServer = IoxServer<ipc::Service, ActionRequest, (), ActionResponse, ()>;

/// The iceoryx2 ports of a running server.
struct Ports<'w> {
    server: RrServer,
    listener: &'w Listener<ipc::Service>,
    waitset: &'w WaitSet<ipc::Service>,
}

enum Exit {
    Shutdown,
    Reload(Vec<u8>),
}

/// Serves until `control` requests shutdown. Loads the model, cleans up dead nodes, opens (or
/// creates) the services, then answers requests.
pub fn run(config: &ServerConfig, control: &Control) -> Result<RunReport, ServerError> {
    if !(1..=MAX_CLIENTS).contains(&config.max_clients)
        || !(1..=MAX_ACTIVE_REQUESTS).contains(&config.max_active_requests)
    {
        return Err(ServerError::Config(format!(
            "max clients must be 1..={MAX_CLIENTS} and max active requests 1..={MAX_ACTIVE_REQUESTS}, \
             got {} and {}",
            config.max_clients, config.max_active_requests
        )));
    }
    if let Some(cpu) = config.cpu {
        pin_to_cpu(cpu).map_err(ServerError::Config)?;
    }
    let current = load_file(&config.model, config.quant).map_err(ServerError::Load)?;
    let name = ServiceName::new(&config.service)
        .map_err(|e| ServerError::Config(format!("service name {:?}: {e}", config.service)))?;
    let wake_name = ServiceName::new(&wake_service_name(&config.service))
        .map_err(|e| ServerError::Config(format!("service name {:?}: {e}", config.service)))?;

    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(ipc("node"))?;
    let cleaned = node.try_cleanup_dead_nodes();
    tracing::info!(
        cleaned = cleaned.cleanups,
        failed = cleaned.failed_cleanups,
        "cleaned up dead iceoryx2 nodes"
    );
    let max_nodes = config.max_clients.saturating_add(8);
    // The wake service exists before the request-response service, so every client that can
    // open the latter also finds the former.
    let wake = node
        .service_builder(&wake_name)
        .event()
        .max_notifiers(config.max_clients.saturating_add(4))
        .max_listeners(2)
        .max_nodes(max_nodes)
        .open_or_create()
        .map_err(ipc("wake event service"))?;
    let service = node
        .service_builder(&name)
        .request_response::<ActionRequest, ActionResponse>()
        .max_clients(config.max_clients)
        .max_active_requests_per_client(config.max_active_requests)
        .max_servers(1)
        .max_nodes(max_nodes)
        .open_or_create()
        .map_err(ipc("request-response service"))?;
    let server = service.server_builder().create().map_err(ipc(
        "server port (is another server running on this service?)",
    ))?;
    let listener = wake
        .listener_builder()
        .create()
        .map_err(ipc("wake listener"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(ipc("waitset"))?;
    let _guard = waitset
        .attach_notification(&listener)
        .map_err(ipc("waitset attachment"))?;

    let (tx, rx) = std::sync::mpsc::channel();
    let helper = HelperConfig {
        model: config.model.clone(),
        quant: config.quant,
        watch: config.watch,
        wake_service: wake_name,
        cleanup_every: config.cleanup_interval,
    };
    let helper_control = control.clone();
    let helper = std::thread::Builder::new()
        .name("wdrq-control".into())
        .spawn(move || helper_loop(helper, helper_control, tx))
        .map_err(ServerError::Thread)?;

    let ports = Ports {
        server,
        listener: &listener,
        waitset: &waitset,
    };
    tracing::info!(
        service = %config.service,
        wait = %config.wait,
        max_clients = config.max_clients,
        max_active_requests = config.max_active_requests,
        watch = config.watch,
        cpu = ?config.cpu,
        "server ready"
    );
    let mut state = LoopState::new(config);
    let served = state.run_models(current, config, &ports, control, &rx);
    control.request_shutdown();
    state.log_stats(true);
    if helper.join().is_err() {
        tracing::warn!("control thread panicked");
    }
    tracing::info!(requests = state.report.requests, "server shut down");
    served.map(|()| state.report)
}

/// Mutable state of the serving loop that survives model swaps.
struct LoopState {
    wait: WaitMode,
    spin_window: Duration,
    stats_interval: Duration,
    hist: Histogram,
    interval_requests: u64,
    interval_start: Instant,
    report: RunReport,
    warned_receive: bool,
}

/// How often the loop looks at the reload channel and the statistics clock.
const HOUSEKEEPING: Duration = Duration::from_millis(5);
/// Longest a parked loop sleeps before looking at the clock again.
const PARK_LIMIT: Duration = Duration::from_millis(200);

impl LoopState {
    /// Serves `current` and every model swapped in later, until shutdown.
    fn run_models(
        &mut self,
        mut current: Vec<u8>,
        config: &ServerConfig,
        ports: &Ports<'_>,
        control: &Control,
        rx: &ReloadRx,
    ) -> Result<(), ServerError> {
        loop {
            // `current` was validated when it was loaded, so this only fails on a logic error.
            let engine = Engine::new(&current).map_err(ServerError::Load)?;
            tracing::info!(
                model_id = format_args!("{:#010x}", engine.model_id()),
                quant = engine.quant_name(),
                path = %config.model.display(),
                "serving model"
            );
            let bytes = match self.serve(&engine, ports, control, rx) {
                Exit::Shutdown => return Ok(()),
                Exit::Reload(bytes) => bytes,
            };
            match Engine::new(&bytes).map(|new| new.model_id()) {
                Ok(id) if id == engine.model_id() => {
                    tracing::info!("reload: the file holds the model already serving");
                }
                Ok(_) => {
                    self.report.reloads += 1;
                    drop(engine);
                    current = bytes;
                }
                Err(e) => tracing::error!(
                    error = %e,
                    "reload rejected; the current model keeps serving"
                ),
            }
        }
    }

    fn new(config: &ServerConfig) -> Self {
        Self {
            wait: config.wait,
            spin_window: config.spin_window,
            stats_interval: config
                .stats_interval
                .clamp(Duration::from_millis(100), Duration::from_secs(86_400)),
            hist: Histogram::new(),
            interval_requests: 0,
            interval_start: Instant::now(),
            report: RunReport::default(),
            warned_receive: false,
        }
    }

    fn serve(
        &mut self,
        engine: &Engine<'_>,
        ports: &Ports<'_>,
        control: &Control,
        rx: &ReloadRx,
    ) -> Exit {
        let mut last_active = Instant::now();
        let mut next_housekeeping = last_active + HOUSEKEEPING;
        loop {
            let served = self.drain(engine, &ports.server);
            if control.shutdown_requested() {
                return Exit::Shutdown;
            }
            let now = Instant::now();
            if served {
                last_active = now;
            }
            if now >= next_housekeeping {
                next_housekeeping = now + HOUSEKEEPING;
                if let Ok(bytes) = rx.try_recv() {
                    return Exit::Reload(bytes);
                }
                if now.duration_since(self.interval_start) >= self.stats_interval {
                    self.log_stats(false);
                }
            }
            if served {
                continue;
            }
            match self.wait {
                WaitMode::Spin => std::hint::spin_loop(),
                WaitMode::Yield => std::thread::yield_now(),
                WaitMode::Hybrid if now.duration_since(last_active) < self.spin_window => {
                    std::hint::spin_loop()
                }
                _ => {
                    let due =
                        (self.interval_start + self.stats_interval).saturating_duration_since(now);
                    park(ports, control, due.clamp(HOUSEKEEPING, PARK_LIMIT));
                    next_housekeeping = Instant::now();
                }
            }
        }
    }

    /// Answers every queued request; returns whether there was any.
    fn drain(&mut self, engine: &Engine<'_>, server: &RrServer) -> bool {
        let mut served = false;
        loop {
            let active = match server.receive() {
                Ok(Some(active)) => active,
                Ok(None) => return served,
                Err(e) => {
                    if !self.warned_receive {
                        self.warned_receive = true;
                        tracing::warn!(error = %e, "receiving a request failed");
                    }
                    return served;
                }
            };
            let t0 = Instant::now();
            let response = engine.evaluate(active.payload());
            let delivered = match active.loan_uninit() {
                Ok(slot) => slot.write_payload(response).send().is_ok(),
                Err(_) => false,
            };
            drop(active);
            self.hist.record(t0.elapsed().as_nanos() as u64);
            self.interval_requests += 1;
            self.report.requests += 1;
            if response.status != status::OK {
                self.report.rejected += 1;
                tracing::debug!(
                    sequence = response.sequence,
                    status = status::name(response.status),
                    "request rejected"
                );
            }
            if !delivered {
                self.report.send_failures += 1;
                tracing::debug!(sequence = response.sequence, "response not delivered");
            }
            served = true;
        }
    }

    /// Emits the statistics line for the interval that just ended and starts a new one.
    fn log_stats(&mut self, final_line: bool) {
        let secs = self.interval_start.elapsed().as_secs_f64().max(1e-9);
        if self.interval_requests > 0 || final_line {
            tracing::info!(
                requests = self.report.requests,
                interval_requests = self.interval_requests,
                rate_per_s = format_args!("{:.0}", self.interval_requests as f64 / secs),
                p50_us = format_args!("{:.2}", self.hist.quantile(0.50) as f64 / 1e3),
                p99_us = format_args!("{:.2}", self.hist.quantile(0.99) as f64 / 1e3),
                max_us = format_args!("{:.2}", self.hist.max() as f64 / 1e3),
                rejected = self.report.rejected,
                send_failures = self.report.send_failures,
                reloads = self.report.reloads,
                "stats"
            );
        }
        self.hist.clear();
        self.interval_requests = 0;
        self.interval_start = Instant::now();
    }
}

/// Blocks on the wake event until a client (or the control thread) notifies, or `timeout`.
///
/// Pending notifications are consumed *before* the final look at the request queue: a request
/// sent after that look comes with a notification that arrives after the drain, so the wait
/// below returns at once and no wake-up is lost.
fn park(ports: &Ports<'_>, control: &Control, timeout: Duration) {
    let _ = ports.listener.try_wait(|_| {});
    if ports.server.has_requests().unwrap_or(true) || control.shutdown_requested() {
        return;
    }
    let _ = ports
        .waitset
        .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
}
