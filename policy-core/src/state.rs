//! MDP state vector assembly and input normalisation.
//!
//! The state is `s = (x, p_g, p_obs^(1), ..., p_obs^(M))` with `n_S = (2 + M) n_x` and
//! `n_x = 2`, laid out as `(x, y, goal x, goal y, obs1 x, obs1 y, ...)`. The layout is part
//! of the model format: it is the order of the network's input columns.

use crate::scene::{Bounds, Point, Scene};

/// Errors from building an [`InputNorm`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum StateError {
    /// A slice has the wrong length for the state dimension.
    LengthMismatch {
        /// The state dimension `S`.
        expected: usize,
        /// The slice length found.
        found: usize,
    },
    /// An offset or scale entry is NaN or infinite.
    NonFinite {
        /// Index of the entry.
        index: usize,
    },
    /// A scale entry is zero, which would erase that input.
    ZeroScale {
        /// Index of the entry.
        index: usize,
    },
    /// The bounds are not finite with `lo < hi` on both axes.
    InvalidBounds,
}

impl core::fmt::Display for StateError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::LengthMismatch { expected, found } => {
                write!(
                    f,
                    "expected {expected} normalisation entries, found {found}"
                )
            }
            Self::NonFinite { index } => write!(f, "normalisation entry {index} is not finite"),
            Self::ZeroScale { index } => write!(f, "normalisation scale {index} is zero"),
            Self::InvalidBounds => write!(f, "bounds need finite lo < hi on both axes"),
        }
    }
}

impl core::error::Error for StateError {}

/// State dimension for `obstacles` obstacles: `2 * (2 + obstacles)`.
pub const fn state_len(obstacles: usize) -> usize {
    2 * (2 + obstacles)
}

/// Builds the state vector for robot position `x` in `scene`.
///
/// `S` must equal `state_len(M)`; a mismatch is a compile-time error. Values are copied
/// as-is, so a non-finite `x` stays non-finite: classify the position first
/// ([`Scene::classify`] reports it as a collision).
pub fn assemble<const M: usize, const S: usize>(x: &Point, scene: &Scene<M>) -> [f32; S] {
    const { assert!(S == state_len(M), "state length S must equal state_len(M)") };
    let mut s = [0.0_f32; S];
    let positions = core::iter::once(*x)
        .chain(core::iter::once(scene.goal.center))
        .chain(scene.obstacles.iter().map(|o| o.center()));
    for (slot, v) in s.iter_mut().zip(positions.flat_map(|p| [p.x, p.y])) {
        *slot = v;
    }
    s
}

/// The inverse of [`assemble`] for the shapes of `scene`: the robot position in `state`, and
/// `scene` with its goal and obstacles moved to the centres the state carries. `None` when
/// `state` is not `state_len(M)` long.
///
/// A state says where the goal and the obstacles are, not how large they are; their sizes
/// come from `scene` (a model's training scene, say). Classifying the robot in the result is
/// how a server tells a terminal state from the state alone.
pub fn scene_of_state<const M: usize>(
    state: &[f32],
    scene: &Scene<M>,
) -> Option<(Point, Scene<M>)> {
    if state.len() != state_len(M) {
        return None;
    }
    let at = |k: usize| Point::new(state[2 * k], state[2 * k + 1]);
    let mut moved = scene.clone();
    moved.goal.center = at(1);
    for (k, o) in moved.obstacles.iter_mut().enumerate() {
        *o = o.moved_to(at(2 + k));
    }
    Some((at(0), moved))
}

/// Affine input normalisation `(s - offset) * scale`, applied before the network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputNorm<const S: usize> {
    /// Subtracted from each input.
    pub offset: [f32; S],
    /// Multiplies each shifted input.
    pub scale: [f32; S],
}

impl<const S: usize> InputNorm<S> {
    /// No-op normalisation.
    pub const fn identity() -> Self {
        Self {
            offset: [0.0; S],
            scale: [1.0; S],
        }
    }

    /// Maps the map box to `[-1, 1]` on every coordinate, since every entry of the state is
    /// a position (even indices are x, odd indices are y).
    pub fn for_bounds(bounds: &Bounds) -> Result<Self, StateError> {
        bounds.validate().map_err(|_| StateError::InvalidBounds)?;
        let mid = (bounds.lo + bounds.hi) * 0.5;
        let half = (bounds.hi - bounds.lo) * 0.5;
        let mut n = Self::identity();
        for (i, (o, s)) in n.offset.iter_mut().zip(n.scale.iter_mut()).enumerate() {
            let (m, h) = if i % 2 == 0 {
                (mid.x, half.x)
            } else {
                (mid.y, half.y)
            };
            *o = m;
            *s = 1.0 / h;
        }
        // Huge bounds can overflow `hi - lo` or underflow `1 / h`.
        n.check()?;
        Ok(n)
    }

    /// Builds from the two slices a model file stores, validating length and values.
    pub fn from_slices(offset: &[f32], scale: &[f32]) -> Result<Self, StateError> {
        for len in [offset.len(), scale.len()] {
            if len != S {
                return Err(StateError::LengthMismatch {
                    expected: S,
                    found: len,
                });
            }
        }
        let mut n = Self::identity();
        for (dst, &src) in n.offset.iter_mut().zip(offset) {
            *dst = src;
        }
        for (dst, &src) in n.scale.iter_mut().zip(scale) {
            *dst = src;
        }
        n.check()?;
        Ok(n)
    }

    /// `(offset_i, scale_i)` pairs, for writing into a model file.
    pub fn to_pairs(&self) -> [(f32, f32); S] {
        let mut out = [(0.0, 1.0); S];
        for (slot, (&o, &s)) in out
            .iter_mut()
            .zip(self.offset.iter().zip(self.scale.iter()))
        {
            *slot = (o, s);
        }
        out
    }

    /// Borrowed `(offset, scale)` slices, the inverse of [`InputNorm::from_slices`].
    pub fn as_slices(&self) -> (&[f32], &[f32]) {
        (&self.offset, &self.scale)
    }

    /// `(s - offset) * scale`, element-wise.
    pub fn apply(&self, s: &[f32; S]) -> [f32; S] {
        let mut out = *s;
        for (v, (&o, &k)) in out
            .iter_mut()
            .zip(self.offset.iter().zip(self.scale.iter()))
        {
            *v = (*v - o) * k;
        }
        out
    }

    fn check(&self) -> Result<(), StateError> {
        for (index, (&o, &s)) in self.offset.iter().zip(self.scale.iter()).enumerate() {
            if !o.is_finite() || !s.is_finite() {
                return Err(StateError::NonFinite { index });
            }
            if s == 0.0 {
                return Err(StateError::ZeroScale { index });
            }
        }
        Ok(())
    }
}

impl<const S: usize> Default for InputNorm<S> {
    fn default() -> Self {
        Self::identity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_paper() {
        let s = Scene::paper_default();
        let v: [f32; state_len(2)] = assemble(&Point::new(1.0, 2.0), &s);
        assert_eq!(v, [1.0, 2.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0]);
        assert_eq!(state_len(2), 8);
        assert_eq!(state_len(0), 4);
    }

    #[test]
    fn bounds_normalisation_maps_box_to_unit_square() {
        let b = Bounds {
            lo: Point::new(-10.0, 0.0),
            hi: Point::new(10.0, 4.0),
        };
        let n = InputNorm::<4>::for_bounds(&b);
        assert!(n.is_ok());
        let n = n.unwrap_or_default();
        assert_eq!(n.apply(&[-10.0, 0.0, 10.0, 4.0]), [-1.0, -1.0, 1.0, 1.0]);
        assert_eq!(n.apply(&[0.0, 2.0, 5.0, 3.0]), [0.0, 0.0, 0.5, 0.5]);
        let bad = Bounds {
            lo: Point::new(1.0, 0.0),
            hi: Point::new(1.0, 4.0),
        };
        assert_eq!(
            InputNorm::<4>::for_bounds(&bad),
            Err(StateError::InvalidBounds)
        );
        let huge = Bounds {
            lo: Point::new(-f32::MAX, 0.0),
            hi: Point::new(f32::MAX, 1.0),
        };
        // Refused by the bounds' own check (an extent past MAX_MAP_EXTENT), before hi - lo
        // could overflow.
        assert_eq!(
            InputNorm::<4>::for_bounds(&huge),
            Err(StateError::InvalidBounds)
        );
    }

    #[test]
    fn slices_roundtrip_and_validation() {
        let n = InputNorm::<8>::for_bounds(&Bounds::default()).unwrap_or_default();
        let (o, s) = n.as_slices();
        assert_eq!(InputNorm::<8>::from_slices(o, s), Ok(n));
        assert_eq!(n.to_pairs()[3], (0.0, 0.1));
        assert_eq!(
            InputNorm::<8>::from_slices(&o[..7], s),
            Err(StateError::LengthMismatch {
                expected: 8,
                found: 7
            })
        );
        let mut bad = [1.0_f32; 8];
        bad[5] = f32::NAN;
        assert_eq!(
            InputNorm::<8>::from_slices(o, &bad),
            Err(StateError::NonFinite { index: 5 })
        );
        bad[5] = 0.0;
        assert_eq!(
            InputNorm::<8>::from_slices(o, &bad),
            Err(StateError::ZeroScale { index: 5 })
        );
    }
}
