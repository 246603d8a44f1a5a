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

/// The accepted level names, for error messages.
pub const LEVEL_NAMES: &str = "error, warn, info, debug or trace";

/// The level the `WDRQ_LOG` value `env` asks for (`None` when unset), or an error naming the
/// variable and the accepted names: an unknown value is refused, never silently replaced.
pub fn env_level(env: Option<&str>) -> Result<Option<Level>, String> {
    match env {
        None => Ok(None),
        Some(v) => parse_level(v)
            .map(Some)
            .ok_or_else(|| format!("WDRQ_LOG={v:?} is no log level: expected {LEVEL_NAMES}")),
    }
}

/// Installs the subscriber at `level` (or the `WDRQ_LOG` environment variable when set) and
/// routes iceoryx2 warnings and errors into it. Calling it twice is harmless. An unknown
/// `WDRQ_LOG` value is an error and installs nothing.
pub fn init(level: Level) -> Result<(), String> {
    let env = std::env::var("WDRQ_LOG").ok();
    let level = env_level(env.as_deref())?.unwrap_or(level);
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse() {
        assert_eq!(parse_level("WARN"), Some(Level::WARN));
        assert_eq!(parse_level("loud"), None);
    }

    #[test]
    fn an_unknown_wdrq_log_is_refused_with_the_names() {
        assert_eq!(env_level(None), Ok(None));
        assert_eq!(env_level(Some("Debug")), Ok(Some(Level::DEBUG)));
        let err = env_level(Some("bogus")).unwrap_err();
        assert!(
            err.contains("WDRQ_LOG=\"bogus\"") && err.contains(LEVEL_NAMES),
            "{err}"
        );
    }
}
