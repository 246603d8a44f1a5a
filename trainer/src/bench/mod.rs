//! `wdrq bench`'s measurements: the trainer's throughput figures (DQN steps, DR-target next-state
//! evaluations, evaluation episodes, fitted-recipe steps), measured in this process beside the
//! machine's own GEMM ceiling ([`gemm`]); [`dual`] holds the dual target's cost study.
//!
//! Every figure is measured, none assumed: `scale` sizes the workloads (1 is the README's).

pub mod dual;
pub mod gemm;
mod workload;

use std::time::Instant;

use policy_core::scene::Scene;
use policy_core::state::InputNorm;
use serde::Serialize;

use crate::env::{episode_rng, evaluate, SceneGenerator};
use crate::export::{to_model, ExportMeta};
use crate::model_file::with_policy;
use crate::nn::mlp::{Head, Mlp};
use crate::noise::{NoiseDist, NoiseSource};
use crate::pool::in_pool;
use crate::train::target::{dr_targets, DrContext, Robust};
use crate::train::{Algo, NoiseAtoms, TrainConfig, Trainer};

/// The measured figures.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// DQN env steps per second, one gradient step of batch 32 each, one core.
    pub dqn_steps_per_second: f64,
    /// DR-target next-state evaluations per second at N = 1e4, all cores.
    pub dr_target_evals_per_second: f64,
    /// Milliseconds per DR target batch of 32 x 1e4.
    pub dr_target_ms_per_step: f64,
    /// Seconds for the evaluation workload, f32, all cores.
    pub eval_seconds: f64,
    /// Episodes in the evaluation workload.
    pub eval_episodes: usize,
    /// Policy steps those episodes took (they end at the first terminal state).
    pub eval_policy_steps: f64,
    /// Seconds 1e5 full 50-step episodes (5e6 policy steps) take at the measured rate.
    pub eval_seconds_full_episodes: f64,
    /// Fitted recipe (the `wdrq train` default): milliseconds per gradient step, all cores.
    pub fitted_ms_per_step: f64,
    /// Fitted recipe: gradient steps per second, all cores.
    pub fitted_steps_per_second: f64,
    /// Fitted recipe: next states valued per second (states x 8 moves x atoms, per network).
    pub fitted_next_states_per_second: f64,
    /// Worker threads available.
    pub threads: usize,
    /// The machine measured (so a report read elsewhere, e.g. beside its peers, names it).
    pub machine: crate::reproduce::Machine,
    /// Single-thread sgemm rates through the trainer's GEMM wrapper.
    pub gemm: gemm::GemmReport,
    /// The DQN step's arithmetic rate, GFLOP/s on its one core.
    pub dqn_gflops: f64,
    /// The DR target's arithmetic rate per thread, GFLOP/s.
    pub dr_target_gflops_per_thread: f64,
}

/// The default fitted recipe's cost a step: `(ms per step, steps/s, next states/s)`.
fn fitted_throughput(scale: f64) -> Result<(f64, f64, f64), String> {
    let steps = (60.0 * scale).max(10.0) as u64;
    let mut config = crate::fitted::FittedConfig::recipe(steps + 5);
    config.validate_every = 0;
    let samples = NoiseDist::Gaussian { cov: 0.15 }
        .generate(10_000, 1)
        .map_err(|e| e.to_string())?;
    let rows = (config.batch * policy_core::actions::MOVE_ACTIONS * config.atoms) as f64;
    let mut trainer = crate::fitted::FittedTrainer::new(
        config,
        SceneGenerator::Authors,
        samples,
        NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 }),
    )
    .map_err(|e| e.to_string())?;
    for _ in 0..5 {
        trainer.step().map_err(|e| e.to_string())?;
    }
    let started = Instant::now();
    for _ in 0..steps {
        trainer.step().map_err(|e| e.to_string())?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let per_second = steps as f64 / seconds;
    Ok((1e3 / per_second, per_second, per_second * rows))
}

fn dqn_steps_per_second(scale: f64) -> Result<f64, String> {
    let mut config = TrainConfig::paper(Algo::Dqn);
    let steps = (20_000.0 * scale).max(2_000.0) as u64;
    config.steps = steps + 1_000;
    config.warmup = 1_000;
    let samples = NoiseDist::Gaussian { cov: 0.15 }
        .generate(10_000, 1)
        .map_err(|e| e.to_string())?;
    let mut trainer = Trainer::new(
        config,
        SceneGenerator::Authors,
        samples,
        NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 }),
    )
    .map_err(|e| e.to_string())?;
    for _ in 0..1_000 {
        trainer.step().map_err(|e| e.to_string())?;
    }
    let started = Instant::now();
    for _ in 0..steps {
        trainer.step().map_err(|e| e.to_string())?;
    }
    Ok(steps as f64 / started.elapsed().as_secs_f64())
}

fn dr_target_throughput(scale: f64) -> Result<(f64, f64), String> {
    let net = Mlp::default_arch(Head::Plain, 3);
    let mut rng = episode_rng(5, 0);
    let samples = NoiseDist::Gaussian { cov: 0.15 }
        .generate(10_000, 2)
        .map_err(|e| e.to_string())?;
    let atoms = NoiseAtoms::uniform(&samples.samples);
    let generator = SceneGenerator::Authors;
    let batch = workload::random_batch(&generator, &mut rng, 32)?;
    let norm = InputNorm::<8>::for_bounds(&Scene::<2>::paper_default().bounds)
        .map_err(|e| e.to_string())?;
    let config = TrainConfig::paper(Algo::DrDqn);
    let ctx = DrContext {
        atoms: &atoms,
        robust: Robust::Lipschitz {
            penalty: 0.3,
            l_h: 4.5,
        },
        gamma: 0.9,
        dynamics: &config.dynamics,
        reward: &config.reward,
        norm: &norm,
        generator: &generator,
    };
    let mut out = vec![0.0; 32];
    dr_targets(&net, &batch, &ctx, &mut out).map_err(|e| e.to_string())?;
    let reps = (10.0 * scale).max(2.0) as usize;
    let started = Instant::now();
    for _ in 0..reps {
        dr_targets(&net, &batch, &ctx, &mut out).map_err(|e| e.to_string())?;
    }
    let secs = started.elapsed().as_secs_f64();
    let evals = (reps * 32 * atoms.points.len()) as f64;
    Ok((evals / secs, secs / reps as f64 * 1e3))
}

fn eval_seconds(scale: f64) -> Result<(f64, usize, f64), String> {
    let net = Mlp::default_arch(Head::Plain, 4);
    let norm = InputNorm::<8>::for_bounds(&Scene::<2>::paper_default().bounds)
        .map_err(|e| e.to_string())?;
    let config = TrainConfig::paper(Algo::Dqn);
    let meta = ExportMeta {
        algorithm: policy_core::model::Algorithm::Placeholder,
        epsilon: 0.0,
        gamma: 0.9,
        seed: 4,
        steps: 0,
        label: "bench".into(),
        scene: Scene::<2>::paper_default().to_spec(),
        reward: config.reward,
        dynamics: config.dynamics,
    };
    let bytes = to_model(&net, &norm, &meta)
        .map_err(|e| e.to_string())?
        .encode()
        .map_err(|e| e.to_string())?;
    let episodes = ((100_000.0 * scale) as usize).max(1_000);
    let noise = NoiseSource::Dist(NoiseDist::Gaussian { cov: 0.15 });
    let started = Instant::now();
    let report = with_policy(&bytes, |policy| {
        evaluate(
            policy,
            episodes,
            &SceneGenerator::Authors,
            &noise,
            &config.reward,
            &config.dynamics,
            9,
        )
    })?
    .map_err(|e| e.to_string())?;
    Ok((
        started.elapsed().as_secs_f64(),
        episodes,
        report.mean_steps * episodes as f64,
    ))
}

/// Largest workload scale: 1000x the README's workloads is already days of measurement.
pub const MAX_SCALE: f64 = 1000.0;

/// Refuses a workload scale outside (0, [`MAX_SCALE`]].
pub fn check_scale(scale: f64) -> Result<(), String> {
    if scale.is_finite() && scale > 0.0 && scale <= MAX_SCALE {
        Ok(())
    } else {
        Err(format!(
            "--scale must be a number in (0, {MAX_SCALE}], got {scale}"
        ))
    }
}

/// Every figure of [`BenchReport`] at workload scale `scale` (1: the README's workloads).
pub fn measure(scale: f64) -> Result<BenchReport, String> {
    check_scale(scale)?;
    let gemm = gemm::measure(scale);
    let dqn = in_pool(Some(1), || dqn_steps_per_second(scale))??;
    let (dr, dr_ms) = dr_target_throughput(scale)?;
    let (eval, episodes, policy_steps) = eval_seconds(scale)?;
    let full = eval / policy_steps.max(1.0) * 5e6;
    let (fitted_ms, fitted_rate, fitted_rows) = fitted_throughput(scale)?;
    Ok(BenchReport {
        fitted_ms_per_step: fitted_ms,
        fitted_steps_per_second: fitted_rate,
        fitted_next_states_per_second: fitted_rows,
        dqn_steps_per_second: dqn,
        dr_target_evals_per_second: dr,
        dr_target_ms_per_step: dr_ms,
        eval_seconds: eval,
        eval_episodes: episodes,
        eval_policy_steps: policy_steps,
        eval_seconds_full_episodes: full,
        threads: rayon::current_num_threads(),
        machine: crate::reproduce::Machine::this(),
        dqn_gflops: dqn * gemm::dqn_step_flops(32) / 1e9,
        dr_target_gflops_per_thread: dr * gemm::forward_row_flops()
            / rayon::current_num_threads().max(1) as f64
            / 1e9,
        gemm,
    })
}
