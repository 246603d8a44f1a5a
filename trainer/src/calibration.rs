//! States for quantization calibration and fine-tuning and the quantization of a float model
//! on them (policy-core's, re-exported), and the choice among calibration draws: what
//! `wdrq export`, `wdrq eval --quant`, the QAT fine-tuner, the Python `Model.quantize` and
//! the tests share.
//!
//! Which states calibrate a network can matter more than how many (docs/IMPORT.md: the
//! authors' DQN net's goal rate moves by -1.10 to +0.30 pp over 32 draws), so
//! [`select_calibration`] quantizes with several draws and keeps the one that reaches the goal
//! most often on validation episodes, which the caller keeps apart from its evaluation seeds.

use policy_core::dynamics::Dynamics;
use policy_core::model::{ModelView, OwnedModel, Quantization};
use policy_core::quantize::{ChannelScales, QuantReport};
use policy_core::reward::RewardParams;
use serde::Serialize;

/// The calibration states and the quantization on them: policy-core's, which the host's
/// `--quant` calls too, so both give the model `wdrq export` writes.
pub use policy_core::calibration::{
    calibration_states, quantize_model, CalibrationError, MAX_CALIBRATION_STATES,
};

use crate::env::eval::MAX_EPISODES;
use crate::env::{evaluate, SceneGenerator};
use crate::model_file::with_policy;
use crate::noise::NoiseSource;

/// Most calibration draws [`select_calibration`] compares.
pub const MAX_CALIBRATION_DRAWS: usize = 64;

/// The validation episodes calibration draws are compared on.
#[derive(Debug, Clone)]
pub struct Validation<'a> {
    /// Episodes per draw (and for the float model).
    pub episodes: usize,
    /// Their seed; keep it apart from the seeds the result is evaluated on.
    pub seed: u64,
    /// The noise they run under.
    pub noise: &'a NoiseSource,
    /// Scenes.
    pub generator: &'a SceneGenerator,
    /// Reward (for the episodes' outcomes).
    pub reward: &'a RewardParams,
    /// Dynamics.
    pub dynamics: &'a Dynamics,
}

/// One calibration draw on the validation episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DrawOutcome {
    /// Calibration seed of the draw.
    pub seed: u64,
    /// Fraction of validation episodes that reached the goal.
    pub reached: f64,
    /// Fraction that collided.
    pub collided: f64,
}

/// What [`select_calibration`] compared and kept.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Selection {
    /// Validation episodes a draw ran.
    pub episodes: usize,
    /// Their seed.
    pub seed: u64,
    /// The float model on the same episodes: fractions reached and collided.
    pub float_reached: f64,
    /// Fraction of the float model's validation episodes that collided.
    pub float_collided: f64,
    /// Every draw, in seed order.
    pub draws: Vec<DrawOutcome>,
    /// The seed of the draw kept: most goals, then fewest collisions, then the lowest seed.
    pub chosen_seed: u64,
}

/// Refuses a validation episode count outside 1 to [`MAX_EPISODES`], naming its flag.
pub fn check_select_episodes(episodes: usize) -> Result<(), String> {
    if episodes == 0 || episodes > MAX_EPISODES {
        return Err(format!(
            "--select-episodes {episodes}: must be 1 to {MAX_EPISODES}"
        ));
    }
    Ok(())
}

/// Fractions of the validation episodes the model `bytes` reaches the goal in and collides in.
fn rates(bytes: &[u8], v: &Validation<'_>) -> Result<(f64, f64), String> {
    let report = with_policy(bytes, |policy| {
        evaluate(
            policy,
            v.episodes,
            v.generator,
            v.noise,
            v.reward,
            v.dynamics,
            v.seed,
        )
    })?
    .map_err(|e| e.to_string())?;
    Ok((report.reached, report.collided))
}

/// How to quantize: format, activation scales, and the calibration states' scenes and count.
#[derive(Debug, Clone, Copy)]
pub struct QuantPlan<'a> {
    /// Target format.
    pub quant: Quantization,
    /// Which activation tensors get a scale per unit.
    pub channel_scales: ChannelScales,
    /// Scenes the calibration states are drawn from.
    pub generator: &'a SceneGenerator,
    /// Calibration states a draw.
    pub states: usize,
}

/// The draw [`select_calibration`] kept, as [`quantize_model`] returns one, and the comparison.
#[derive(Debug)]
pub struct Selected {
    /// The quantized model.
    pub model: OwnedModel,
    /// Its quantization report.
    pub report: QuantReport,
    /// Its calibration states.
    pub calibration: Vec<[f32; 8]>,
    /// Every draw on the validation episodes.
    pub selection: Selection,
}

/// Quantizes the float model `file` as `plan` says with `draws` calibration draws (seeds
/// `first_seed`, `first_seed + 1`, ...), runs each on the validation episodes `validation`,
/// and keeps the draw that reaches the goal most often.
pub fn select_calibration(
    file: &[u8],
    plan: &QuantPlan<'_>,
    first_seed: u64,
    draws: usize,
    validation: &Validation<'_>,
) -> Result<Selected, String> {
    if draws == 0 || draws > MAX_CALIBRATION_DRAWS {
        return Err(format!(
            "--calibration-draws {draws}: must be 1 to {MAX_CALIBRATION_DRAWS}"
        ));
    }
    let last = first_seed
        .checked_add(draws as u64 - 1)
        .ok_or_else(|| format!("--seed {first_seed} with {draws} calibration draws overflows"))?;
    check_select_episodes(validation.episodes)?;
    let view = ModelView::from_bytes(file).map_err(|e| e.to_string())?;
    let (float_reached, float_collided) = rates(file, validation)?;
    let mut best: Option<(DrawOutcome, OwnedModel, QuantReport, Vec<[f32; 8]>)> = None;
    let mut outcomes = Vec::with_capacity(draws);
    for seed in first_seed..=last {
        let (model, report, calib) = quantize_model(
            &view,
            plan.quant,
            plan.channel_scales,
            plan.generator,
            plan.states,
            seed,
        )
        .map_err(|e| e.to_string())?;
        let bytes = model.encode().map_err(|e| e.to_string())?;
        let (reached, collided) = rates(&bytes, validation)?;
        let o = DrawOutcome {
            seed,
            reached,
            collided,
        };
        outcomes.push(o);
        let better = best.as_ref().is_none_or(|(b, ..)| {
            o.reached > b.reached || (o.reached == b.reached && o.collided < b.collided)
        });
        if better {
            best = Some((o, model, report, calib));
        }
    }
    let (chosen, model, report, calib) = best.ok_or("no calibration draw")?;
    let selection = Selection {
        episodes: validation.episodes,
        seed: validation.seed,
        float_reached,
        float_collided,
        draws: outcomes,
        chosen_seed: chosen.seed,
    };
    Ok(Selected {
        model,
        report,
        calibration: calib,
        selection,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::NoiseDist;

    const DQN: &[u8] = include_bytes!("../../fixtures/dqn-f32.wdrq");

    #[test]
    fn the_kept_draw_is_the_best_on_validation_and_is_that_draw_exactly() {
        let view = ModelView::from_bytes(DQN).unwrap();
        let header = view.header();
        let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
        let generator = SceneGenerator::Authors;
        let validation = Validation {
            episodes: 300,
            seed: 11,
            noise: &noise,
            generator: &generator,
            reward: &header.reward,
            dynamics: &header.dynamics,
        };
        let plan = QuantPlan {
            quant: Quantization::Int8WideOutput {
                activation_bits: 16,
            },
            channel_scales: ChannelScales::Wide,
            generator: &generator,
            states: 256,
        };
        let kept = select_calibration(DQN, &plan, 40, 3, &validation).unwrap();
        let sel = &kept.selection;
        assert_eq!(
            sel.draws.iter().map(|d| d.seed).collect::<Vec<_>>(),
            [40, 41, 42]
        );
        let best = sel.draws.iter().map(|d| d.reached).fold(f64::MIN, f64::max);
        let chosen = sel
            .draws
            .iter()
            .find(|d| d.seed == sel.chosen_seed)
            .unwrap();
        assert_eq!(chosen.reached, best);
        assert!(sel.float_reached > 0.0 && sel.float_reached <= 1.0);
        let (alone, _, _) = quantize_model(
            &view,
            plan.quant,
            plan.channel_scales,
            &generator,
            plan.states,
            sel.chosen_seed,
        )
        .unwrap();
        assert_eq!(kept.model.encode().unwrap(), alone.encode().unwrap());

        for draws in [0, MAX_CALIBRATION_DRAWS + 1] {
            let err = select_calibration(DQN, &plan, 0, draws, &validation).unwrap_err();
            assert!(err.contains("--calibration-draws"), "{err}");
        }
        let none = Validation {
            episodes: 0,
            ..validation.clone()
        };
        let err = select_calibration(DQN, &plan, 0, 2, &none).unwrap_err();
        assert!(err.contains("--select-episodes"), "{err}");
        let err = select_calibration(DQN, &plan, u64::MAX, 2, &validation).unwrap_err();
        assert!(err.contains("overflows"), "{err}");
    }
}
