//! Training progress on stderr: indicatif's bar on a terminal, and plain lines at a steady
//! interval when stderr is not one (nohup, Slurm, a pipe), where the bar draws nothing.
//!
//! A plain line, one at the start, one every [`INTERVAL_ENV`] seconds of wall clock (default
//! [`DEFAULT_INTERVAL`]) and one at the end, reads
//!
//! ```text
//! train start: step 0/3000 (0.0%), elapsed 0:00:00, - steps/s, eta -
//! train: step 1200/3000 (40.0%), elapsed 0:00:30, 40.0 steps/s, eta 0:00:45, goal 0.20 penalty 0.000
//! train done: step 3000/3000 (100.0%), elapsed 0:01:15, 40.0 steps/s, eta 0:00:00, goal 0.40 penalty 0.000
//! ```
//!
//! with the bar's latest message (goal rate, validation figures) last, when there is one. The
//! rate counts the steps of this process only, so a resumed run's ETA is not skewed.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::CliResult;

/// The environment variable that sets the seconds between plain lines (0: every step).
pub const INTERVAL_ENV: &str = "WDRQ_PROGRESS_INTERVAL_SECS";

/// Seconds between plain lines unless [`INTERVAL_ENV`] says otherwise.
pub const DEFAULT_INTERVAL: Duration = Duration::from_secs(30);

/// A run's progress: the bar on a terminal, plain lines elsewhere, nothing when hidden.
pub struct Progress {
    bar: ProgressBar,
    lines: Option<Mutex<Lines>>,
}

/// The plain-line reporter's state.
struct Lines {
    label: &'static str,
    steps: u64,
    position: u64,
    first: u64,
    started: Instant,
    last_line: Instant,
    every: Duration,
    message: String,
}

impl Progress {
    /// Progress of a run labelled `label` at `done` of `steps`; `shown` false (`--quiet`,
    /// `--json`) shows nothing. Fails on a malformed [`INTERVAL_ENV`].
    pub fn new(label: &'static str, steps: u64, done: u64, shown: bool) -> CliResult<Self> {
        let terminal = std::io::stderr().is_terminal();
        let bar = if shown && terminal {
            ProgressBar::new(steps)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} {label} {{bar:30}} {{pos}}/{{len}} steps {{per_sec}} eta {{eta}} {{msg}}"
            ))
            .map_err(|e| e.to_string())?,
        );
        bar.set_position(done);
        let lines = if shown && !terminal {
            let now = Instant::now();
            let lines = Lines {
                label,
                steps,
                position: done,
                first: done,
                started: now,
                last_line: now,
                every: interval(std::env::var(INTERVAL_ENV).ok().as_deref())?,
                message: String::new(),
            };
            eprintln!("{}", lines.line("start", now));
            Some(Mutex::new(lines))
        } else {
            None
        };
        Ok(Self { bar, lines })
    }

    /// Advances by `n` steps; prints a plain line when the interval has passed.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        if let Some(mut lines) = self.plain() {
            lines.position += n;
            let now = Instant::now();
            if now.duration_since(lines.last_line) >= lines.every {
                lines.last_line = now;
                eprintln!("{}", lines.line("", now));
            }
        }
    }

    /// Sets the latest figures (goal rate, validation) shown after the counts.
    pub fn set_message(&self, message: String) {
        if let Some(mut lines) = self.plain() {
            lines.message.clone_from(&message);
        }
        self.bar.set_message(message);
    }

    /// Ends the run: clears the bar, or prints the last plain line.
    pub fn finish_and_clear(&self) {
        self.bar.finish_and_clear();
        if let Some(lines) = self.plain() {
            eprintln!("{}", lines.line("done", Instant::now()));
        }
    }

    /// The plain-line state, if lines are printed (a poisoned lock only means a panic
    /// elsewhere printed half a line: keep going).
    fn plain(&self) -> Option<std::sync::MutexGuard<'_, Lines>> {
        self.lines
            .as_ref()
            .map(|m| m.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

impl Lines {
    /// The line at `now`; `event` ("start", "done" or empty) follows the label.
    fn line(&self, event: &str, now: Instant) -> String {
        let elapsed = now.duration_since(self.started);
        let done_here = self.position.saturating_sub(self.first);
        let rate = done_here as f64 / elapsed.as_secs_f64();
        let (rate, eta) = if done_here > 0 && rate.is_finite() {
            let left = self.steps.saturating_sub(self.position) as f64 / rate;
            (
                format!("{rate:.1}"),
                clock(Duration::from_secs_f64(left.min(1e9))),
            )
        } else {
            ("-".to_owned(), "-".to_owned())
        };
        let head = if event.is_empty() {
            format!("{}:", self.label)
        } else {
            format!("{} {event}:", self.label)
        };
        let percent = if self.steps == 0 {
            100.0
        } else {
            100.0 * self.position as f64 / self.steps as f64
        };
        let mut line = format!(
            "{head} step {}/{} ({percent:.1}%), elapsed {}, {rate} steps/s, eta {eta}",
            self.position,
            self.steps,
            clock(elapsed)
        );
        if !self.message.is_empty() {
            line.push_str(", ");
            line.push_str(&self.message);
        }
        line
    }
}

/// The interval a [`INTERVAL_ENV`] value asks for (`None`: the default).
pub fn interval(value: Option<&str>) -> CliResult<Duration> {
    let Some(text) = value else {
        return Ok(DEFAULT_INTERVAL);
    };
    match text.trim().parse::<f64>() {
        Ok(secs) if secs.is_finite() && (0.0..=86_400.0).contains(&secs) => {
            Ok(Duration::from_secs_f64(secs))
        }
        _ => Err(format!(
            "{INTERVAL_ENV} must be a number of seconds from 0 to 86400, got {text:?}"
        )),
    }
}

/// `d` as `h:mm:ss`.
pub fn clock(d: Duration) -> String {
    let s = d.as_secs();
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interval_defaults_parses_and_refuses() {
        assert_eq!(interval(None).unwrap(), DEFAULT_INTERVAL);
        assert_eq!(interval(Some("0")).unwrap(), Duration::ZERO);
        assert_eq!(
            interval(Some(" 2.5 ")).unwrap(),
            Duration::from_millis(2500)
        );
        for bad in ["", "soon", "-1", "inf", "NaN", "1e9"] {
            let err = interval(Some(bad)).unwrap_err();
            assert!(
                err.contains(INTERVAL_ENV) && err.contains("seconds"),
                "{err}"
            );
        }
    }

    #[test]
    fn lines_show_counts_rate_eta_and_message() {
        let t0 = Instant::now();
        let mut lines = Lines {
            label: "train",
            steps: 300,
            position: 100,
            first: 100,
            started: t0,
            last_line: t0,
            every: DEFAULT_INTERVAL,
            message: String::new(),
        };
        assert_eq!(
            lines.line("start", t0),
            "train start: step 100/300 (33.3%), elapsed 0:00:00, - steps/s, eta -"
        );
        lines.position = 200;
        lines.message = "goal 0.50".into();
        assert_eq!(
            lines.line("", t0 + Duration::from_secs(50)),
            "train: step 200/300 (66.7%), elapsed 0:00:50, 2.0 steps/s, eta 0:00:50, goal 0.50"
        );
        assert_eq!(clock(Duration::from_secs(3 * 3600 + 61)), "3:01:01");
    }
}
