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
    /// A scene or start could not be sampled, or the generator's settings are out of range
    /// (policy-core's generator error, whose message is shown as it is).
    Sample(SampleError),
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
            Self::Sample(e) => e.fmt(f),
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
            Self::Sample(e) => e.source(),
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

/// A scene error from sampling stays [`EnvError::Scene`], whichever generator drew it.
impl From<SampleError> for EnvError {
    fn from(e: SampleError) -> Self {
        match e {
            SampleError::Scene(e) => Self::Scene(e),
            other => Self::Sample(other),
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
