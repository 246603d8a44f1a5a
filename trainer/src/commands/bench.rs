//! `wdrq bench`: the trainer's throughput figures, measured in this process.

use std::time::Instant;

use policy_core::scene::Scene;
use policy_core::state::InputNorm;
use serde::Serialize;

use super::common::{eval_noise_cov, CliResult};
use crate::cli::BenchArgs;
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
    pub gemm: super::bench_gemm::GemmReport,
    /// The DQN step's arithmetic rate, GFLOP/s on its one core.
    pub dqn_gflops: f64,
    /// The DR target's arithmetic rate per thread, GFLOP/s.
    pub dr_target_gflops_per_thread: f64,
}

/// The default fitted recipe's cost a step: `(ms per step, steps/s, next states/s)`.
fn fitted_throughput(scale: f64) -> CliResult<(f64, f64, f64)> {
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

fn dqn_steps_per_second(scale: f64) -> CliResult<f64> {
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

fn dr_target_throughput(scale: f64) -> CliResult<(f64, f64)> {
    let net = Mlp::default_arch(Head::Plain, 3);
    let mut rng = episode_rng(5, 0);
    let samples = NoiseDist::Gaussian { cov: 0.15 }
        .generate(10_000, 2)
        .map_err(|e| e.to_string())?;
    let atoms = NoiseAtoms::uniform(&samples.samples);
    let generator = SceneGenerator::Authors;
    let batch = super::bench_workload::random_batch(&generator, &mut rng, 32)?;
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

fn eval_seconds(scale: f64) -> CliResult<(f64, usize, f64)> {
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
    let noise = eval_noise_cov(0.15)?;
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

/// Runs `wdrq bench --dual`.
fn run_dual(a: &BenchArgs) -> CliResult<()> {
    let cost = super::bench_dual::step_cost(a.scale)?;
    let growth = super::bench_dual::candidate_growth(a.dual_model.as_deref())?;
    if a.json {
        let v = serde_json::json!({ "step_cost": cost, "candidate_sets": growth });
        println!(
            "{}",
            serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "DRDQN learning step at K = {} atoms: Lipschitz {:.2} ms, dual {:.2} ms, ratio {:.2} (target <= 3)",
        cost.atoms, cost.lipschitz_ms, cost.dual_ms, cost.ratio
    );
    println!(
        "dual target of 256 transitions, eps 0.067 + transport, {}:",
        a.dual_model
            .as_ref()
            .map_or("untrained network".to_string(), |p| p.display().to_string())
    );
    println!("  candidate set | mean gap | mean drop vs previous | max drop | ms/batch");
    for r in &growth {
        println!(
            "  {} | {:.5} | {:.5} | {:.5} | {:.1}",
            r.set, r.mean_gap, r.mean_drop_vs_previous, r.max_drop_vs_previous, r.ms_per_batch
        );
    }
    Ok(())
}

/// Runs `wdrq bench`.
pub fn run(a: &BenchArgs) -> CliResult<()> {
    // 1000x the README's workloads is already days of measurement.
    if !a.scale.is_finite() || a.scale <= 0.0 || a.scale > 1000.0 {
        return Err(format!(
            "--scale must be a number in (0, 1000], got {}",
            a.scale
        ));
    }
    if a.dual {
        return run_dual(a);
    }
    let gemm = super::bench_gemm::measure(a.scale);
    let dqn = in_pool(Some(1), || dqn_steps_per_second(a.scale))??;
    let (dr, dr_ms) = dr_target_throughput(a.scale)?;
    let (eval, episodes, policy_steps) = eval_seconds(a.scale)?;
    let full = eval / policy_steps.max(1.0) * 5e6;
    let (fitted_ms, fitted_rate, fitted_rows) = fitted_throughput(a.scale)?;
    let report = BenchReport {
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
        dqn_gflops: dqn * super::bench_gemm::dqn_step_flops(32) / 1e9,
        dr_target_gflops_per_thread: dr * super::bench_gemm::forward_row_flops()
            / rayon::current_num_threads().max(1) as f64
            / 1e9,
        gemm,
    };
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?
        );
    } else {
        let peak = report.gemm.peak_gflops;
        println!(
            "sgemm, 1 thread, through the trainer's GEMM wrapper (best of 5): {peak:.1} GFLOP/s on {n}^3",
            n = report.gemm.peak_size
        );
        for s in &report.gemm.shapes {
            let (m, k, n) = s.mkn;
            println!(
                "  {:<44} m,k,n = {m},{k},{n}: {:>5.1} GFLOP/s ({:>3.0}% of the square's)",
                s.what,
                s.gflops,
                100.0 * s.gflops / peak
            );
        }
        println!(
            "DQN training (1 core, batch 32, 1 gradient step per env step): {dqn:.0} env steps/s \
             (target >= 10000); {:.1} GFLOP/s, {:.0}% of the sgemm peak",
            report.dqn_gflops,
            100.0 * report.dqn_gflops / peak
        );
        println!(
            "DR target (N = 1e4, batch 32, {} threads): {dr:.3e} next-state evals/s, {dr_ms:.1} ms a step \
             (target >= 4e6/s); {:.1} GFLOP/s a thread, {:.0}% of the sgemm peak",
            report.threads,
            report.dr_target_gflops_per_thread,
            100.0 * report.dr_target_gflops_per_thread / peak
        );
        println!(
            "eval ({episodes} episodes, {policy_steps:.0} policy steps, f32, {} threads): {eval:.2} s; \
             1e5 full 50-step episodes at this rate: {full:.2} s (target <= 5 s)",
            report.threads
        );
        println!(
            "fitted recipe (wdrq train default, {} threads): {fitted_ms:.1} ms a step, \
             {fitted_rate:.1} steps/s, {fitted_rows:.3e} next states valued/s (double-Q: twice \
             that many network rows)",
            report.threads
        );
    }
    Ok(())
}
