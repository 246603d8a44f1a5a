//! (`calibrate`) Calibration states and the quantization of a float model on them: the one
//! routine `wdrq export --quant`, `wdrq eval --quant`, Python's `Model.quantize` and the
//! host's `wdrq-host --quant` (with [`quantize_as_exported`]) share, so a model quantized at
//! load time is the very file the exporter writes.

use alloc::vec::Vec;
use core::fmt;

use rand::distr::uniform::SampleRange;

use crate::generator::{SampleError, SceneGenerator};
use crate::model::{ModelError, ModelView, OwnedModel, Quantization};
use crate::quantize::{quantize_with, ChannelScales, QuantOptions, QuantReport, Target};
use crate::rng::{episode_rng, SimRng};
use crate::scene::{Point, Region, SceneError};
use crate::state::assemble;

/// Most states `--calibration-states` and `--fine-tune-states` may ask for (320 MB).
pub const MAX_CALIBRATION_STATES: usize = 10_000_000;

/// Calibration states `wdrq export` draws by default (`--calibration-states`).
pub const DEFAULT_STATES: usize = 4096;

/// Seed of the calibration states `wdrq export` draws by default (`--seed`).
pub const DEFAULT_SEED: u64 = 7;

/// Activation scales `wdrq export` uses by default (`--channel-scales wide`).
pub const DEFAULT_CHANNEL_SCALES: ChannelScales = ChannelScales::Wide;

/// Scenes `wdrq export` draws calibration states from by default (`--scenes authors`).
pub const DEFAULT_GENERATOR: SceneGenerator = SceneGenerator::Authors;

/// Goal-distance bound of the calibration scenes (the evaluation episodes' `lambda`).
const CALIBRATION_LAMBDA: f32 = 20.0;

/// Extra robot positions drawn in each calibration scene besides its start, kept when free:
/// near-obstacle positions the policy visits, which starts alone rarely give.
const POSITIONS_PER_SCENE: usize = 7;

/// Why a model could not be calibrated or quantized.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum CalibrationError {
    /// More calibration states than [`MAX_CALIBRATION_STATES`] were asked for.
    TooManyStates {
        /// States asked for.
        states: usize,
    },
    /// The generator could not draw a scene.
    Sample(SampleError),
    /// The target format is not an integer one.
    NotQuantized(Quantization),
    /// The quantizer refused the model.
    Quantize(ModelError),
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooManyStates { states } => write!(
                f,
                "{states} calibration or fine-tuning states asked for; at most {MAX_CALIBRATION_STATES}"
            ),
            Self::Sample(e) => e.fmt(f),
            Self::NotQuantized(q) => write!(f, "{q} is not a quantized format"),
            Self::Quantize(e) => e.fmt(f),
        }
    }
}

impl core::error::Error for CalibrationError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Sample(e) => Some(e),
            Self::Quantize(e) => Some(e),
            _ => None,
        }
    }
}

impl From<SampleError> for CalibrationError {
    fn from(e: SampleError) -> Self {
        Self::Sample(e)
    }
}

/// States for quantization calibration: random free positions in generated scenes.
pub fn calibration_states(
    generator: &SceneGenerator,
    n: usize,
    seed: u64,
) -> Result<Vec<[f32; 8]>, CalibrationError> {
    if n > MAX_CALIBRATION_STATES {
        return Err(CalibrationError::TooManyStates { states: n });
    }
    let mut out = Vec::with_capacity(n);
    let mut rng = episode_rng(seed, 0);
    while out.len() < n {
        let (scene, start) = generator.sample(&mut rng, CALIBRATION_LAMBDA)?;
        out.push(assemble(&start, &scene));
        let (lo, hi) = (scene.bounds.lo, scene.bounds.hi);
        for _ in 0..POSITIONS_PER_SCENE {
            let x = coordinate(lo.x, hi.x, &mut rng)?;
            let p = Point::new(x, coordinate(lo.y, hi.y, &mut rng)?);
            if scene.classify(&p) == Region::Free && out.len() < n {
                out.push(assemble(&p, &scene));
            }
        }
    }
    Ok(out)
}

/// Uniform in `[lo, hi)` by `rand`'s float sampler, as `random_range(lo..hi)` draws it, but
/// with an error instead of a panic for an empty range (a validated map is never empty).
fn coordinate(lo: f32, hi: f32, rng: &mut SimRng) -> Result<f32, SampleError> {
    (lo..hi)
        .sample_single(rng)
        .map_err(|_| SampleError::Scene(SceneError::InvalidBounds))
}

/// Quantizes a float model for `quant` on `states` calibration states (at least one) from
/// `generator` seeded with `seed`; returns the model, the quantizer's report and the states.
pub fn quantize_model(
    view: &ModelView<'_>,
    quant: Quantization,
    channel_scales: ChannelScales,
    generator: &SceneGenerator,
    states: usize,
    seed: u64,
) -> Result<(OwnedModel, QuantReport, Vec<[f32; 8]>), CalibrationError> {
    let target = Target::of(quant).ok_or(CalibrationError::NotQuantized(quant))?;
    let calib = calibration_states(generator, states.max(1), seed)?;
    let refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let options = QuantOptions {
        channel_scales,
        ..QuantOptions::FULL
    };
    let (model, report) =
        quantize_with(view, target, &refs, options).map_err(CalibrationError::Quantize)?;
    Ok((model, report, calib))
}

/// The float model quantized for `quant` exactly as `wdrq export --quant` writes it with
/// its default calibration flags ([`DEFAULT_GENERATOR`], [`DEFAULT_STATES`],
/// [`DEFAULT_SEED`], [`DEFAULT_CHANNEL_SCALES`]), whatever scene the model's header records.
pub fn quantize_as_exported(
    view: &ModelView<'_>,
    quant: Quantization,
) -> Result<(OwnedModel, QuantReport), CalibrationError> {
    let (model, report, _) = quantize_model(
        view,
        quant,
        DEFAULT_CHANNEL_SCALES,
        &DEFAULT_GENERATOR,
        DEFAULT_STATES,
        DEFAULT_SEED,
    )?;
    Ok((model, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;
    use alloc::string::ToString;

    const F32: &[u8] = include_bytes!("../../fixtures/placeholder-f32.wdrq");

    #[test]
    fn states_are_seeded_free_positions() {
        let a = calibration_states(&DEFAULT_GENERATOR, 300, DEFAULT_SEED).unwrap();
        assert_eq!(a.len(), 300);
        assert_eq!(
            a,
            calibration_states(&DEFAULT_GENERATOR, 300, DEFAULT_SEED).unwrap()
        );
        assert_ne!(a, calibration_states(&DEFAULT_GENERATOR, 300, 8).unwrap());
        // On one fixed scene every state's position is in its free space.
        let scene = Scene::<2>::paper_default();
        let fixed = SceneGenerator::Fixed(scene.clone());
        for s in calibration_states(&fixed, 200, 1).unwrap() {
            assert_eq!(
                scene.classify(&Point::new(s[0], s[1])),
                Region::Free,
                "{s:?}"
            );
        }
    }

    #[test]
    fn bad_requests_say_what_is_wrong() {
        let err =
            calibration_states(&DEFAULT_GENERATOR, MAX_CALIBRATION_STATES + 1, 0).unwrap_err();
        assert_eq!(
            err,
            CalibrationError::TooManyStates {
                states: MAX_CALIBRATION_STATES + 1
            }
        );
        assert!(err.to_string().contains("at most 10000000"), "{err}");
        let view = ModelView::from_bytes(F32).unwrap();
        let err = quantize_as_exported(&view, Quantization::F32).unwrap_err();
        assert_eq!(err.to_string(), "f32 is not a quantized format");
        let uniform = SceneGenerator::Uniform {
            min_separation: -1.0,
        };
        let err = calibration_states(&uniform, 10, 0).unwrap_err();
        assert!(
            matches!(
                err,
                CalibrationError::Sample(SampleError::InvalidSeparation { .. })
            ),
            "{err:?}"
        );
    }
}
