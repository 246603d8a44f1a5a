//! What the scene and noise settings of a command line mean: `--scenes` as a generator or a
//! scene file, `--noise`/`--noise-cov`/`--noise-file` as training samples and evaluation noise.
//! The CLI, the Python package and the study read them through here, so all agree.

use std::path::Path;

use policy_core::dynamics::Dynamics;

use crate::cli::NoiseArgs;
use crate::env::SceneGenerator;
use crate::noise::{NoiseDist, NoiseSamples, NoiseSource};

/// Parses `--scenes`: a generator name or a scene file (which also brings its dynamics).
pub fn scene_generator(spec: &str) -> crate::CliResult<(SceneGenerator, Option<Dynamics>)> {
    match spec.parse::<SceneGenerator>() {
        Ok(g) => Ok((g, None)),
        Err(parse_err) => {
            let path = Path::new(spec);
            if path.exists() {
                let (scene, dynamics) =
                    crate::scene_file::load_scene2(path).map_err(|e| e.to_string())?;
                Ok((SceneGenerator::Fixed(scene), Some(dynamics)))
            } else {
                Err(format!(
                    "--scenes {spec:?}: not a generator ({parse_err}) and no such scene file"
                ))
            }
        }
    }
}

/// Training noise: the samples the learner sees and the process the simulator draws from.
///
/// Generated samples come with their distribution, so the simulator draws fresh noise from
/// it; a user's sample file is all anyone knows, so the simulator resamples the file.
pub fn training_noise(
    args: &NoiseArgs,
    seed: u64,
) -> crate::CliResult<(NoiseSamples, NoiseSource)> {
    if let Some(path) = &args.noise_file {
        let samples = NoiseSamples::load(path).map_err(|e| e.to_string())?;
        return Ok((samples.clone(), NoiseSource::Samples(samples)));
    }
    let dist = noise_dist(args)?;
    let samples = dist
        .generate(args.noise_count, seed ^ 0x4e4f_4953_4500_0000)
        .map_err(|e| e.to_string())?;
    Ok((samples, NoiseSource::Dist(dist)))
}

/// The distribution named by `--noise-cov` or `--noise` (default N(0, 0.15 I)).
pub fn noise_dist(args: &NoiseArgs) -> crate::CliResult<NoiseDist> {
    let dist = match (&args.noise, args.noise_cov) {
        (Some(spec), _) => spec
            .parse::<NoiseDist>()
            .map_err(|e| format!("--noise {spec:?}: {e}"))?,
        (None, Some(cov)) => NoiseDist::Gaussian { cov },
        (None, None) => NoiseDist::Gaussian { cov: 0.15 },
    };
    dist.validate().map_err(|e| e.to_string())?;
    Ok(dist)
}

/// Evaluation ("true") noise: a file resampled, or a distribution.
pub fn eval_noise(args: &NoiseArgs) -> crate::CliResult<NoiseSource> {
    if let Some(path) = &args.noise_file {
        let samples = NoiseSamples::load(path).map_err(|e| e.to_string())?;
        return Ok(NoiseSource::Samples(samples));
    }
    Ok(NoiseSource::Dist(noise_dist(args)?))
}

/// Gaussian N(0, cov I) evaluation noise (zero noise for `cov == 0`).
pub fn eval_noise_cov(cov: f32) -> crate::CliResult<NoiseSource> {
    let dist = if cov == 0.0 {
        NoiseDist::Zero
    } else {
        NoiseDist::Gaussian { cov }
    };
    dist.validate().map_err(|e| e.to_string())?;
    Ok(NoiseSource::Dist(dist))
}
