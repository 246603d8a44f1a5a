//! `wdrq-host`: serve a policy over iceoryx2, query it, or benchmark it.
#![forbid(unsafe_code)]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use runtime_host::bench::{self, BenchConfig};
use runtime_host::client::{ClientConfig, PolicyClient};
use runtime_host::control::Control;
use runtime_host::engine::QuantChoice;
use runtime_host::server::{self, ServerConfig, WaitMode};
use runtime_host::wire::{
    status, ActionRequest, DEFAULT_SERVICE, FLAG_AUTO_TERMINAL, FLAG_TERMINAL, STATE_LEN,
};

#[derive(Parser, Debug)]
#[command(
    name = "wdrq-host",
    version,
    about = "Serve a wdrq policy over iceoryx2 shared memory"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve a model until SIGINT/SIGTERM; SIGHUP reloads the model file.
    Serve {
        /// Model file (.wdrq).
        #[arg(long)]
        model: PathBuf,
        /// Request-response service name.
        #[arg(long, default_value = DEFAULT_SERVICE)]
        service: String,
        /// Weights: file (the file's own), or a format: f32, i16, i8, i8a16, i8o16, i8a16o16
        /// (the file's own, or quantized at load from an f32 file: byte for byte what
        /// `wdrq export --quant F` writes with its default calibration flags).
        #[arg(long, default_value = "file")]
        quant: QuantChoice,
        /// Idle strategy: spin, yield, hybrid (spin, then block) or event (always block).
        #[arg(long, default_value = "hybrid")]
        wait: WaitMode,
        /// Busy-poll window of the hybrid mode, in microseconds (at most 1e6).
        #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
        spin_us: u64,
        /// Most clients connected at once (1 to 1024).
        #[arg(long, default_value_t = 16, value_parser = ranged(1, server::MAX_CLIENTS))]
        max_clients: usize,
        /// Most requests in flight per client (1 to 1024).
        #[arg(long, default_value_t = 4, value_parser = ranged(1, server::MAX_ACTIVE_REQUESTS))]
        max_active_requests: usize,
        /// Also reload when the model file changes on disk.
        #[arg(long)]
        watch: bool,
        /// Seconds between statistics lines (0.1 to 86400, a day).
        #[arg(long, default_value_t = 10.0)]
        stats_interval: f64,
        /// Pin the server to this CPU (recommended with --wait spin).
        #[arg(long)]
        cpu: Option<usize>,
        /// Log level: error, warn, info, debug or trace (WDRQ_LOG overrides).
        #[arg(long, default_value = "info", value_parser = parse_log_level)]
        log_level: tracing::Level,
    },
    /// Ask a running server for the action of one state.
    Query {
        /// Request-response service name.
        #[arg(long, default_value = DEFAULT_SERVICE)]
        service: String,
        /// Eight comma-separated values: x,y,goal_x,goal_y,obs1_x,obs1_y,obs2_x,obs2_y.
        #[arg(long, allow_hyphen_values = true)]
        state: String,
        /// State that the robot is in a terminal state (the answer is the null action).
        #[arg(long)]
        terminal: bool,
        /// Let the server classify terminal states from the model's scene.
        #[arg(long)]
        auto_terminal: bool,
        /// Response timeout in milliseconds.
        #[arg(long, default_value_t = 1000)]
        timeout_ms: u64,
        /// Send the query this many times (0: until killed); prints the first answer and a
        /// summary.
        #[arg(long, default_value_t = 1)]
        repeat: u64,
    },
    /// Transport baseline for `bench`: answer requests without inference, busy-polling.
    #[command(hide = true)]
    EchoServe {
        /// Request-response service name.
        #[arg(long)]
        service: String,
        /// Pin to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
    },
    /// Measure round trips for every wait mode and a Unix-socket baseline.
    Bench {
        /// Service-name prefix for the benchmark servers.
        #[arg(long, default_value = "wdrq/bench")]
        service: String,
        /// Model file served by every transport.
        #[arg(long)]
        model: PathBuf,
        /// Kernel selection, as for `serve`.
        #[arg(long, default_value = "file")]
        quant: QuantChoice,
        /// Measured round trips per transport (1 to 1e7: every one is kept for the percentiles).
        #[arg(long, default_value_t = 100_000, value_parser = ranged(1, 10_000_000))]
        iterations: usize,
        /// Untimed round trips before each measurement (at most 1e9).
        #[arg(long, default_value_t = 10_000, value_parser = ranged(0, 1_000_000_000))]
        warmup: usize,
        /// Comma-separated wait modes to measure.
        #[arg(long, default_value = "spin,yield,hybrid,event", value_delimiter = ',')]
        modes: Vec<WaitMode>,
        /// Pin the bench to the first CPU and the servers to the second, e.g. `0,1`.
        #[arg(long, value_parser = parse_pin)]
        pin: Option<(usize, usize)>,
        /// Pause between round trips in microseconds (0: back to back; 1000 mimics a 1 kHz loop;
        /// at most 1e6).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
        pace_us: u64,
    },
}

/// A `usize` flag limited to `lo..=hi`, refused by clap with the range in the message.
/// The `--stats-interval`s accepted, in seconds: a tenth of a second to a day.
const STATS_INTERVAL_SECONDS: std::ops::RangeInclusive<f64> = 0.1..=86_400.0;

/// `--log-level`: one of the levels [`runtime_host::logging::parse_level`] knows, or an error
/// listing them.
fn parse_log_level(s: &str) -> Result<tracing::Level, String> {
    runtime_host::logging::parse_level(s).ok_or_else(|| {
        format!(
            "{s:?} is no log level: expected {}",
            runtime_host::logging::LEVEL_NAMES
        )
    })
}

fn ranged(lo: usize, hi: usize) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(lo as u64..=hi as u64)
}

fn parse_pin(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or("--pin needs CLIENT_CPU,SERVER_CPU")?;
    let cpu = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("--pin: {e}"));
    Ok((cpu(a)?, cpu(b)?))
}

fn parse_state(s: &str) -> Result<[f32; STATE_LEN], String> {
    let values: Result<Vec<f32>, _> = s.split(',').map(|v| v.trim().parse::<f32>()).collect();
    let values = values.map_err(|e| format!("--state: {e}"))?;
    values
        .try_into()
        .map_err(|v: Vec<f32>| format!("--state needs {STATE_LEN} values, got {}", v.len()))
}

/// Repeats a query that already succeeded once; returns failure on the first error.
fn repeat_query(client: &mut PolicyClient, mut req: ActionRequest, repeat: u64) -> ExitCode {
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    let mut sent = 1u64;
    while repeat == 0 || sent < repeat {
        req.sequence += 1;
        sent += 1;
        if let Err(e) = client.request(&req) {
            eprintln!("error after {sent} queries: {e}");
            return ExitCode::FAILURE;
        }
    }
    if repeat > 1 {
        println!("{sent} queries answered");
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve {
            model,
            service,
            quant,
            wait,
            spin_us,
            max_clients,
            max_active_requests,
            watch,
            stats_interval,
            cpu,
            log_level,
        } => {
            if !STATS_INTERVAL_SECONDS.contains(&stats_interval) {
                eprintln!(
                    "error: --stats-interval must be between {} and {} seconds (a day), got \
                     {stats_interval}",
                    STATS_INTERVAL_SECONDS.start(),
                    STATS_INTERVAL_SECONDS.end()
                );
                return ExitCode::FAILURE;
            }
            if let Err(e) = runtime_host::logging::init(log_level) {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            let control = Control::new();
            if let Err(e) = control.install_signal_handlers() {
                tracing::error!(error = %e, "cannot install signal handlers");
                return ExitCode::FAILURE;
            }
            let config = ServerConfig {
                service,
                quant,
                wait,
                spin_window: Duration::from_micros(spin_us),
                max_clients,
                max_active_requests,
                watch,
                stats_interval: Duration::from_secs_f64(stats_interval),
                cpu,
                ..ServerConfig::new(model)
            };
            match server::run(&config, &control) {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!(error = %e, "server failed");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Query {
            service,
            state,
            terminal,
            auto_terminal,
            timeout_ms,
            repeat,
        } => {
            if let Err(e) = runtime_host::logging::init(tracing::Level::WARN) {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            let state = match parse_state(&state) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let config = ClientConfig {
                timeout: Duration::from_millis(timeout_ms),
                ..ClientConfig::default()
            };
            let mut req = ActionRequest::new(1, state);
            req.flags = if terminal { FLAG_TERMINAL } else { 0 }
                | if auto_terminal { FLAG_AUTO_TERMINAL } else { 0 };
            let mut client = match PolicyClient::connect_with(&service, config) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let result = client.request(&req);
            match result {
                Ok(r) if r.status == status::OK => {
                    println!(
                        "action {} vector ({:.4}, {:.4}) model {:#010x} flags {:#x} q {:?}",
                        r.action, r.action_vector[0], r.action_vector[1], r.model_id, r.flags, r.q
                    );
                    repeat_query(&mut client, req, repeat)
                }
                Ok(r) => {
                    eprintln!("rejected: {} (status {})", status::name(r.status), r.status);
                    ExitCode::FAILURE
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::EchoServe { service, cpu } => {
            if let Err(e) = runtime_host::logging::init(tracing::Level::WARN) {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            let control = Control::new();
            let served = control
                .install_signal_handlers()
                .map_err(|e| e.to_string())
                .and_then(|()| cpu.map_or(Ok(()), runtime_host::control::pin_to_cpu))
                .and_then(|()| bench::echo_server(&service, &control).map_err(|e| e.to_string()));
            match served {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bench {
            service,
            model,
            quant,
            iterations,
            warmup,
            modes,
            pace_us,
            pin,
        } => {
            if let Err(e) = runtime_host::logging::init(tracing::Level::WARN) {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            let exe = match std::env::current_exe() {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: cannot locate wdrq-host: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let config = BenchConfig {
                service,
                model,
                quant,
                iterations,
                warmup,
                modes,
                exe,
                pace: Duration::from_micros(pace_us),
                pin,
            };
            match bench::run(&config) {
                Ok(results) => {
                    print!("{}", bench::format_table(&results, &config));
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
