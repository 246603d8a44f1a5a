//! Pieces every subcommand shares: scene and noise options, model loading, policies.

use std::path::Path;

use policy_core::dynamics::Dynamics;
use policy_core::model::{ModelView, OwnedModel, Quantization};
use policy_core::network::Network;
use policy_core::quantize::{quantize_with, ChannelScales, QuantOptions, QuantReport, Target};
use policy_core::scene::Region;
use policy_core::state::assemble;
use rand::RngExt;

use crate::cli::{ChannelScalesArg, NoiseArgs};
use crate::env::{episode_rng, SceneGenerator};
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

/// Most states `--calibration-states` and `--fine-tune-states` may ask for (320 MB).
pub const MAX_CALIBRATION_STATES: usize = 10_000_000;

/// States for quantisation calibration: random free positions in generated scenes.
pub fn calibration_states(
    generator: &SceneGenerator,
    n: usize,
    seed: u64,
) -> CliResult<Vec<[f32; 8]>> {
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

/// Quantises a float model for `quant` on calibration states from `generator`.
pub fn quantise_model(
    view: &ModelView<'_>,
    quant: Quantization,
    channel_scales: ChannelScalesArg,
    generator: &SceneGenerator,
    states: usize,
    seed: u64,
) -> CliResult<(OwnedModel, QuantReport, Vec<[f32; 8]>)> {
    let target = Target::of(quant).ok_or_else(|| format!("{quant} is not a quantised format"))?;
    let calib = calibration_states(generator, states.max(1), seed)?;
    let refs: Vec<&[f32]> = calib.iter().map(|s| s.as_slice()).collect();
    let options = QuantOptions {
        channel_scales: match channel_scales {
            ChannelScalesArg::Tensor => ChannelScales::PerTensor,
            ChannelScalesArg::Wide => ChannelScales::Wide,
            ChannelScalesArg::All => ChannelScales::All,
        },
        ..QuantOptions::FULL
    };
    let (model, report) = quantize_with(view, target, &refs, options).map_err(|e| e.to_string())?;
    Ok((model, report, calib))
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

/// Runs `f` on a rayon pool of `threads` workers (or the global pool).
pub fn in_pool<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> CliResult<T> {
    match threads {
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n.max(1))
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
