//! The simulation settings `Env`, `VectorEnv` and `evaluate` share, read from Python keywords
//! in one place, with `wdrq eval`'s defaults and the CLI's own parsers.

use std::path::PathBuf;

use policy_core::dynamics::Dynamics;
use policy_core::header::ModelHeader;
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Scene};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::cli::NoiseArgs;
use trainer::env::{Env, Mode, SceneGenerator, EPISODE_STEPS, EVAL_LAMBDA};
use trainer::noise::{NoiseSamples, NoiseSource};
use trainer::settings::{eval_noise, scene_generator};

use crate::arrays::pairs_of;
use crate::errors::{to_py, wdrq_error};
use crate::model::Model;

/// The keywords [`Simulation::from_kwargs`] reads; anything else is refused by name.
pub const KEYWORDS: [&str; 8] = [
    "scenes",
    "noise",
    "noise_cov",
    "noise_samples",
    "noise_file",
    "lambda_",
    "max_steps",
    "model",
];

/// Scenes, noise, reward and dynamics of episodes, as `wdrq eval` runs them.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Where scenes and start positions come from.
    pub generator: SceneGenerator,
    /// The "true" noise each step draws from.
    pub noise: NoiseSource,
    /// The reward (a model's own, or the paper's).
    pub reward: RewardParams,
    /// The dynamics (a scene file's, else a model's, else the paper's).
    pub dynamics: Dynamics,
    /// Goal-distance bound of the authors' generator.
    pub lambda: f32,
    /// Step limit of an episode.
    pub max_steps: usize,
}

impl Simulation {
    /// Reads `kwargs` (see [`KEYWORDS`]): `scenes` a generator name or a scene file (default
    /// `authors`); at most one of `noise` (a spec such as `laplace:0.15`), `noise_cov`,
    /// `noise_samples` (an `(N, 2)` array, resampled) and `noise_file` (default N(0, 0.15 I));
    /// `lambda_` (20), `max_steps` (50); `model` a `Model` whose reward and dynamics apply.
    pub fn from_kwargs(kwargs: Option<&Bound<'_, PyDict>>, extra: &[&str]) -> PyResult<Self> {
        let get = |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
            match kwargs {
                Some(k) => Ok(k.get_item(key)?.filter(|v| !v.is_none())),
                None => Ok(None),
            }
        };
        if let Some(k) = kwargs {
            for key in k.keys() {
                let key: String = key.extract()?;
                if !KEYWORDS.contains(&key.as_str()) && !extra.contains(&key.as_str()) {
                    let mut known: Vec<&str> = KEYWORDS.iter().chain(extra).copied().collect();
                    known.sort_unstable();
                    return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                        "unexpected keyword {key:?}; the simulation takes {}",
                        known.join(", ")
                    )));
                }
            }
        }
        let scenes: String = get("scenes")?
            .map(|v| v.extract())
            .transpose()?
            .unwrap_or_else(|| "authors".into());
        let (generator, scene_dynamics) = scene_generator(&scenes).map_err(wdrq_error)?;
        let header: Option<ModelHeader> = match get("model")? {
            Some(m) => Some(m.cast::<Model>()?.get().header().clone()),
            None => None,
        };
        let noise = noise_of(
            get("noise")?.map(|v| v.extract()).transpose()?,
            get("noise_cov")?.map(|v| v.extract()).transpose()?,
            get("noise_samples")?.as_ref(),
            get("noise_file")?.map(|v| v.extract()).transpose()?,
        )?;
        let lambda: f32 = get("lambda_")?
            .map(|v| v.extract())
            .transpose()?
            .unwrap_or(EVAL_LAMBDA);
        let max_steps: usize = get("max_steps")?
            .map(|v| v.extract())
            .transpose()?
            .unwrap_or(EPISODE_STEPS);
        let sim = Self {
            generator,
            noise,
            reward: header.as_ref().map(|h| h.reward).unwrap_or_default(),
            dynamics: scene_dynamics
                .or(header.as_ref().map(|h| h.dynamics))
                .unwrap_or_default(),
            lambda,
            max_steps,
        };
        sim.template()?;
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(wdrq_error(format!(
                "lambda_: must be finite and >= 0, got {lambda}"
            )));
        }
        sim.generator.validate().map_err(to_py)?;
        Ok(sim)
    }

    /// A validated environment in the paper's scene, to be reset into sampled episodes.
    pub fn template(&self) -> PyResult<Env> {
        Env::new(
            Scene::paper_default(),
            Point::zeros(),
            self.dynamics,
            self.reward,
            Mode::Eval,
        )
        .and_then(|e| e.with_max_steps(self.max_steps))
        .map_err(to_py)
    }
}

/// The noise of the four keywords, parsed by the CLI's own rules.
fn noise_of(
    spec: Option<String>,
    cov: Option<f32>,
    samples: Option<&Bound<'_, PyAny>>,
    file: Option<PathBuf>,
) -> PyResult<NoiseSource> {
    let given = [
        spec.is_some(),
        cov.is_some(),
        samples.is_some(),
        file.is_some(),
    ];
    if given.iter().filter(|&&g| g).count() > 1 {
        return Err(wdrq_error(
            "give at most one of noise, noise_cov, noise_samples and noise_file",
        ));
    }
    if let Some(samples) = samples {
        let samples = NoiseSamples {
            samples: pairs_of(samples, "noise_samples")?,
        };
        let source = NoiseSource::Samples(samples);
        source
            .validate()
            .map_err(|e| wdrq_error(format!("noise_samples: {e}")))?;
        return Ok(source);
    }
    let args = NoiseArgs {
        noise_file: file,
        noise_cov: cov,
        noise: spec,
        noise_count: 10_000,
    };
    eval_noise(&args).map_err(wdrq_error)
}
