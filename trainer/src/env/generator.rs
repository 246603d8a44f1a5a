//! Per-episode scene and start sampling (policy-core's generators, shared with calibration
//! and the host), and the goal-distance curriculum.

pub use policy_core::generator::{
    SampleError, SceneGenerator, SpecError, AUTHORS_FIRST_CENTER, AUTHORS_OFFSET_X, GOAL_TRIES,
    MAX_RESTARTS, MAX_TRIES, RADIUS,
};

/// The goal-distance curriculum: `lambda` rises linearly from `start` to `end` over the
/// first `ramp` fraction of training, then stays at `end`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lambda {
    /// Value at progress 0.
    pub start: f32,
    /// Value from progress `ramp` on.
    pub end: f32,
    /// Fraction of training over which the ramp runs, in `[0, 1]`.
    pub ramp: f32,
}

impl Default for Lambda {
    /// The authors' schedule, [`Lambda::authors`].
    fn default() -> Self {
        Self::authors()
    }
}

impl Lambda {
    /// The authors' code: 3 to 40 over the first 75% of training.
    pub const fn authors() -> Self {
        Self {
            start: 3.0,
            end: 40.0,
            ramp: 0.75,
        }
    }

    /// A schedule that is `value` throughout.
    pub const fn constant(value: f32) -> Self {
        Self {
            start: value,
            end: value,
            ramp: 0.0,
        }
    }

    /// `lambda` at training progress `progress` (clamped to `[0, 1]`; NaN counts as 0).
    pub fn lambda_at(&self, progress: f32) -> f32 {
        let p = if progress.is_nan() {
            0.0
        } else {
            progress.clamp(0.0, 1.0)
        };
        // `p >= ramp` also covers ramp == 0 without dividing by zero.
        if p >= self.ramp {
            self.end
        } else {
            self.start + (self.end - self.start) * (p / self.ramp)
        }
    }
}
