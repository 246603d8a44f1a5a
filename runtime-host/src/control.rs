//! Out-of-band control of a running server: shutdown and reload requests (from signals or from
//! code), the watched model path, and the periodic cleanup of dead iceoryx2 nodes.
//!
//! All of this runs on a helper thread so the serving loop only ever reads two atomics and polls
//! a channel. The helper wakes a parked serving loop through the server's own wake event.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use iceoryx2::prelude::*;

use crate::engine::{load_file, QuantChoice};

/// Shared flags that stop or reload a server; clones refer to the same flags.
#[derive(Debug, Clone, Default)]
pub struct Control {
    shutdown: Arc<AtomicBool>,
    reload: Arc<AtomicBool>,
}

impl Control {
    /// Flags with nothing requested and no signal handlers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Routes SIGINT and SIGTERM to [`Control::request_shutdown`] (a second one exits with
    /// status 1) and SIGHUP to [`Control::request_reload`].
    pub fn install_signal_handlers(&self) -> std::io::Result<()> {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        for signal in [SIGINT, SIGTERM] {
            // A second SIGINT/SIGTERM while the first is still being handled exits at once.
            signal_hook::flag::register_conditional_shutdown(
                signal,
                1,
                Arc::clone(&self.shutdown),
            )?;
            signal_hook::flag::register(signal, Arc::clone(&self.shutdown))?;
        }
        signal_hook::flag::register(SIGHUP, Arc::clone(&self.reload))?;
        Ok(())
    }

    /// Asks the server to finish its current request and exit.
    pub fn request_shutdown(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
    }

    /// Asks the server to re-read its model file.
    pub fn request_reload(&self) {
        self.reload.store(true, Ordering::SeqCst);
    }

    /// Whether a shutdown was requested.
    pub fn shutdown_requested(&self) -> bool {
        self.shutdown.load(Ordering::Relaxed)
    }

    fn take_reload(&self) -> bool {
        self.reload.swap(false, Ordering::SeqCst)
    }
}

/// Restricts the calling thread (and threads it starts later) to one CPU, as busy-polling
/// deployments do to keep server and client on different cores.
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    use nix::sched::{sched_setaffinity, CpuSet};
    let mut set = CpuSet::new();
    set.set(cpu).map_err(|e| format!("CPU {cpu}: {e}"))?;
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| format!("CPU {cpu}: {e}"))
}

/// What the helper thread needs to know.
pub(crate) struct HelperConfig {
    pub model: PathBuf,
    pub quant: QuantChoice,
    pub watch: bool,
    pub wake_service: ServiceName,
    pub cleanup_every: Duration,
}

/// Identity of a file version as seen by `stat`.
fn file_stamp(path: &std::path::Path) -> Option<(SystemTime, u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len(), m.ino()))
}

/// Runs until shutdown: turns reload requests and file changes into validated model bytes on
/// `tx`, and cleans up dead nodes every `cleanup_every`.
pub(crate) fn helper_loop(config: HelperConfig, control: Control, tx: Sender<Vec<u8>>) {
    let node = match NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
    {
        Ok(n) => n,
        Err(e) => {
            tracing::error!(error = %e, "control thread cannot create an iceoryx2 node; reload and cleanup are off");
            return;
        }
    };
    let notifier = node
        .service_builder(&config.wake_service)
        .event()
        .open()
        .ok()
        .and_then(|s| s.notifier_builder().create().ok());
    let wake = || {
        if let Some(n) = &notifier {
            let _ = n.notify();
        }
    };
    let mut stamp = file_stamp(&config.model);
    let mut last_cleanup = Instant::now();
    let mut last_watch = Instant::now();
    while !control.shutdown_requested() {
        std::thread::sleep(Duration::from_millis(10));
        let mut reason = None;
        if control.take_reload() {
            reason = Some("SIGHUP");
        }
        if config.watch && last_watch.elapsed() >= Duration::from_millis(250) {
            last_watch = Instant::now();
            let now = file_stamp(&config.model);
            if now.is_some() && now != stamp {
                stamp = now;
                reason = Some("file changed");
            }
        }
        if let Some(reason) = reason {
            let path = config.model.display().to_string();
            match load_file(&config.model, config.quant) {
                Ok(bytes) => {
                    tracing::info!(%path, reason, "reload: new model validated");
                    if tx.send(bytes).is_err() {
                        break;
                    }
                    wake();
                }
                Err(e) => {
                    tracing::error!(%path, reason, error = %e, "reload rejected; the current model keeps serving")
                }
            }
        }
        if last_cleanup.elapsed() >= config.cleanup_every {
            last_cleanup = Instant::now();
            let state = node.try_cleanup_dead_nodes();
            if state.cleanups > 0 || state.failed_cleanups > 0 {
                tracing::info!(
                    cleaned = state.cleanups,
                    failed = state.failed_cleanups,
                    "removed dead iceoryx2 nodes"
                );
            }
        }
    }
    wake();
}

/// Receives validated model bytes from the helper thread.
pub(crate) type ReloadRx = Receiver<Vec<u8>>;
