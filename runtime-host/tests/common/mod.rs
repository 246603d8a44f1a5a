//! Helpers shared by the `host_*` integration tests: unique service names, a `wdrq-host serve`
//! child process with its log captured, and policy-core's direct inference as the reference.
#![allow(dead_code)] // each test file uses a different subset

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use policy_core::actions::{policy_action, ACTION_VECTORS};
use policy_core::fixed::{to_q16, FixedMlp, Int16, Int8};
use policy_core::mlp::F32Mlp;
use policy_core::model::{ModelView, Quantization};
use runtime_host::client::{ClientConfig, PolicyClient};
use runtime_host::wire::ActionResponse;

/// The `wdrq-host` binary cargo built for this test run.
pub const EXE: &str = env!("CARGO_BIN_EXE_wdrq-host");

/// Path of a model fixture (`f32`, `i8` or `i16`).
pub fn fixture(quant: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(format!("placeholder-{quant}.wdrq"))
}

/// A service name no other test (or parallel test run) uses: the process id tells runs apart,
/// the counter calls within one run (the clock alone may repeat for calls made back to back).
pub fn unique_service(test: &str) -> String {
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("wdrq-test/{test}/{}-{call}-{nanos}", std::process::id())
}

/// A fresh scratch directory.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(unique_service(test).replace('/', "_"));
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A running `wdrq-host serve`; killed with SIGKILL on drop if still alive.
pub struct ServerProcess {
    pub child: Child,
    pub log: PathBuf,
    pub service: String,
}

impl ServerProcess {
    /// Starts `wdrq-host serve --model <model> --service <service> <extra...>`.
    pub fn start(model: &Path, service: &str, extra: &[&str]) -> Self {
        let log = std::env::temp_dir().join(format!("{}.log", service.replace('/', "_")));
        let file = std::fs::File::create(&log).expect("create server log");
        let child = Command::new(EXE)
            .arg("serve")
            .arg("--model")
            .arg(model)
            .args(["--service", service, "--stats-interval", "1"])
            .args(extra)
            .env("WDRQ_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(file))
            .spawn()
            .expect("spawn wdrq-host serve");
        Self {
            child,
            log,
            service: service.to_owned(),
        }
    }

    /// The server's log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until the log contains `needle`.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if self.log_text().contains(needle) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    /// Sends a signal by name (`HUP`, `TERM`, `KILL`).
    pub fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .arg(format!("-{name}"))
            .arg(self.child.id().to_string())
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{name} failed");
    }

    /// Whether the process is still running.
    pub fn is_alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // Keep the log of a failing test for inspection.
        if !std::thread::panicking() {
            let _ = std::fs::remove_file(&self.log);
        }
    }
}

/// Client timing for debug-build servers on a busy 2-core machine.
pub fn test_client_config() -> ClientConfig {
    ClientConfig {
        timeout: Duration::from_secs(2),
        ..ClientConfig::default()
    }
}

/// Connects once the server answers, or panics after `timeout`.
pub fn connect_when_ready(service: &str, timeout: Duration) -> PolicyClient {
    connect_when_ready_with(service, timeout, test_client_config())
}

/// [`connect_when_ready`] with explicit client timing.
pub fn connect_when_ready_with(
    service: &str,
    timeout: Duration,
    config: ClientConfig,
) -> PolicyClient {
    static LOGGING: std::sync::Once = std::sync::Once::new();
    LOGGING.call_once(|| {
        runtime_host::logging::init(tracing::Level::WARN).expect("WDRQ_LOG names a level")
    });
    let deadline = Instant::now() + timeout;
    let state = [0.0, 8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
    loop {
        if let Ok(mut c) = PolicyClient::connect_with(service, config) {
            if c.act(state).is_ok() {
                return c;
            }
        }
        assert!(
            Instant::now() < deadline,
            "server on {service} never became ready"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Deterministic xorshift states with every coordinate in `[-12, 12]`.
pub fn random_states(n: usize, seed: u64) -> Vec<[f32; 8]> {
    let mut rng = seed | 1;
    let mut unit = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| std::array::from_fn(|_| unit() * 24.0 - 12.0))
        .collect()
}

/// What policy-core computes for `state`, straight from the model bytes: `(action, vector,
/// q)`. Integer models report `q_int * scales.output`.
pub struct Reference<'a> {
    model_id: u32,
    scale: f32,
    net: Net<'a>,
}

enum Net<'a> {
    F32(F32Mlp<'a, 8, 150, 150, 9>),
    I16(FixedMlp<'a, Int16, 8, 150, 150, 9>),
    I8(FixedMlp<'a, Int8, 8, 150, 150, 9>),
}

impl<'a> Reference<'a> {
    /// Parses the model and builds its network once.
    pub fn new(bytes: &'a [u8]) -> Self {
        let view = ModelView::from_bytes(bytes).expect("valid model");
        let header = view.header();
        let net = match header.quant {
            Quantization::F32 => Net::F32(view.f32_mlp().expect("f32 net")),
            Quantization::Int16 => Net::I16(view.fixed_mlp().expect("i16 net")),
            _ => Net::I8(view.fixed_mlp().expect("i8 net")),
        };
        Self {
            model_id: view.model_id(),
            scale: header.scales.output,
            net,
        }
    }

    /// The model id.
    pub fn model_id(&self) -> u32 {
        self.model_id
    }

    /// Direct inference for a non-terminal state.
    pub fn answer(&self, state: &[f32; 8]) -> (u32, [f32; 2], [f32; 9]) {
        let (q, action) = match &self.net {
            Net::F32(net) => {
                let q = net.q_values(state);
                (q, policy_action(&q, false))
            }
            Net::I16(net) => {
                let out = net.q_values(&state.map(to_q16));
                (
                    out.q.map(|v| v as f32 * self.scale),
                    policy_action(&out.q, false),
                )
            }
            Net::I8(net) => {
                let out = net.q_values(&state.map(to_q16));
                (
                    out.q.map(|v| v as f32 * self.scale),
                    policy_action(&out.q, false),
                )
            }
        };
        (action as u32, ACTION_VECTORS[action], q)
    }

    /// Asserts that a response is exactly the direct answer (bitwise Q-values).
    pub fn check(&self, state: &[f32; 8], r: &ActionResponse) {
        let (action, vector, q) = self.answer(state);
        assert_eq!(r.status, 0, "state {state:?}");
        assert_eq!(r.model_id, self.model_id());
        assert_eq!(r.action, action, "state {state:?}");
        assert_eq!(r.action_vector, vector);
        assert_eq!(
            r.q.map(f32::to_bits),
            q.map(f32::to_bits),
            "state {state:?}"
        );
    }
}
