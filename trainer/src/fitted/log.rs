//! Curves of a fitted-Q run: the loss and robust gap per [`super::LOG_EVERY`] steps, and
//! every validation.

use serde::{Deserialize, Serialize};

use crate::env::EvalReport;

/// Averages over the steps since the previous record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Gradient steps done.
    pub step: u64,
    /// Training seconds so far.
    pub seconds: f64,
    /// Mean loss per targeted action.
    pub loss: f64,
    /// Mean robust gap (nominal minus robust target).
    pub robust_gap: f64,
    /// Mean nominal unshaped value of the targets.
    pub nominal_mean: f64,
    /// Learning rate.
    pub lr: f32,
}

/// One network's validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationRecord {
    /// Gradient steps done.
    pub step: u64,
    /// Training seconds so far.
    pub seconds: f64,
    /// `online` or `target` (the Polyak average).
    pub net: String,
    /// Fraction of episodes that reached the goal.
    pub reached: f64,
    /// Fraction that collided.
    pub collided: f64,
    /// Fraction that wandered.
    pub wandered: f64,
    /// `reached - collision_weight * collided`, the selection score.
    pub score: f64,
}

impl ValidationRecord {
    /// The record of `report`.
    pub fn new(step: u64, seconds: f64, net: &str, report: &EvalReport, weight: f64) -> Self {
        Self {
            step,
            seconds,
            net: net.into(),
            reached: report.reached,
            collided: report.collided,
            wandered: report.wandered,
            score: report.reached - weight * report.collided,
        }
    }
}

/// All curves of one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FittedLog {
    /// Loss records.
    pub steps: Vec<StepRecord>,
    /// Validation records.
    pub validations: Vec<ValidationRecord>,
}

impl FittedLog {
    /// The curves as CSV files `(name, text)`.
    pub fn to_csv(&self) -> Vec<(&'static str, String)> {
        let mut loss = String::from("step,seconds,loss,robust_gap,nominal_mean,lr\n");
        for r in &self.steps {
            loss.push_str(&format!(
                "{},{:.3},{},{},{},{}\n",
                r.step, r.seconds, r.loss, r.robust_gap, r.nominal_mean, r.lr
            ));
        }
        let mut val = String::from("step,seconds,net,reached,collided,wandered,score\n");
        for r in &self.validations {
            val.push_str(&format!(
                "{},{:.3},{},{},{},{},{}\n",
                r.step, r.seconds, r.net, r.reached, r.collided, r.wandered, r.score
            ));
        }
        vec![("fitted_loss.csv", loss), ("validation.csv", val)]
    }
}
