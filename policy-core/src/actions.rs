//! The discrete action set: eight unit steps at equal angles plus the null action.
//!
//! The paper uses |Â| = 9 actions: eight unit-norm steps in equally spaced radial
//! directions and a null action that leaves the position unchanged. The index order below
//! is part of the model format (it is the order of the Q-network outputs), so it must
//! never change.
//!
//! | index | angle (CCW from +x) | vector           |
//! |-------|---------------------|------------------|
//! | 0     | 0°                  | (1, 0)           |
//! | 1     | 45°                 | (1/√2, 1/√2)     |
//! | 2     | 90°                 | (0, 1)           |
//! | 3     | 135°                | (-1/√2, 1/√2)    |
//! | 4     | 180°                | (-1, 0)          |
//! | 5     | 225°                | (-1/√2, -1/√2)   |
//! | 6     | 270°                | (0, -1)          |
//! | 7     | 315°                | (1/√2, -1/√2)    |
//! | 8     | null action         | (0, 0)           |
//!
//! Movement actions are `0..MOVE_ACTIONS`; the null action is the last index so that a
//! network with only the 8 movement outputs shares the same indices.

use crate::scene::Point;
use core::f32::consts::FRAC_1_SQRT_2;

/// Total number of actions, including the null action.
pub const ACTION_COUNT: usize = 9;

/// Index of the null action (zero displacement), taken in terminal states.
pub const NULL_ACTION: usize = 8;

/// Number of movement actions; they occupy indices `0..MOVE_ACTIONS`.
pub const MOVE_ACTIONS: usize = 8;

/// Action displacement vectors indexed as in the module-level table.
///
/// `FRAC_1_SQRT_2` is the correctly rounded 1/√2, so each diagonal has norm 1 within 1 ulp.
pub const ACTION_VECTORS: [[f32; 2]; ACTION_COUNT] = [
    [1.0, 0.0],
    [FRAC_1_SQRT_2, FRAC_1_SQRT_2],
    [0.0, 1.0],
    [-FRAC_1_SQRT_2, FRAC_1_SQRT_2],
    [-1.0, 0.0],
    [-FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [0.0, -1.0],
    [FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [0.0, 0.0],
];

/// The displacement of action `index`, or `None` if `index >= ACTION_COUNT`.
pub fn action_vector(index: usize) -> Option<Point> {
    ACTION_VECTORS.get(index).map(|&[x, y]| Point::new(x, y))
}

/// Whether `index` is one of the eight movement actions (not the null action).
pub const fn is_move_action(index: usize) -> bool {
    index < MOVE_ACTIONS
}

/// The paper's policy: the null action in a terminal state, otherwise the movement action
/// with the largest Q-value (lowest index wins ties, NaN never wins).
///
/// The null action's Q-value is never compared, because the paper's greedy policy ranges over
/// the movement actions only and keeps the null action for terminal states.
pub fn policy_action<T: PartialOrd + Copy>(q: &[T], terminal: bool) -> usize {
    if terminal {
        NULL_ACTION
    } else {
        crate::mlp::argmax(&q[..q.len().min(MOVE_ACTIONS)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn move_actions_are_unit_norm_and_at_45_degree_steps() {
        for k in 0..MOVE_ACTIONS {
            let v = action_vector(k).unwrap_or_else(Point::zeros);
            let n = libm::sqrt(f64::from(v.x).powi(2) + f64::from(v.y).powi(2));
            assert!(
                (n - 1.0).abs() < 2.0 * f64::from(f32::EPSILON),
                "k={k} n={n}"
            );
            let angle = libm::atan2(f64::from(v.y), f64::from(v.x));
            let expected = (k as f64) * core::f64::consts::FRAC_PI_4;
            let diff = libm::remainder(angle - expected, 2.0 * core::f64::consts::PI);
            assert!(diff.abs() < 1e-6, "k={k} angle={angle}");
        }
    }

    #[test]
    fn null_action_and_out_of_range() {
        assert_eq!(action_vector(NULL_ACTION), Some(Point::zeros()));
        assert_eq!(action_vector(ACTION_COUNT), None);
        assert_eq!(action_vector(usize::MAX), None);
        assert!(is_move_action(7));
        assert!(!is_move_action(NULL_ACTION));
    }

    #[test]
    fn policy_skips_the_null_action_and_takes_it_when_terminal() {
        let q = [0.1f32, 0.5, 0.5, -1.0, 0.0, 0.0, 0.0, 0.0, 9.0];
        assert_eq!(super::policy_action(&q, false), 1);
        assert_eq!(super::policy_action(&q, true), super::NULL_ACTION);
        assert_eq!(super::policy_action(&[3i32, 4], false), 1);
    }
}
