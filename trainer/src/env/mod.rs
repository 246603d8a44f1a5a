//! The path-planning simulator: scene generation, 50-step episodes and greedy evaluation.
//!
//! * [`generator`]: random scenes per episode ([`SceneGenerator`]) and the goal-distance
//!   curriculum ([`Lambda`]).
//! * [`episode`]: the stepping environment [`Env`] for training and evaluation.
//! * [`eval`]: parallel, seed-deterministic greedy evaluation ([`evaluate`]).
//!
//! Randomness comes from [`SimRng`] (Xoshiro256++, a portable generator whose stream is
//! fixed by its specification), and per-episode generators are derived from
//! `(seed, episode index)` with [`episode_rng`], so results do not depend on scheduling.

pub mod episode;
pub mod eval;
pub mod generator;

pub use crate::rng::{episode_rng, SimRng};
pub use episode::{Env, Mode, Transition};
pub use eval::{
    evaluate, evaluate_batched, evaluate_with, mlp_policy, BatchPolicy, EvalConfig, EvalReport,
    RandomPolicy,
};
pub use generator::{Lambda, SampleError, SceneGenerator};

use policy_core::dynamics::DynamicsError;
use policy_core::reward::RewardError;
use policy_core::scene::SceneError;
use std::fmt;

/// Steps per episode (paper, Implementation Details).
pub const EPISODE_STEPS: usize = 50;

/// Goal-distance bound `lambda` used in evaluation (authors' code).
pub const EVAL_LAMBDA: f32 = 20.0;

/// Errors from the simulator.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum EnvError {
    /// A rejection loop found nothing acceptable within its try budget.
    SamplingFailed {
        /// What was being sampled.
        what: &'static str,
        /// How many candidates were tried.
        tries: usize,
    },
    /// `lambda` is NaN, infinite or negative.
    InvalidLambda {
        /// The offending value.
        lambda: f32,
    },
    /// An action index outside `0..ACTION_COUNT`.
    InvalidAction {
        /// The offending index.
        action: usize,
    },
    /// `step` was called on a finished episode.
    EpisodeDone,
    /// A position or noise value is NaN or infinite.
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A scene failed policy-core's validation.
    Scene(SceneError),
    /// The dynamics failed policy-core's validation.
    Dynamics(DynamicsError),
    /// The reward parameters failed policy-core's validation.
    Reward(RewardError),
    /// The evaluation noise source is unusable.
    Noise(String),
    /// A generator specification could not be parsed.
    InvalidSpec {
        /// The specification as given.
        spec: String,
        /// Why it was rejected.
        reason: String,
    },
    /// A configuration value is out of range.
    InvalidConfig {
        /// Parameter name.
        name: &'static str,
        /// Why it was rejected.
        reason: String,
    },
}

impl fmt::Display for EnvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SamplingFailed { what, tries } => {
                write!(f, "could not sample a valid {what} in {tries} tries")
            }
            Self::InvalidLambda { lambda } => {
                write!(
                    f,
                    "goal distance bound lambda = {lambda} must be finite and >= 0"
                )
            }
            Self::InvalidAction { action } => write!(f, "action index {action} is out of range"),
            Self::EpisodeDone => write!(f, "the episode is over; reset before stepping"),
            Self::NonFinite { what } => write!(f, "{what} is not finite"),
            Self::Scene(e) => write!(f, "invalid scene: {e}"),
            Self::Dynamics(e) => write!(f, "invalid dynamics: {e}"),
            Self::Reward(e) => write!(f, "invalid reward parameters: {e}"),
            Self::Noise(e) => write!(f, "invalid noise source: {e}"),
            Self::InvalidSpec { spec, reason } => write!(f, "scene generator {spec:?}: {reason}"),
            Self::InvalidConfig { name, reason } => write!(f, "`{name}`: {reason}"),
        }
    }
}

impl std::error::Error for EnvError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Scene(e) => Some(e),
            Self::Dynamics(e) => Some(e),
            Self::Reward(e) => Some(e),
            _ => None,
        }
    }
}

impl From<SceneError> for EnvError {
    fn from(e: SceneError) -> Self {
        Self::Scene(e)
    }
}

/// Keeps the variants the simulator's callers match on: a sampling failure is the same
/// [`EnvError`] whether the trainer or policy-core's generator drew it.
impl From<SampleError> for EnvError {
    fn from(e: SampleError) -> Self {
        match e {
            SampleError::SamplingFailed { what, tries } => Self::SamplingFailed { what, tries },
            SampleError::InvalidLambda { lambda } => Self::InvalidLambda { lambda },
            SampleError::Scene(e) => Self::Scene(e),
            SampleError::InvalidSeparation { min_separation } => Self::InvalidConfig {
                name: "min_separation",
                reason: SampleError::separation_reason(min_separation),
            },
            // `SampleError` is non-exhaustive; its message is all a later variant needs.
            other => Self::InvalidConfig {
                name: "scene generator",
                reason: other.to_string(),
            },
        }
    }
}

impl From<generator::SpecError> for EnvError {
    fn from(e: generator::SpecError) -> Self {
        Self::InvalidSpec {
            spec: e.spec,
            reason: e.reason,
        }
    }
}

impl From<DynamicsError> for EnvError {
    fn from(e: DynamicsError) -> Self {
        Self::Dynamics(e)
    }
}

impl From<RewardError> for EnvError {
    fn from(e: RewardError) -> Self {
        Self::Reward(e)
    }
}
