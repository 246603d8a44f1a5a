//! Training curves: episode returns and goal rates, loss, and the DR penalty over steps.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::lipschitz_state::LipschitzState;
use super::target::DrStats;

/// Steps per logged window of episode statistics.
pub const WINDOW: u64 = 1000;

/// Episode statistics over one window of steps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeWindow {
    /// Last step of the window.
    pub step: u64,
    /// Episodes that ended in the window.
    pub episodes: u64,
    /// Mean undiscounted return of those episodes.
    pub mean_return: f64,
    /// Fraction of them that ended in the goal.
    pub goal_rate: f64,
}

/// Mean training loss over a window.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LossRecord {
    /// Step.
    pub step: u64,
    /// Mean loss (NaN before learning starts; JSON writes it as null).
    #[serde(deserialize_with = "null_as_nan")]
    pub loss: f64,
    /// Exploration rate.
    pub epsilon: f32,
}

/// Reads a JSON null (how serde_json writes NaN) back as NaN.
///
/// Only self-describing formats write NaN as null. Binary formats (the postcard checkpoint)
/// wrote a plain `f64`, so reading those through `Option` would take the float's first byte
/// as an option tag.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    if d.is_human_readable() {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    } else {
        f64::deserialize(d)
    }
}

/// DR target diagnostics, sampled every [`WINDOW`] steps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DrRecord {
    /// Step.
    pub step: u64,
    /// Batch mean of the nominal expectation.
    pub nominal_mean: f64,
    /// Fraction of terminal next-state samples.
    pub terminal_fraction: f64,
    /// Batch mean of nominal expectation minus target.
    #[serde(default)]
    pub robust_gap: f64,
    /// Largest gap in the batch.
    #[serde(default)]
    pub robust_gap_max: f64,
    /// Batch mean of the optimal dual multiplier (`L_h` for the Lipschitz target).
    #[serde(default)]
    pub mean_lambda: f64,
}

/// All curves of one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainLog {
    /// Episode windows.
    pub episodes: Vec<EpisodeWindow>,
    /// Loss windows.
    pub losses: Vec<LossRecord>,
    /// Lipschitz constants and penalty at each target sync (DRDQN).
    pub syncs: Vec<LipschitzState>,
    /// DR target diagnostics.
    pub dr: Vec<DrRecord>,
    open: EpisodeWindow,
    returns_sum: f64,
    goals: u64,
}

impl TrainLog {
    /// Adds a finished episode; closes the window at multiples of [`WINDOW`].
    pub fn record_episode(&mut self, step: u64, ret: f32, reached: bool) {
        self.open.episodes += 1;
        self.returns_sum += ret as f64;
        self.goals += u64::from(reached);
        if step / WINDOW > self.open.step / WINDOW || self.episodes.is_empty() && step >= WINDOW {
            self.close(step);
        }
    }

    fn close(&mut self, step: u64) {
        if self.open.episodes > 0 {
            let n = self.open.episodes as f64;
            self.episodes.push(EpisodeWindow {
                step,
                episodes: self.open.episodes,
                mean_return: self.returns_sum / n,
                goal_rate: self.goals as f64 / n,
            });
        }
        self.open = EpisodeWindow {
            step,
            ..EpisodeWindow::default()
        };
        self.returns_sum = 0.0;
        self.goals = 0;
    }

    /// Adds a loss window.
    pub fn record_loss(&mut self, step: u64, loss: f64, epsilon: f32) {
        self.losses.push(LossRecord {
            step,
            loss,
            epsilon,
        });
    }

    /// Adds DR diagnostics once per window.
    pub fn record_dr(&mut self, step: u64, stats: DrStats) {
        if step.is_multiple_of(WINDOW) {
            self.dr.push(DrRecord {
                step,
                nominal_mean: stats.nominal_mean,
                terminal_fraction: stats.terminal_fraction,
                robust_gap: stats.robust_gap,
                robust_gap_max: stats.robust_gap_max,
                mean_lambda: stats.mean_lambda,
            });
        }
    }

    /// Goal rate of the last `n` windows (NaN if there are none).
    pub fn recent_goal_rate(&self, n: usize) -> f64 {
        let tail = &self.episodes[self.episodes.len().saturating_sub(n)..];
        let eps: u64 = tail.iter().map(|w| w.episodes).sum();
        let goals: f64 = tail.iter().map(|w| w.goal_rate * w.episodes as f64).sum();
        if eps == 0 {
            f64::NAN
        } else {
            goals / eps as f64
        }
    }

    /// The curves as CSV files: `(file name, contents)`.
    pub fn to_csv(&self) -> Vec<(&'static str, String)> {
        let mut episodes = String::from("step,episodes,mean_return,goal_rate\n");
        for w in &self.episodes {
            let _ = writeln!(
                episodes,
                "{},{},{},{}",
                w.step, w.episodes, w.mean_return, w.goal_rate
            );
        }
        let mut losses = String::from("step,loss,epsilon\n");
        for l in &self.losses {
            let _ = writeln!(losses, "{},{},{}", l.step, l.loss, l.epsilon);
        }
        let actions = self.syncs.first().map_or(0, |s| s.k.len());
        let mut syncs = String::from("step,method,l_r,k_max,l_h,epsilon,transport,penalty");
        for a in 0..actions {
            let _ = write!(syncs, ",k_{a}");
        }
        syncs.push('\n');
        for s in &self.syncs {
            let _ = write!(
                syncs,
                "{},{},{},{},{},{},{},{}",
                s.step, s.method, s.l_r, s.k_max, s.l_h, s.epsilon, s.transport, s.penalty
            );
            for k in &s.k {
                let _ = write!(syncs, ",{k}");
            }
            syncs.push('\n');
        }
        let mut dr = String::from(
            "step,nominal_mean,terminal_fraction,robust_gap,robust_gap_max,mean_lambda\n",
        );
        for d in &self.dr {
            let _ = writeln!(
                dr,
                "{},{},{},{},{},{}",
                d.step,
                d.nominal_mean,
                d.terminal_fraction,
                d.robust_gap,
                d.robust_gap_max,
                d.mean_lambda
            );
        }
        vec![
            ("episodes.csv", episodes),
            ("loss.csv", losses),
            ("lipschitz.csv", syncs),
            ("dr_target.csv", dr),
        ]
    }
}
