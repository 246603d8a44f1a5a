//! Pieces every subcommand shares: scene and noise options, model loading, policies.

use std::path::Path;

use policy_core::dynamics::Dynamics;
use policy_core::model::ModelView;
use policy_core::network::Network;

use crate::cli::NoiseArgs;
use crate::env::SceneGenerator;
use crate::noise::{NoiseDist, NoiseSamples, NoiseSource};

/// A command's failure, printed as `error: ...` with exit code 1.
pub type CliResult<T> = Result<T, String>;

/// Parses `--scenes`: a generator name or a scene file (which also brings its dynamics).
pub fn scene_generator(spec: &str) -> CliResult<(SceneGenerator, Option<Dynamics>)> {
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
pub fn training_noise(args: &NoiseArgs, seed: u64) -> CliResult<(NoiseSamples, NoiseSource)> {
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
pub fn noise_dist(args: &NoiseArgs) -> CliResult<NoiseDist> {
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
pub fn eval_noise(args: &NoiseArgs) -> CliResult<NoiseSource> {
    if let Some(path) = &args.noise_file {
        let samples = NoiseSamples::load(path).map_err(|e| e.to_string())?;
        return Ok(NoiseSource::Samples(samples));
    }
    Ok(NoiseSource::Dist(noise_dist(args)?))
}

/// Reads a model file, naming the file in any error.
pub fn read_model(path: &Path) -> CliResult<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    ModelView::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(bytes)
}

/// A policy over model bytes through the inference path the file's scheme selects.
pub fn with_policy<T>(
    bytes: &[u8],
    f: impl FnOnce(&(dyn Fn(&[f32; 8]) -> usize + Sync)) -> T,
) -> CliResult<T> {
    let net = load_network(bytes)?;
    Ok(f(&|s: &[f32; 8]| net.action(s)))
}

/// The network in model bytes (policy-core's one dispatch over the file's format), with the
/// loader's error as a message.
pub fn load_network(bytes: &[u8]) -> CliResult<Network<'_>> {
    Network::from_bytes(bytes).map_err(|e| e.to_string())
}

/// The most worker threads a `--threads` may ask for. rayon starts every worker it is given,
/// so `--threads 18446744073709551615` would otherwise spawn threads until the system refuses.
pub const MAX_THREADS: usize = 1024;

/// Runs `f` on a rayon pool of `threads` workers (1 to [`MAX_THREADS`]; `None`: the global
/// pool, one worker a core).
pub fn in_pool<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> CliResult<T> {
    match threads {
        Some(n) if n == 0 || n > MAX_THREADS => Err(format!(
            "--threads {n}: must be 1 to {MAX_THREADS} (leave it out for one a core)"
        )),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| format!("--threads {n}: {e}"))?;
            Ok(pool.install(f))
        }
        None => Ok(f()),
    }
}

/// Gaussian N(0, cov I) evaluation noise (zero noise for `cov == 0`).
pub fn eval_noise_cov(cov: f32) -> CliResult<NoiseSource> {
    let dist = if cov == 0.0 {
        NoiseDist::Zero
    } else {
        NoiseDist::Gaussian { cov }
    };
    dist.validate().map_err(|e| e.to_string())?;
    Ok(NoiseSource::Dist(dist))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_pool_refuses_zero_and_absurd_thread_counts_before_spawning_any() {
        for n in [0, MAX_THREADS + 1, usize::MAX] {
            let err = in_pool(Some(n), || ()).expect_err("refused");
            assert!(err.contains(&format!("--threads {n}")), "{err}");
        }
        assert_eq!(in_pool(Some(2), rayon::current_num_threads), Ok(2));
        assert_eq!(in_pool(None, || 7), Ok(7));
    }
}
