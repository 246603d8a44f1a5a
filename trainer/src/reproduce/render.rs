//! Markdown from `results.json`: the study's `tables.md` and the project's `docs/RESULTS.md`.
//!
//! Every number printed here is read from [`Results`]; the paper's numbers are the constants
//! below, transcribed from its Tables I and II.

use std::fmt::Write as _;

use super::provenance::{command_line, PathBase};
use super::results::{gaussian_label, ModelResult, Results};

/// The paper's Table I (total reward mean, std) at Sigma 0, 0.15, 0.3 for its three rows.
pub const PAPER_REWARD: [(&str, [(f64, f64); 3]); 3] = [
    ("dqn", [(0.636, 0.545), (0.662, 0.514), (0.627, 0.573)]),
    ("drdqn-0", [(0.850, 0.334), (0.811, 0.401), (0.749, 0.510)]),
    (
        "drdqn-0.067",
        [(0.829, 0.356), (0.811, 0.387), (0.756, 0.489)],
    ),
];

/// The paper's Table II: (reached, collided, wandered) in % at Sigma 0, 0.15, 0.3.
pub const PAPER_OUTCOMES: [(&str, [[f64; 3]; 3]); 3] = [
    (
        "dqn",
        [[76.7, 1.5, 21.7], [82.2, 6.6, 13.9], [81.4, 6.9, 11.9]],
    ),
    (
        "drdqn-0",
        [[97.9, 0.7, 1.3], [96.4, 3.1, 0.3], [93.1, 6.5, 0.2]],
    ),
    (
        "drdqn-0.067",
        [[95.3, 0.5, 4.1], [95.7, 2.4, 1.8], [93.0, 5.5, 1.4]],
    ),
];

fn pct(x: f64) -> String {
    format!("{:.1}%", 100.0 * x)
}

fn paper_rewards(row: &str) -> Option<&'static [(f64, f64); 3]> {
    PAPER_REWARD.iter().find(|(r, _)| *r == row).map(|(_, v)| v)
}

fn paper_outcomes(row: &str) -> Option<&'static [[f64; 3]; 3]> {
    PAPER_OUTCOMES
        .iter()
        .find(|(r, _)| *r == row)
        .map(|(_, v)| v)
}

fn eps_cell(m: &ModelResult) -> String {
    if m.algo == "dqn" || m.algo == "authors-dqn" {
        "N/A".into()
    } else {
        format!("{:.4}", m.epsilon)
    }
}

/// Table I beside the paper: total reward mean and std per Gaussian covariance.
fn reward_table(r: &Results, out: &mut String) {
    let covs = &r.spec.paper_covs;
    let _ = write!(out, "| Model | eps |");
    for c in covs {
        let _ = write!(
            out,
            " {} mean | {} std |",
            gaussian_label(*c),
            gaussian_label(*c)
        );
    }
    out.push('\n');
    out.push_str(&"|---".repeat(2 + 2 * covs.len()));
    out.push_str("|\n");
    for m in &r.models {
        let _ = write!(out, "| {} | {} |", m.label, eps_cell(m));
        for c in covs {
            match m.eval(&gaussian_label(*c)) {
                Some(e) => {
                    let _ = write!(out, " {:.3} | {:.3} |", e.reward_mean, e.reward_std);
                }
                None => out.push_str(" - | - |"),
            }
        }
        out.push('\n');
        if let Some(paper) = m.paper_row.as_deref().and_then(paper_rewards) {
            let _ = write!(
                out,
                "| *paper: {}* | |",
                m.paper_row.as_deref().unwrap_or("")
            );
            for (mean, std) in paper {
                let _ = write!(out, " *{mean:.3}* | *{std:.3}* |");
            }
            out.push('\n');
        }
    }
    if r.models.iter().any(|m| m.algo.starts_with("authors")) {
        out.push_str(
            "\nEach row's reward is its model file's own reward: the authors' networks carry the \
             reward they were trained with (the paper's constants times 0.1, goal tanh at 0.95 \
             R_goal), so their totals are about a tenth of the others'; Table II compares the \
             outcomes directly.\n",
        );
    }
}

/// Table II beside the paper: reached / collided / wandered per Gaussian covariance.
fn outcome_table(r: &Results, out: &mut String) {
    let covs = &r.spec.paper_covs;
    let _ = write!(out, "| Model | eps |");
    for what in ["reached", "collided", "wandered"] {
        for c in covs {
            let _ = write!(out, " {what} {} |", gaussian_label(*c));
        }
    }
    out.push('\n');
    out.push_str(&"|---".repeat(2 + 3 * covs.len()));
    out.push_str("|\n");
    for m in &r.models {
        let _ = write!(out, "| {} | {} |", m.label, eps_cell(m));
        for k in 0..3 {
            for c in covs {
                match m.eval(&gaussian_label(*c)) {
                    Some(e) => {
                        let v = [e.reached, e.collided, e.wandered][k];
                        let _ = write!(out, " {} |", pct(v));
                    }
                    None => out.push_str(" - |"),
                }
            }
        }
        out.push('\n');
        if let Some(paper) = m.paper_row.as_deref().and_then(paper_outcomes) {
            let _ = write!(
                out,
                "| *paper: {}* | |",
                m.paper_row.as_deref().unwrap_or("")
            );
            for k in 0..3 {
                for col in paper {
                    let _ = write!(out, " *{:.1}%* |", col[k]);
                }
            }
            out.push('\n');
        }
    }
}

/// Robustness: reached / collided under non-Gaussian noise of the same covariance.
fn robustness_table(r: &Results, out: &mut String) {
    let cols = &r.spec.robustness;
    let _ = write!(out, "| Model |");
    for c in cols {
        let _ = write!(out, " {} reached / collided |", c.label);
    }
    out.push('\n');
    out.push_str(&"|---".repeat(1 + cols.len()));
    out.push_str("|\n");
    for m in &r.models {
        let _ = write!(out, "| {} |", m.label);
        for c in cols {
            match m.eval(&c.label) {
                Some(e) => {
                    let _ = write!(out, " {} / {} |", pct(e.reached), pct(e.collided));
                }
                None => out.push_str(" - |"),
            }
        }
        out.push('\n');
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// How each DRDQN row was made and the robust cost it led to.
fn drdqn_table(r: &Results, out: &mut String) {
    out.push_str(
        "| Model | target | Lipschitz method | radius rule | eps | final L_h | final eps*L_h \
         (subtracted by the Lipschitz target only) | late robust gap | late lambda* (dual) | \
         steps | train s |\n",
    );
    out.push_str(&"|---".repeat(11));
    out.push_str("|\n");
    for m in r.models.iter().filter(|m| m.algo == "drdqn") {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.4} | {} | {} | {} | {} | {} | {:.0} |",
            m.label,
            m.dr_target.as_deref().unwrap_or("-"),
            m.lipschitz_method.as_deref().unwrap_or("-"),
            m.radius_rule.as_deref().unwrap_or("-"),
            m.epsilon,
            opt(m.final_l_h, 3),
            opt(m.final_penalty, 4),
            opt(m.late_robust_gap, 4),
            if m.dr_target.as_deref() == Some("dual") {
                opt(m.late_lambda, 3)
            } else {
                "n/a".into()
            },
            m.steps,
            m.train_seconds
        );
    }
}

fn oracle_tables(r: &Results, out: &mut String) {
    let Some(o) = &r.oracle else {
        out.push_str("The oracle was not run.\n");
        return;
    };
    let _ = writeln!(
        out,
        "Value iteration on a {} m grid with the true noise ({}) on {} generated scenes, {} \
         episodes each, every policy on the same starts and noise draws ({:.0} s):\n",
        o.grid, o.noise, o.scenes, o.episodes_per_scene, o.seconds
    );
    out.push_str("| Policy | reached | collided | wandered | mean return | gap to oracle (pp) |\n");
    out.push_str("|---|---|---|---|---|---|\n");
    for row in &o.rows {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {:.3} | {:.1} |",
            row.label,
            pct(row.reached),
            pct(row.collided),
            pct(row.wandered),
            row.mean_return,
            row.gap_pp
        );
    }
    let _ = writeln!(
        out,
        "\nThe optimal policy on the paper's fixed scene when a constant cost is subtracted every \
         step (value iteration, {} m grid, {} episodes), the flat cost the Lipschitz target adds:\n",
        o.flat_cost_grid, o.flat_cost_episodes
    );
    out.push_str("| flat cost a step | reached | collided | wandered |\n|---|---|---|---|\n");
    for f in &o.flat_cost {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} |",
            f.cost as f32,
            pct(f.reached),
            pct(f.collided),
            pct(f.wandered)
        );
    }
}

/// The study's `tables.md`.
pub fn tables_md(r: &Results) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# wdrq reproduce --preset {}\n\n{} evaluation episodes per cell, the same episodes for \
         every model (seed {}). Paper rows in italics.\n",
        r.spec.preset.name(),
        r.spec.eval_episodes,
        r.spec.eval_seed
    );
    out.push_str("## Table I: total reward\n\n");
    reward_table(r, &mut out);
    out.push_str("\n## Table II: outcomes\n\n");
    outcome_table(r, &mut out);
    out.push_str(
        "\n## Robustness: non-Gaussian noise with covariance 0.15 I (and Gaussian 0.3)\n\n",
    );
    robustness_table(r, &mut out);
    out.push_str("\n## DRDQN rows: how each was made\n\n");
    drdqn_table(r, &mut out);
    out.push_str("\n## Intervals and significance\n\n");
    super::intervals::intervals_md(r, &mut out);
    out.push_str("\n## Oracle\n\n");
    oracle_tables(r, &mut out);
    out
}

fn model<'a>(r: &'a Results, id: &str) -> Option<&'a ModelResult> {
    r.models.iter().find(|m| m.is(id))
}

/// Measured statements for the discussion, each built from the results.
fn discussion(r: &Results, out: &mut String) {
    let at = |id: &str, col: &str| model(r, id).and_then(|m| m.eval(col).cloned());
    let s15 = gaussian_label(0.15);
    let s30 = gaussian_label(0.3);
    if let Some(e) = at("dqn", &s15) {
        let _ = writeln!(
            out,
            "- **DQN** reaches the goal in {} of episodes at Sigma 0.15 (paper 82.2%) after {} \
             training steps (paper 1e7).",
            pct(e.reached),
            model(r, "dqn").map_or(0, |m| m.steps)
        );
    }
    if let Some(e) = at("drdqn-eps0", &s15) {
        let _ = writeln!(
            out,
            "- **DRDQN at eps 0** (the sample-average target) reaches {} at Sigma 0.15 (paper \
             96.4%).",
            pct(e.reached)
        );
    }
    for id in ["drdqn-lipschitz-lipsdp", "drdqn-lipschitz-naivepos"] {
        if let (Some(m), Some(e)) = (model(r, id), at(id, &s15)) {
            let _ = writeln!(
                out,
                "- **{}**: final flat cost eps*L_h = {} a step (L_h = {}); it reaches {} and \
                 collides in {} at Sigma 0.15 (paper's eps 0.067 row: 95.7% / 2.4%).",
                m.label,
                opt(m.final_penalty, 3),
                opt(m.final_l_h, 2),
                pct(e.reached),
                pct(e.collided)
            );
        }
    }
    if let Some(o) = &r.oracle {
        if let (Some(first), Some(last)) = (o.flat_cost.first(), o.flat_cost.last()) {
            let costs: Vec<String> = o
                .flat_cost
                .iter()
                .map(|f| format!("{}", f.cost as f32))
                .collect();
            let reached: Vec<String> = o.flat_cost.iter().map(|f| pct(f.reached)).collect();
            let _ = write!(
                out,
                "- **Flat cost a step, the Lipschitz target's shape**: the penalty eps*L_h is one \
                 constant per target period, the same for every state and action. The oracle \
                 shows what a flat cost does to the *optimal* policy on the paper scene: at {} a \
                 step it reaches the goal in {} of episodes.",
                costs.join(", "),
                reached.join(", ")
            );
            if last.cost > first.cost && last.collided > first.collided + 0.1 {
                out.push_str(
                    " Past a point, crashing early beats a long, costly route. With the paper's \
                     constants eps * L_r = 0.067 * 5 = 0.335 before the network's term is added.",
                );
            }
            out.push('\n');
        }
    }
    if let (Some(m), Some(e15), Some(e0)) = (
        model(r, "drdqn-dual"),
        at("drdqn-dual", &s15),
        at("drdqn-eps0", &s30),
    ) {
        let e30 = at("drdqn-dual", &s30);
        let _ = writeln!(
            out,
            "- **The Wasserstein dual target** at the same eps has a state-dependent robust gap \
             (late mean {} a step, lambda* {}) instead of a flat cost; it reaches {} and collides \
             in {} at Sigma 0.15. At Sigma 0.3 it collides in {} against {} for eps 0.",
            opt(m.late_robust_gap, 3),
            opt(m.late_lambda, 2),
            pct(e15.reached),
            pct(e15.collided),
            e30.map_or_else(|| "-".into(), |e| pct(e.collided)),
            pct(e0.collided)
        );
    }
    if let (Some(dual), Some(zero)) = (model(r, "drdqn-dual"), model(r, "drdqn-eps0")) {
        let mut checks = Vec::new();
        for col in [s30.as_str(), "Laplace 0.15", "drift 0.15, bias (0.1, -0.1)"] {
            if let (Some(d), Some(z)) = (dual.eval(col), zero.eval(col)) {
                checks.push(format!(
                    "{col}: {} vs {} ({})",
                    pct(d.collided),
                    pct(z.collided),
                    if d.collided <= z.collided {
                        "met"
                    } else {
                        "not met"
                    }
                ));
            }
        }
        if let (Some(d15), Some(z15)) = (dual.eval(&s15), zero.eval(&s15)) {
            let met = d15.reached >= 0.96;
            let _ = write!(
                out,
                "- **Issue 7's goals for the dual target**: collide no more than eps 0 under \
                 heavier or shifted noise — {}; reach the goal in at least 96% of episodes at \
                 Sigma 0.15 — {} ({}).",
                checks.join("; "),
                pct(d15.reached),
                if met { "met" } else { "not met" },
            );
            if !met && r.spec.preset != super::preset::Preset::Paper {
                let _ = write!(
                    out,
                    " This preset trains far fewer steps than the paper (eps 0 itself reaches \
                     {} and wanders in {}).",
                    pct(z15.reached),
                    pct(z15.wandered)
                );
            }
            out.push('\n');
        }
    }
    for (id, what) in [
        ("fitted", "The fitted recipe (the `wdrq train` default)"),
        (
            "authors-drdqn-eps0.067",
            "The authors' published eps 0.067 network",
        ),
    ] {
        if let (Some(e15), Some(e30)) = (at(id, &s15), at(id, &s30)) {
            let _ = writeln!(
                out,
                "- **{what}** reaches {} and collides in {} at Sigma 0.15, {} / {} at Sigma 0.3 \
                 (the same episodes as every row).",
                pct(e15.reached),
                pct(e15.collided),
                pct(e30.reached),
                pct(e30.collided)
            );
        }
    }
    if let Some(o) = &r.oracle {
        if let Some(best) = o
            .rows
            .iter()
            .skip(1)
            .min_by(|a, b| a.gap_pp.total_cmp(&b.gap_pp))
        {
            let _ = writeln!(
                out,
                "- **Against the oracle**, the closest learned policy is {} at {:.1} percentage \
                 points below the oracle's goal rate.",
                best.label, best.gap_pp
            );
        }
    }
}

/// `docs/RESULTS.md`: provenance (its paths shown against `base`), tables, figures and the
/// measured discussion.
pub fn results_md(r: &Results, figure_prefix: &str, base: &PathBase) -> String {
    let mut out = String::new();
    out.push_str(
        "# Results\n\n<!-- Generated by `wdrq report` from results.json. Do not edit by hand. -->\n\n",
    );
    let _ = writeln!(
        out,
        "- Command: {}\n- Preset: `{}` ({} evaluation episodes per cell)\n- Finished: {}\n\
         - Wall time of the finishing invocation: {:.0} s; training time of the models (the \
         invocations that finished them): {:.0} s\n\
         - Machine: {} logical cores, {}, {}\n",
        command_line(&r.command, base),
        r.spec.preset.name(),
        r.spec.eval_episodes,
        r.finished_utc,
        r.wall_seconds,
        r.train_seconds_total,
        r.machine.cores,
        r.machine.cpu_model,
        r.machine.os
    );
    if r.spec.preset != super::preset::Preset::Paper {
        out.push_str(
            "This is not the `paper` preset: models are trained for far fewer steps than the \
             paper's 1e7 (DQN) and 2.4e5 (DRDQN), so compare the ordering of the rows more than \
             their absolute values. The exact per-model commands are in results.json.\n\n",
        );
    }
    for n in &r.notes {
        let _ = writeln!(out, "- Note: {n}");
    }
    if !r.notes.is_empty() {
        out.push('\n');
    }
    out.push_str("## Discussion (numbers from this run)\n\n");
    discussion(r, &mut out);
    out.push('\n');
    // The tables without tables.md's own title.
    for line in tables_md(r).lines().skip(1) {
        out.push_str(line);
        out.push('\n');
    }
    if !r.figures.is_empty() {
        out.push_str("\n## Figures\n\n");
        for f in r.figures.iter().filter(|f| f.ends_with(".png")) {
            let _ = writeln!(out, "![{f}]({figure_prefix}{f})\n");
        }
    }
    out
}
