//! Linear time-invariant robot dynamics `x' = A x + B u + w` (paper eqn. robot_dynamics).

use crate::actions::action_vector;
use crate::scene::Point;
use nalgebra::Matrix2;

/// Errors from validating a [`Dynamics`] loaded from an untrusted source.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum DynamicsError {
    /// A matrix entry is NaN or infinite.
    NonFinite {
        /// Which matrix (`"a"` or `"b"`).
        field: &'static str,
    },
}

impl core::fmt::Display for DynamicsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { field } => write!(f, "dynamics matrix `{field}` is not finite"),
        }
    }
}

impl core::error::Error for DynamicsError {}

/// State-transition matrix `A` and input matrix `B` of a 2-D position robot.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dynamics {
    /// State-transition matrix.
    pub a: Matrix2<f32>,
    /// Input matrix.
    pub b: Matrix2<f32>,
}

impl Default for Dynamics {
    /// The paper's numerical example: `A = B = I`.
    fn default() -> Self {
        Self {
            a: Matrix2::identity(),
            b: Matrix2::identity(),
        }
    }
}

impl Dynamics {
    /// Rejects non-finite matrices, which would silently turn every successor into NaN.
    pub fn validate(&self) -> Result<(), DynamicsError> {
        if !self.a.iter().all(|v| v.is_finite()) {
            return Err(DynamicsError::NonFinite { field: "a" });
        }
        if !self.b.iter().all(|v| v.is_finite()) {
            return Err(DynamicsError::NonFinite { field: "b" });
        }
        Ok(())
    }

    /// Successor `A x + B u + w` for an arbitrary input vector `u`.
    ///
    /// Pure arithmetic: non-finite inputs give non-finite outputs, which
    /// [`crate::scene::Scene::classify`] treats as a collision.
    pub fn step(&self, x: &Point, u: &Point, w: &Point) -> Point {
        self.a * x + self.b * u + w
    }

    /// Successor for a discrete action index; `None` if the index is not an action.
    pub fn step_action(&self, x: &Point, action_index: usize, w: &Point) -> Option<Point> {
        action_vector(action_index).map(|u| self.step(x, &u, w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actions::{ACTION_COUNT, NULL_ACTION};

    #[test]
    fn identity_dynamics_adds_action_and_noise() {
        let d = Dynamics::default();
        let x = Point::new(1.0, -2.0);
        let w = Point::new(0.25, 0.5);
        assert_eq!(d.step_action(&x, 0, &w), Some(Point::new(2.25, -1.5)));
        assert_eq!(d.step_action(&x, 2, &w), Some(Point::new(1.25, -0.5)));
        assert_eq!(d.step_action(&x, NULL_ACTION, &w), Some(x + w));
        assert_eq!(d.step_action(&x, ACTION_COUNT, &w), None);
    }

    #[test]
    fn general_matrices() {
        let d = Dynamics {
            a: Matrix2::new(2.0, 0.0, 0.0, 3.0),
            b: Matrix2::new(0.0, 1.0, 1.0, 0.0),
        };
        let y = d.step(
            &Point::new(1.0, 1.0),
            &Point::new(5.0, 7.0),
            &Point::zeros(),
        );
        assert_eq!(y, Point::new(9.0, 8.0));
        assert_eq!(d.validate(), Ok(()));
        let bad = Dynamics {
            b: Matrix2::new(f32::NAN, 0.0, 0.0, 1.0),
            ..d
        };
        assert_eq!(bad.validate(), Err(DynamicsError::NonFinite { field: "b" }));
    }
}
