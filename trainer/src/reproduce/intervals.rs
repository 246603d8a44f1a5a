//! The results' uncertainty, in Markdown: each rate's Wilson interval over episodes, the mean
//! and 95% interval across training seeds, and which differences from the `wdrq train`
//! default are significant.

use std::fmt::Write as _;

use super::results::{gaussian_label, ModelResult, Results};
use super::stats::{mean_ci, proportions_differ, welch_differs, wilson};

/// The row the others are compared with: the `wdrq train` default.
const REFERENCE: &str = "fitted";

/// Rows of one preset model over its seeds (one row for a one-seed study or an imported net).
struct Unit<'a> {
    id: String,
    label: String,
    rows: Vec<&'a ModelResult>,
}

fn units(r: &Results) -> Vec<Unit<'_>> {
    let mut out: Vec<Unit<'_>> = Vec::new();
    for m in &r.models {
        let id = m.group.clone().unwrap_or_else(|| m.id.clone());
        match out.iter_mut().find(|u| u.id == id) {
            Some(u) => u.rows.push(m),
            None => out.push(Unit {
                label: match &m.group {
                    Some(_) => r
                        .spec
                        .models
                        .iter()
                        .find(|s| s.id == id)
                        .map_or_else(|| id.clone(), |s| s.label.clone()),
                    None => m.label.clone(),
                },
                id,
                rows: vec![m],
            }),
        }
    }
    out
}

/// (reached, collided) counts and episodes of each row of `u` in column `col`.
fn counts(u: &Unit<'_>, col: &str) -> Vec<(usize, usize, usize)> {
    u.rows
        .iter()
        .filter_map(|m| m.eval(col))
        .map(|e| (e.reached_count, e.collided_count, e.episodes))
        .collect()
}

fn pct_interval(k: usize, n: usize) -> String {
    let (lo, hi) = wilson(k, n);
    format!(
        "{:.1}% [{:.1}, {:.1}]",
        100.0 * k as f64 / n.max(1) as f64,
        100.0 * lo,
        100.0 * hi
    )
}

fn mean_cell(values: &[f64]) -> String {
    let (m, h) = mean_ci(values);
    if h.is_finite() {
        format!("{:.1} +- {:.1}%", 100.0 * m, 100.0 * h)
    } else {
        format!("{:.1}%", 100.0 * m)
    }
}

/// The section: Wilson intervals at Sigma 0.15, the seeds table when a model has several
/// seeds, and the significance of each model's difference from the default recipe.
pub fn intervals_md(r: &Results, out: &mut String) {
    let col = gaussian_label(0.15);
    let units = units(r);
    out.push_str(&format!(
        "Rates at {col} with their 95% Wilson intervals over the {} episodes of each row.\n\n",
        r.spec.eval_episodes
    ));
    out.push_str("| Model | reached | collided |\n|---|---|---|\n");
    for m in &r.models {
        if let Some(e) = m.eval(&col) {
            let _ = writeln!(
                out,
                "| {} | {} | {} |",
                m.label,
                pct_interval(e.reached_count, e.episodes),
                pct_interval(e.collided_count, e.episodes)
            );
        }
    }
    if units.iter().any(|u| u.rows.len() > 1) {
        let _ = writeln!(
            out,
            "\nAcross training seeds at {col}: mean +- the half-width of the 95% Student-t \
             interval over seeds.\n\n| Model | seeds | reached | collided |\n|---|---|---|---|"
        );
        for u in units.iter().filter(|u| u.rows.len() > 1) {
            let c = counts(u, &col);
            let rate = |f: fn(&(usize, usize, usize)) -> usize| -> Vec<f64> {
                c.iter().map(|x| f(x) as f64 / x.2.max(1) as f64).collect()
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                u.label,
                u.rows.len(),
                mean_cell(&rate(|x| x.0)),
                mean_cell(&rate(|x| x.1))
            );
        }
    }
    let Some(reference) = units.iter().find(|u| u.id == REFERENCE) else {
        return;
    };
    let _ = writeln!(
        out,
        "\nDifferences from `{}` at {col} at the 5% level: Welch's t-test over seeds where both \
         sides have two or more, else the two-proportion z-test over episodes (which ignores \
         seed-to-seed spread).\n\n| Model | reached | collided |\n|---|---|---|",
        reference.label
    );
    let ref_counts = counts(reference, &col);
    for u in units.iter().filter(|u| u.id != REFERENCE) {
        let c = counts(u, &col);
        let verdict = |pick: fn(&(usize, usize, usize)) -> usize| -> &'static str {
            let rates = |v: &[(usize, usize, usize)]| -> Vec<f64> {
                v.iter()
                    .map(|x| pick(x) as f64 / x.2.max(1) as f64)
                    .collect()
            };
            let differs = welch_differs(&rates(&c), &rates(&ref_counts)).unwrap_or_else(|| {
                let sum = |v: &[(usize, usize, usize)]| {
                    v.iter().fold((0, 0), |(k, n), x| (k + pick(x), n + x.2))
                };
                let ((k1, n1), (k2, n2)) = (sum(&c), sum(&ref_counts));
                proportions_differ(k1, n1, k2, n2)
            });
            if differs {
                "significant"
            } else {
                "not significant"
            }
        };
        if !c.is_empty() {
            let _ = writeln!(
                out,
                "| {} | {} | {} |",
                u.label,
                verdict(|x| x.0),
                verdict(|x| x.1)
            );
        }
    }
}
