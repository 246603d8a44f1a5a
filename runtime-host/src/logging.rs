//! Structured logging: a `tracing` subscriber on stderr, with iceoryx2's own log output routed
//! through it so that one stream carries everything.

use iceoryx2::prelude::{set_log_level, set_logger, LogLevel};
use tracing::Level;

/// Forwards iceoryx2 log records to `tracing` (target `iceoryx2`).
struct Bridge;

impl iceoryx2_log::Log for Bridge {
    fn log(&self, level: LogLevel, origin: core::fmt::Arguments, message: core::fmt::Arguments) {
        match level {
            LogLevel::Trace => tracing::trace!(target: "iceoryx2", %origin, "{message}"),
            LogLevel::Debug => tracing::debug!(target: "iceoryx2", %origin, "{message}"),
            LogLevel::Info => tracing::info!(target: "iceoryx2", %origin, "{message}"),
            LogLevel::Warn => tracing::warn!(target: "iceoryx2", %origin, "{message}"),
            LogLevel::Error | LogLevel::Fatal => {
                tracing::error!(target: "iceoryx2", %origin, "{message}")
            }
        }
    }
}

static BRIDGE: Bridge = Bridge;

/// Parses `error`, `warn`, `info`, `debug` or `trace` (case-insensitive).
pub fn parse_level(s: &str) -> Option<Level> {
    match s.to_ascii_lowercase().as_str() {
        "error" => Some(Level::ERROR),
        "warn" => Some(Level::WARN),
        "info" => Some(Level::INFO),
        "debug" => Some(Level::DEBUG),
        "trace" => Some(Level::TRACE),
        _ => None,
    }
}

/// Installs the subscriber at `level` (or the `WDRQ_LOG` environment variable when set) and
/// routes iceoryx2 warnings and errors into it. Calling it twice is harmless.
pub fn init(level: Level) {
    let level = std::env::var("WDRQ_LOG")
        .ok()
        .and_then(|v| parse_level(&v))
        .unwrap_or(level);
    use std::io::IsTerminal as _;
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_max_level(level)
        .with_target(true)
        .try_init();
    // iceoryx2 reports expected events as warnings (e.g. "no config file, using defaults") and
    // is very verbose below that: show its errors normally, its warnings at debug level and its
    // own debug output only at trace level.
    set_log_level(if level >= Level::TRACE {
        LogLevel::Debug
    } else if level >= Level::DEBUG {
        LogLevel::Warn
    } else {
        LogLevel::Error
    });
    let _ = set_logger(&BRIDGE);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse() {
        assert_eq!(parse_level("WARN"), Some(Level::WARN));
        assert_eq!(parse_level("loud"), None);
    }
}
