//! Linear time-invariant robot dynamics `x' = A x + B u + w` (paper eqn. robot_dynamics).

use crate::actions::action_vector;
use crate::scene::Point;
use nalgebra::Matrix2;

/// Largest magnitude of an entry of `A` or `B`. A robot's per-step dynamics are near the
/// identity; with entries this large a successor of any accepted state (coordinates below
/// 2e13 for a map of at most [`crate::scene::MAX_MAP_EXTENT`] metres) stays below 1e20, far
/// inside `f32`.
pub const MAX_DYNAMICS_ENTRY: f32 = 1e6;

/// Errors from validating a [`Dynamics`] loaded from an untrusted source.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum DynamicsError {
    /// A matrix entry is NaN or infinite.
    NonFinite {
        /// Which matrix (`"a"` or `"b"`).
        field: &'static str,
    },
    /// A matrix entry is finite but beyond [`MAX_DYNAMICS_ENTRY`] in magnitude.
    TooLarge {
        /// Which matrix (`"a"` or `"b"`).
        field: &'static str,
        /// The entry's row.
        row: usize,
        /// The entry's column.
        col: usize,
        /// The entry.
        value: f32,
    },
}

impl core::fmt::Display for DynamicsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { field } => write!(f, "dynamics matrix `{field}` is not finite"),
            Self::TooLarge {
                field,
                row,
                col,
                value,
            } => write!(
                f,
                "dynamics matrix `{field}` entry ({row}, {col}) = {value:e} exceeds \
                 {MAX_DYNAMICS_ENTRY:e} in magnitude"
            ),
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
    /// Rejects non-finite matrices, which would silently turn every successor into NaN, and
    /// entries beyond [`MAX_DYNAMICS_ENTRY`], whose successors could overflow.
    pub fn validate(&self) -> Result<(), DynamicsError> {
        for (field, m) in [("a", &self.a), ("b", &self.b)] {
            if !m.iter().all(|v| v.is_finite()) {
                return Err(DynamicsError::NonFinite { field });
            }
        }
        for (field, m) in [("a", &self.a), ("b", &self.b)] {
            for row in 0..2 {
                for col in 0..2 {
                    let value = m[(row, col)];
                    if libm::fabsf(value) > MAX_DYNAMICS_ENTRY {
                        return Err(DynamicsError::TooLarge {
                            field,
                            row,
                            col,
                            value,
                        });
                    }
                }
            }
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

    #[test]
    fn finite_but_absurd_entries_are_refused_with_their_place() {
        let mut d = Dynamics::default();
        d.a[(0, 1)] = MAX_DYNAMICS_ENTRY;
        d.b[(1, 1)] = -MAX_DYNAMICS_ENTRY;
        assert_eq!(d.validate(), Ok(()));
        d.a[(1, 0)] = 1e30;
        let e = d.validate().unwrap_err();
        assert_eq!(
            e,
            DynamicsError::TooLarge {
                field: "a",
                row: 1,
                col: 0,
                value: 1e30
            }
        );
        let text = std::string::ToString::to_string(&e);
        assert!(
            text.contains("`a` entry (1, 0) = 1e30 exceeds 1e6"),
            "{text}"
        );
        let b = Dynamics {
            b: Matrix2::new(1.0, 0.0, -3e38, 1.0),
            ..Dynamics::default()
        };
        assert!(matches!(
            b.validate(),
            Err(DynamicsError::TooLarge {
                field: "b",
                row: 1,
                col: 0,
                ..
            })
        ));
    }
}
