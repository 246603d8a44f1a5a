//! States for quantization calibration and fine-tuning, and the quantization of a float
//! model on them: what `wdrq export`, `wdrq eval --quant`, the QAT fine-tuner, the Python
//! `Model.quantize` and the tests share.

use policy_core::model::{ModelView, OwnedModel, Quantization};
use policy_core::quantize::{quantize_with, ChannelScales, QuantOptions, QuantReport, Target};
use policy_core::scene::Region;
use policy_core::state::assemble;
use rand::RngExt;

use crate::env::{episode_rng, SceneGenerator};

/// Most states `--calibration-states` and `--fine-tune-states` may ask for (320 MB).
pub const MAX_CALIBRATION_STATES: usize = 10_000_000;

/// States for quantization calibration: random free positions in generated scenes.
pub fn calibration_states(
    generator: &SceneGenerator,
    n: usize,
    seed: u64,
) -> Result<Vec<[f32; 8]>, String> {
    if n > MAX_CALIBRATION_STATES {
        return Err(format!(
            "{n} calibration or fine-tuning states asked for; at most {MAX_CALIBRATION_STATES}"
        ));
    }
    let mut out = Vec::with_capacity(n);
    let mut rng = episode_rng(seed, 0);
    while out.len() < n {
        let (scene, start) = generator
            .sample(&mut rng, 20.0)
            .map_err(|e| e.to_string())?;
        out.push(assemble(&start, &scene));
        // A few more positions per scene, including near-obstacle ones the policy visits.
        for _ in 0..7 {
            let p = policy_core::scene::Point::new(
                rng.random_range(scene.bounds.lo.x..scene.bounds.hi.x),
                rng.random_range(scene.bounds.lo.y..scene.bounds.hi.y),
            );
            if scene.classify(&p) == Region::Free && out.len() < n {
                out.push(assemble(&p, &scene));
            }
        }
    }
    Ok(out)
}

/// Quantizes a float model for `quant` on calibration states from `generator`.
pub fn quantize_model(
    view: &ModelView<'_>,
    quant: Quantization,
    channel_scales: ChannelScales,
    generator: &SceneGenerator,
    states: usize,
    seed: u64,
) -> Result<(OwnedModel, QuantReport, Vec<[f32; 8]>), String> {
    let target = Target::of(quant).ok_or_else(|| format!("{quant} is not a quantized format"))?;
    let calib = calibration_states(generator, states.max(1), seed)?;
    let refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let options = QuantOptions {
        channel_scales,
        ..QuantOptions::FULL
    };
    let (model, report) = quantize_with(view, target, &refs, options).map_err(|e| e.to_string())?;
    Ok((model, report, calib))
}
