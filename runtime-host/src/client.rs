//! The client library that control processes link: "state in, action out" over iceoryx2 shared
//! memory, with a timeout, server-death detection and automatic reconnection.
//!
//! ```no_run
//! use runtime_host::client::PolicyClient;
//!
//! let mut client = PolicyClient::connect("wdrq/policy")?;
//! let action = client.act([-8.0, -8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0])?;
//! println!("move {:?}", action.vector);
//! # Ok::<(), runtime_host::client::ClientError>(())
//! ```

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RrPortFactory;

use crate::wire::{
    status, wake_service_name, ActionRequest, ActionResponse, Q_LEN, RESP_TERMINAL, STATE_LEN,
};

/// Timing of [`PolicyClient::act`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientConfig {
    /// Longest wait for one response.
    pub timeout: Duration,
    /// Busy-poll this long for the response before yielding the CPU.
    pub spin: Duration,
    /// Wait this long before suspecting the server is dead and cleaning up dead nodes (then
    /// again at this period).
    pub cleanup_after: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            timeout: Duration::from_millis(100),
            spin: Duration::from_micros(20),
            cleanup_after: Duration::from_millis(5),
        }
    }
}

/// A decoded successful answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// The request's sequence number.
    pub sequence: u64,
    /// Action index: 0..=7 moves (45° steps counter-clockwise from +x), 8 the null action.
    pub index: usize,
    /// Displacement of the action.
    pub vector: [f32; 2],
    /// Q-values of all nine actions.
    pub q: [f32; Q_LEN],
    /// Model id (payload CRC-32) of the model that answered.
    pub model_id: u32,
    /// Whether the state was treated as terminal.
    pub terminal: bool,
    /// Integer saturations during inference.
    pub clamps: u32,
}

impl Action {
    /// Decodes an OK response.
    fn from_response(r: &ActionResponse) -> Self {
        Self {
            sequence: r.sequence,
            index: r.action as usize,
            vector: r.action_vector,
            q: r.q,
            model_id: r.model_id,
            terminal: r.flags & RESP_TERMINAL != 0,
            clamps: r.clamps,
        }
    }
}

/// Why a query did not produce an action.
#[derive(Debug)]
#[non_exhaustive]
pub enum ClientError {
    /// The service name is not a valid iceoryx2 service name.
    InvalidServiceName(String),
    /// No server serves this service right now.
    NoServer,
    /// The server went away while the request was in flight.
    ServerGone,
    /// No response within the configured timeout.
    Timeout(Duration),
    /// The server answered with a non-OK status code.
    Rejected {
        /// The status code (see [`crate::wire::status`]).
        status: u32,
    },
    /// The response carries another sequence number than the request.
    SequenceMismatch {
        /// Sequence number sent.
        expected: u64,
        /// Sequence number received.
        found: u64,
    },
    /// An iceoryx2 operation failed.
    Ipc {
        /// What was being done.
        what: &'static str,
        /// The iceoryx2 error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl fmt::Display for ClientError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidServiceName(name) => write!(f, "invalid service name {name:?}"),
            Self::NoServer => write!(f, "no policy server is running on this service"),
            Self::ServerGone => write!(f, "the policy server went away during the request"),
            Self::Timeout(t) => write!(f, "no response within {t:?}"),
            Self::Rejected { status } => write!(
                f,
                "request rejected by the server: {} (status {status})",
                status::name(*status)
            ),
            Self::SequenceMismatch { expected, found } => {
                write!(f, "response for sequence {found}, expected {expected}")
            }
            Self::Ipc { what, source } => write!(f, "{what} failed: {source}"),
        }
    }
}

impl std::error::Error for ClientError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Ipc { source, .. } => Some(source.as_ref()),
            _ => None,
        }
    }
}

impl ClientError {
    /// Whether the error means "no server" (absent, dead, or unresponsive); a later call may
    /// succeed once a server is back.
    pub fn is_server_unavailable(&self) -> bool {
        matches!(self, Self::NoServer | Self::ServerGone | Self::Timeout(_))
    }
}

fn ipc<E: std::error::Error + Send + Sync + 'static>(
    what: &'static str,
) -> impl Fn(E) -> ClientError {
    move |e| ClientError::Ipc {
        what,
        source: Box::new(e),
    }
}

/// `t + d`, saturating at a far-away instant instead of panicking on overflow.
fn later(t: Instant, d: Duration) -> Instant {
    t.checked_add(d)
        .or_else(|| t.checked_add(Duration::from_secs(86_400 * 365)))
        .unwrap_or(t)
}

type RrFactory = RrPortFactory<ipc::Service, ActionRequest, (), ActionResponse, ()>;
type RrClient = Client<ipc::Service, ActionRequest, (), ActionResponse, ()>;

/// The open iceoryx2 ports; dropped and reopened when the server disappears.
struct Connection {
    // Field order is drop order: ports before their services.
    client: RrClient,
    notifier: Option<Notifier<ipc::Service>>,
    service: RrFactory,
}

/// A connection to one policy server. Not `Send`: create one per thread.
pub struct PolicyClient {
    conn: Option<Connection>,
    name: ServiceName,
    wake_name: Option<ServiceName>,
    config: ClientConfig,
    next_sequence: u64,
    node: Node<ipc::Service>,
}

impl fmt::Debug for PolicyClient {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PolicyClient")
            .field("service", &self.name.as_str())
            .field("connected", &self.conn.is_some())
            .field("config", &self.config)
            .finish()
    }
}

impl PolicyClient {
    /// Connects with the default [`ClientConfig`]; fails with [`ClientError::NoServer`] if the
    /// service does not exist.
    pub fn connect(service: &str) -> Result<Self, ClientError> {
        Self::connect_with(service, ClientConfig::default())
    }

    /// Connects with explicit timing.
    pub fn connect_with(service: &str, config: ClientConfig) -> Result<Self, ClientError> {
        let mut client = Self::new(service, config)?;
        client.ensure_connection()?;
        Ok(client)
    }

    /// A client that has not tried to connect yet; the first query connects.
    pub fn new(service: &str, config: ClientConfig) -> Result<Self, ClientError> {
        let name = ServiceName::new(service)
            .map_err(|_| ClientError::InvalidServiceName(service.to_owned()))?;
        let wake_name = ServiceName::new(&wake_service_name(service)).ok();
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc("creating the iceoryx2 node"))?;
        Ok(Self {
            conn: None,
            name,
            wake_name,
            config,
            next_sequence: 1,
            node,
        })
    }

    /// The timing in use.
    pub fn config(&self) -> ClientConfig {
        self.config
    }

    /// Whether the client currently holds open ports.
    pub fn is_connected(&self) -> bool {
        self.conn.is_some()
    }

    /// The action for `state` in a non-terminal state.
    pub fn act(&mut self, state: [f32; STATE_LEN]) -> Result<Action, ClientError> {
        self.act_with(state, 0)
    }

    /// The action for `state` with request flags (e.g. [`crate::wire::FLAG_AUTO_TERMINAL`]).
    pub fn act_with(&mut self, state: [f32; STATE_LEN], flags: u32) -> Result<Action, ClientError> {
        let sequence = self.next_sequence;
        self.next_sequence = self.next_sequence.wrapping_add(1);
        let mut req = ActionRequest::new(sequence, state);
        req.flags = flags;
        let r = self.request(&req)?;
        if r.status != status::OK {
            return Err(ClientError::Rejected { status: r.status });
        }
        Ok(Action::from_response(&r))
    }

    /// Sends a raw request and returns the raw response, whatever its status.
    pub fn request(&mut self, req: &ActionRequest) -> Result<ActionResponse, ClientError> {
        let result = self.round_trip(req);
        if matches!(result, Err(ClientError::NoServer | ClientError::ServerGone)) {
            // Reopen from scratch next time: the server may come back on a fresh service.
            self.conn = None;
        }
        result
    }

    fn round_trip(&mut self, req: &ActionRequest) -> Result<ActionResponse, ClientError> {
        self.ensure_connection()?;
        let Some(conn) = self.conn.as_ref() else {
            return Err(ClientError::NoServer);
        };
        if conn.service.dynamic_config().number_of_servers() == 0 {
            return Err(ClientError::NoServer);
        }
        let pending = conn
            .client
            .loan_uninit()
            .map_err(ipc("loaning a request"))?
            .write_payload(*req)
            .send()
            .map_err(ipc("sending the request"))?;
        if pending.number_of_server_connections() == 0 {
            return Err(ClientError::NoServer);
        }
        if let Some(n) = &conn.notifier {
            // Only a syscall when the server is parked; an atomic otherwise. Failure is harmless
            // for spinning servers and shows up as a timeout for parked ones.
            let _ = n.notify();
        }
        let start = Instant::now();
        let deadline = later(start, self.config.timeout);
        let mut next_cleanup = later(start, self.config.cleanup_after);
        let mut polls = 0u32;
        loop {
            if let Some(response) = pending.receive().map_err(ipc("receiving the response"))? {
                let r = *response.payload();
                if r.sequence != req.sequence {
                    return Err(ClientError::SequenceMismatch {
                        expected: req.sequence,
                        found: r.sequence,
                    });
                }
                return Ok(r);
            }
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(16) && !pending.is_connected() {
                // The server may have answered and released the request between the two calls.
                if let Some(response) = pending.receive().map_err(ipc("receiving the response"))? {
                    return Ok(*response.payload());
                }
                return Err(ClientError::ServerGone);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ClientError::Timeout(self.config.timeout));
            }
            if now >= next_cleanup {
                // A dead server keeps its connection until someone removes its node.
                next_cleanup = later(now, self.config.cleanup_after);
                self.node.try_cleanup_dead_nodes();
            }
            let waited = now - start;
            if waited < self.config.spin {
                std::hint::spin_loop();
            } else if waited < Duration::from_millis(1) {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
    }

    /// Opens the services and ports unless already open.
    fn ensure_connection(&mut self) -> Result<(), ClientError> {
        if self.conn.is_some() {
            return Ok(());
        }
        let service = match self.open_service() {
            Ok(s) => s,
            Err(_) => {
                // Maybe only stale files of a dead server are left: remove them and retry once.
                self.node.try_cleanup_dead_nodes();
                self.open_service()?
            }
        };
        let client = match service.client_builder().create() {
            Ok(c) => c,
            Err(_) => {
                // Dead clients may still hold the service's client slots.
                self.node.try_cleanup_dead_nodes();
                service
                    .client_builder()
                    .create()
                    .map_err(ipc("creating the client port"))?
            }
        };
        let notifier = self.open_notifier().or_else(|| {
            // Dead clients may still hold notifier slots of the wake service.
            self.node.try_cleanup_dead_nodes();
            self.open_notifier()
        });
        self.conn = Some(Connection {
            client,
            notifier,
            service,
        });
        Ok(())
    }

    /// A notifier on the wake service; `None` if the server has none (then only busy-polling
    /// servers answer promptly).
    fn open_notifier(&self) -> Option<Notifier<ipc::Service>> {
        let wake = self.wake_name.as_ref()?;
        let service = self.node.service_builder(wake).event().open().ok()?;
        service.notifier_builder().create().ok()
    }

    fn open_service(&self) -> Result<RrFactory, ClientError> {
        self.node
            .service_builder(&self.name)
            .request_response::<ActionRequest, ActionResponse>()
            .open()
            .map_err(|e| match e {
                iceoryx2::service::builder::request_response::RequestResponseOpenError::DoesNotExist => {
                    ClientError::NoServer
                }
                other => ClientError::Ipc {
                    what: "opening the service",
                    source: Box::new(other),
                },
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connecting_to_nothing_reports_no_server() {
        let name = format!("wdrq-unit/no-server/{}", std::process::id());
        assert!(matches!(
            PolicyClient::connect(&name),
            Err(ClientError::NoServer)
        ));
        let mut lazy = PolicyClient::new(&name, ClientConfig::default()).expect("node");
        assert!(!lazy.is_connected());
        let e = lazy.act([0.0; STATE_LEN]).expect_err("no server");
        assert!(e.is_server_unavailable() && !lazy.is_connected(), "{e}");
        assert!(matches!(
            PolicyClient::connect(""),
            Err(ClientError::InvalidServiceName(_))
        ));
        assert!(e.to_string().contains("no policy server"));
    }

    #[test]
    fn deadlines_never_overflow() {
        let now = Instant::now();
        assert!(later(now, Duration::MAX) > now);
        assert_eq!(later(now, Duration::ZERO), now);
    }
}
