//! `wdrq train`: runs [`crate::training`] and prints its summary.

use std::ops::ControlFlow;

use crate::cli::TrainArgs;
use crate::train::DrTarget;
use crate::training::fitted::FittedSummary;
use crate::training::{run_with, Finished, TrainSummary};
use crate::CliResult;

/// Runs `wdrq train`: the fitted recipe by default, the paper's with `--recipe paper`.
pub fn run(a: &TrainArgs) -> CliResult<()> {
    let finished = run_with(a, &mut |_| ControlFlow::Continue(()))?;
    if a.json {
        println!("{}", finished.to_json()?);
    } else {
        match &finished {
            Finished::Paper(s) => print_paper(s),
            Finished::Fitted(s) => print_fitted(s),
        }
    }
    Ok(())
}

fn print_paper(s: &TrainSummary) {
    println!(
        "trained {} for {} steps in {:.1} s -> {}",
        s.algo,
        s.steps,
        s.train_seconds,
        s.model.display()
    );
    if let (Some(p), Some(l)) = (s.final_penalty, s.final_l_h) {
        match (s.config.dr_target, s.log.dr.last()) {
            (DrTarget::Dual, Some(d)) => println!(
                "  dual target: epsilon {:.4}, robust gap {:.4} a step (batch max {:.4}), lambda* {:.3}; \
                 the Lipschitz penalty would be {p:.4} (L_h {l:.3})",
                s.epsilon, d.robust_gap, d.robust_gap_max, d.mean_lambda
            ),
            _ => println!(
                "  epsilon {:.4}, L_h {:.3}, penalty eps*L_h {:.4} per step",
                s.epsilon, l, p
            ),
        }
    }
    println!(
        "  training goal rate (last windows): {:.3}",
        s.recent_train_goal_rate
    );
    if let Some(e) = &s.eval {
        super::eval::print_report(e);
    }
}

/// Prints the summary of a fitted run the way `wdrq train` does.
fn print_fitted(s: &FittedSummary) {
    println!(
        "trained drdqn (fitted recipe) for {} steps in {:.1} s -> {}",
        s.steps,
        s.train_seconds,
        s.model.display()
    );
    println!(
        "  epsilon {:.4} (target radius {:.4} around {} atoms)",
        s.epsilon, s.target_radius, s.config.atoms
    );
    if let Some(v) = &s.selected {
        println!(
            "  selected: {} network at step {} (validation: reached {:.4}, collided {:.4})",
            v.net, v.step, v.reached, v.collided
        );
    }
    if let Some(e) = &s.eval {
        super::eval::print_report(e);
    }
}
