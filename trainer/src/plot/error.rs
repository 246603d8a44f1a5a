//! The one error type of the figure code.

use std::fmt;
use std::path::PathBuf;

/// Why a figure could not be made.
#[derive(Debug)]
#[non_exhaustive]
pub enum PlotError {
    /// A figure needs at least one model or run.
    NothingToPlot {
        /// Which figure.
        figure: &'static str,
    },
    /// An option is out of range.
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// The simulator refused the scene, start, dynamics or noise of the rollouts.
    Rollout {
        /// Label of the model whose rollouts failed.
        model: String,
        /// The simulator's message.
        message: String,
    },
    /// The embedded font could not be loaded (a build problem, never the user's input).
    Font,
    /// Drawing into a backend failed.
    Draw {
        /// The output file being drawn.
        file: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// Reading or writing a file failed.
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// An output cannot be written (the message names the path and why).
    Write {
        /// What went wrong, with the path.
        message: String,
    },
    /// A training-curve CSV file is malformed.
    Csv {
        /// The file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NothingToPlot { figure } => write!(f, "{figure}: nothing to plot"),
            Self::InvalidOption { name, reason } => write!(f, "{name}: {reason}"),
            Self::Rollout { model, message } => write!(f, "rollouts of {model:?}: {message}"),
            Self::Font => write!(f, "the embedded DejaVu Sans font could not be parsed"),
            Self::Draw { file, message } => {
                write!(f, "{}: drawing failed: {message}", file.display())
            }
            Self::Io { file, source } => write!(f, "{}: {source}", file.display()),
            Self::Write { message } => write!(f, "{message}"),
            Self::Csv {
                file,
                line,
                message,
            } => write!(f, "{}:{line}: {message}", file.display()),
        }
    }
}

impl std::error::Error for PlotError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}
