//! Regression losses for Q-learning: MSE and Huber, with optional importance weights.
//!
//! Both are reduced by the mean over the batch (PyTorch's default `reduction="mean"`),
//! so the learning rate does not depend on the batch size. Importance weights multiply
//! each sample's loss before the mean, as in prioritized replay (Schaul et al. 2016).

use super::{check_len, NnError};
use serde::{Deserialize, Serialize};

/// Which per-sample loss to apply to the error `d = pred - target`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum LossKind {
    /// `d^2`, the paper's squared TD error (Algorithm 1 accumulates `(y - Q)^2`); default.
    #[default]
    Mse,
    /// `0.5 d^2` for `|d| <= delta`, else `delta (|d| - 0.5 delta)`.
    Huber {
        /// Transition point between the quadratic and linear parts.
        delta: f32,
    },
}

impl LossKind {
    /// Huber's default transition point (`torch.nn.HuberLoss` / `SmoothL1Loss`).
    pub const HUBER_DEFAULT_DELTA: f32 = 1.0;

    /// Huber loss with the default `delta = 1`.
    pub fn huber() -> Self {
        LossKind::Huber {
            delta: Self::HUBER_DEFAULT_DELTA,
        }
    }

    /// Per-sample loss and its derivative w.r.t. the prediction, at error `d`.
    #[inline]
    pub fn value_and_slope(self, d: f32) -> (f32, f32) {
        match self {
            LossKind::Mse => (d * d, 2.0 * d),
            LossKind::Huber { delta } => {
                if d.abs() <= delta {
                    (0.5 * d * d, d)
                } else {
                    (delta * (d.abs() - 0.5 * delta), delta * d.signum())
                }
            }
        }
    }

    fn check(self) -> Result<(), NnError> {
        match self {
            LossKind::Huber { delta } if !(delta > 0.0 && delta.is_finite()) => Err(
                NnError::Invalid(format!("Huber delta must be positive, got {delta}")),
            ),
            _ => Ok(()),
        }
    }
}

fn check_weights(weights: Option<&[f32]>, n: usize) -> Result<(), NnError> {
    if let Some(w) = weights {
        check_len("importance weights", n, w.len())?;
    }
    Ok(())
}

/// Mean (optionally weighted) loss over `pred` vs `target`; writes dL/dpred into `grad`.
pub fn elementwise_loss(
    kind: LossKind,
    pred: &[f32],
    target: &[f32],
    weights: Option<&[f32]>,
    grad: &mut [f32],
) -> Result<f32, NnError> {
    kind.check()?;
    let n = pred.len();
    check_len("loss target", n, target.len())?;
    check_len("loss gradient", n, grad.len())?;
    check_weights(weights, n)?;
    if n == 0 {
        return Err(NnError::Invalid("empty batch".into()));
    }
    let inv_n = 1.0 / n as f32;
    let mut total = 0.0f64;
    for i in 0..n {
        let w = weights.map_or(1.0, |w| w[i]);
        let (l, s) = kind.value_and_slope(pred[i] - target[i]);
        total += f64::from(w * l);
        grad[i] = w * s * inv_n;
    }
    finite_mean(total, n)
}

/// DQN loss: only the taken action's Q-value is regressed onto its target.
///
/// `q` is `rows x n_actions`, `actions[i]` the taken action of row i, `targets[i]` its
/// target `y_i`. Writes dL/dQ into `dq` (zero except at the taken actions) and the TD
/// errors `y_i - Q(s_i, a_i)` into `td` (for priority updates). Returns the mean loss.
#[allow(clippy::too_many_arguments)]
pub fn q_loss(
    kind: LossKind,
    q: &[f32],
    n_actions: usize,
    actions: &[u32],
    targets: &[f32],
    weights: Option<&[f32]>,
    dq: &mut [f32],
    td: &mut [f32],
) -> Result<f32, NnError> {
    kind.check()?;
    let rows = actions.len();
    if rows == 0 || n_actions == 0 {
        return Err(NnError::Invalid("empty batch or no actions".into()));
    }
    check_len("Q-values", rows * n_actions, q.len())?;
    check_len("targets", rows, targets.len())?;
    check_len("dL/dQ", rows * n_actions, dq.len())?;
    check_len("TD errors", rows, td.len())?;
    check_weights(weights, rows)?;
    if let Some(&bad) = actions.iter().find(|&&a| a as usize >= n_actions) {
        return Err(NnError::Invalid(format!("action {bad} >= {n_actions}")));
    }
    dq.fill(0.0);
    let inv_n = 1.0 / rows as f32;
    let mut total = 0.0f64;
    for i in 0..rows {
        let idx = i * n_actions + actions[i] as usize;
        let w = weights.map_or(1.0, |w| w[i]);
        let d = q[idx] - targets[i];
        let (l, s) = kind.value_and_slope(d);
        total += f64::from(w * l);
        dq[idx] = w * s * inv_n;
        td[i] = -d;
    }
    finite_mean(total, rows)
}

/// Squared error on the first `targets.len() / rows` actions of every row, with an extra
/// weight on the errors' differences between those actions.
///
/// Per row, with `e_a = q_a - y_a` and `e_bar` their mean, the loss is
/// `sum_a e_a^2 + gap_weight * sum_a (e_a - e_bar)^2`: the second term is the error in the
/// action gaps `q_a - q_b`, which decide the greedy move but are small next to the values
/// far from the goal. `q` is `rows x n_actions`; actions past the targeted ones get no
/// gradient. Writes dL/dQ into `dq` and returns the mean loss per targeted action.
pub fn action_gap_loss(
    q: &[f32],
    n_actions: usize,
    targets: &[f32],
    gap_weight: f32,
    dq: &mut [f32],
) -> Result<f32, NnError> {
    if n_actions == 0 || q.is_empty() || !q.len().is_multiple_of(n_actions) {
        return Err(NnError::Invalid(format!(
            "{} Q-values are no whole rows of {n_actions}",
            q.len()
        )));
    }
    let rows = q.len() / n_actions;
    let per_row = targets.len() / rows;
    if per_row == 0 || per_row > n_actions || per_row * rows != targets.len() {
        return Err(NnError::Invalid(format!(
            "{} targets do not fit {rows} rows of at most {n_actions} actions",
            targets.len()
        )));
    }
    check_len("dL/dQ", q.len(), dq.len())?;
    if !(gap_weight.is_finite() && gap_weight >= 0.0) {
        return Err(NnError::Invalid(format!(
            "gap weight must be finite and >= 0, got {gap_weight}"
        )));
    }
    dq.fill(0.0);
    let scale = 1.0 / (rows * per_row) as f32;
    let mut total = 0.0f64;
    for ((qr, yr), dr) in q
        .chunks_exact(n_actions)
        .zip(targets.chunks_exact(per_row))
        .zip(dq.chunks_exact_mut(n_actions))
    {
        let mean = qr.iter().zip(yr).map(|(q, y)| q - y).sum::<f32>() / per_row as f32;
        for ((q, y), d) in qr.iter().zip(yr).zip(dr.iter_mut()) {
            let e = q - y;
            let g = e - mean;
            total += f64::from(e * e + gap_weight * g * g);
            // d/dq_a of sum_b (e_b - mean)^2 is 2 (e_a - mean): the mean's own terms cancel.
            *d = 2.0 * (e + gap_weight * g) * scale;
        }
    }
    finite_mean(total, rows * per_row)
}

fn finite_mean(total: f64, n: usize) -> Result<f32, NnError> {
    let mean = (total / n as f64) as f32;
    if mean.is_finite() {
        Ok(mean)
    } else {
        Err(NnError::NonFinite("loss"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_gap_loss_matches_finite_differences() {
        let q = [0.3f32, -0.1, 0.7, 0.0, 0.2, -0.4];
        let y = [0.1f32, 0.2, 0.1, -0.3];
        let mut dq = [0.0f32; 6];
        let loss = action_gap_loss(&q, 3, &y, 4.0, &mut dq).unwrap();
        assert_eq!(dq[2], 0.0);
        assert_eq!(dq[5], 0.0);
        let mut scratch = [0.0f32; 6];
        for i in [0, 1, 3, 4] {
            let mut qp = q;
            qp[i] += 1e-3;
            let up = action_gap_loss(&qp, 3, &y, 4.0, &mut scratch).unwrap();
            let mut qm = q;
            qm[i] -= 1e-3;
            let down = action_gap_loss(&qm, 3, &y, 4.0, &mut scratch).unwrap();
            let numeric = (up - down) / 2e-3;
            assert!(
                (numeric - dq[i]).abs() < 2e-3,
                "{i}: {numeric} vs {}",
                dq[i]
            );
        }
        // Errors equal across a row's actions cost only their square: the gaps are right.
        let same = action_gap_loss(&[1.0, 1.5, 9.0], 3, &[0.5, 1.0], 4.0, &mut [0.0; 3]).unwrap();
        assert!((same - 0.25).abs() < 1e-6 && loss > 0.0);
        assert!(matches!(
            action_gap_loss(&q, 3, &y[..3], 4.0, &mut dq),
            Err(NnError::Invalid(m)) if m.contains("3 targets do not fit 2 rows")
        ));
        assert!(matches!(
            action_gap_loss(&q, 3, &y, f32::NAN, &mut dq),
            Err(NnError::Invalid(m)) if m.contains("gap weight")
        ));
    }

    #[test]
    fn mse_and_huber_values_and_slopes() {
        assert_eq!(LossKind::Mse.value_and_slope(3.0), (9.0, 6.0));
        let h = LossKind::huber();
        assert_eq!(h.value_and_slope(0.5), (0.125, 0.5));
        assert_eq!(h.value_and_slope(-3.0), (2.5, -1.0));
        // Continuity at the transition point.
        let (a, _) = h.value_and_slope(1.0);
        let (b, _) = h.value_and_slope(1.0 + 1e-6);
        assert!((a - b).abs() < 1e-5);
    }

    #[test]
    fn q_loss_touches_only_taken_actions() {
        let q = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut dq = [9.0; 6];
        let mut td = [0.0; 2];
        let w = [1.0, 0.5];
        let l = q_loss(
            LossKind::Mse,
            &q,
            3,
            &[2, 0],
            &[0.0, 6.0],
            Some(&w),
            &mut dq,
            &mut td,
        )
        .unwrap();
        // ((3-0)^2 * 1 + (4-6)^2 * 0.5) / 2 = (9 + 2) / 2.
        assert!((l - 5.5).abs() < 1e-6);
        assert_eq!(dq, [0.0, 0.0, 3.0, -1.0, 0.0, 0.0]);
        assert_eq!(td, [-3.0, 2.0]);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut dq = [0.0; 3];
        let mut td = [0.0; 1];
        assert!(matches!(
            q_loss(
                LossKind::Mse,
                &[0.0; 3],
                3,
                &[3],
                &[0.0],
                None,
                &mut dq,
                &mut td
            ),
            Err(NnError::Invalid(m)) if m == "action 3 >= 3"
        ));
        assert_eq!(
            q_loss(
                LossKind::Mse,
                &[0.0; 2],
                3,
                &[0],
                &[0.0],
                None,
                &mut dq,
                &mut td
            ),
            Err(NnError::Shape {
                what: "Q-values",
                expected: 3,
                got: 2
            })
        );
        let bad = LossKind::Huber { delta: -1.0 };
        assert!(matches!(
            q_loss(bad, &[0.0; 3], 3, &[0], &[0.0], None, &mut dq, &mut td),
            Err(NnError::Invalid(m)) if m.contains("Huber delta must be positive")
        ));
        let mut g = [0.0; 1];
        assert_eq!(
            elementwise_loss(LossKind::Mse, &[f32::NAN], &[0.0], None, &mut g),
            Err(NnError::NonFinite("loss"))
        );
        let l = elementwise_loss(LossKind::huber(), &[2.0], &[0.0], None, &mut g).unwrap();
        assert_eq!((l, g[0]), (1.5, 1.0));
    }
}
