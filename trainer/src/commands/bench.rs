//! `wdrq bench`: runs [`crate::bench`]'s measurements and prints them.

use crate::bench::{dual, measure};
use crate::cli::BenchArgs;

use crate::CliResult;

/// Runs `wdrq bench --dual`.
fn run_dual(a: &BenchArgs) -> CliResult<()> {
    let cost = dual::step_cost(a.scale)?;
    let growth = dual::candidate_growth(a.dual_model.as_deref())?;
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
    if a.dual {
        return run_dual(a);
    }
    let report = measure(a.scale)?;
    let (dqn, dr, dr_ms) = (
        report.dqn_steps_per_second,
        report.dr_target_evals_per_second,
        report.dr_target_ms_per_step,
    );
    let (eval, episodes, policy_steps, full) = (
        report.eval_seconds,
        report.eval_episodes,
        report.eval_policy_steps,
        report.eval_seconds_full_episodes,
    );
    let (fitted_ms, fitted_rate, fitted_rows) = (
        report.fitted_ms_per_step,
        report.fitted_steps_per_second,
        report.fitted_next_states_per_second,
    );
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
