//! The oracle: value iteration on a fine position grid with the *true* noise, i.e. the
//! best a policy could do on a scene when it knows the noise law (up to grid and sampling
//! error), and the comparison of learned policies against it.
//!
//! * [`grid`]: the node lattice over the map and the terminal-aware bilinear interpolation.
//! * [`mod@solve`]: value iteration for one scene ([`solve`](solve::solve), [`OracleSolution`]).
//! * [`policy`]: the greedy oracle policy (one-step lookahead over the same noise samples).
//! * [`compare`](mod@compare): oracle vs learned policies over many scenes, and the
//!   flat-cost study.
//!
//! The Bellman backup is
//! `Q(x, a) = (1/K) sum_k [ r(x'_k) + gamma * 1{x'_k free} V(x'_k) ] - flat_cost` with
//! `x'_k = A x + B u_a + w_k`, `r` = [`policy_core::reward::smooth`] (the training reward)
//! and `w_1..w_K` equally weighted i.i.d. draws of the true noise. Terminal positions
//! (goal, obstacle, outside the map) end the episode, so they carry no future value, as in
//! the DQN target. The oracle maximises this discounted reward over stationary policies; it
//! does not see the 50-step limit, so "best" means best for that objective.

pub mod compare;
pub mod grid;
pub mod policy;
pub mod solve;

pub use compare::{
    compare, flat_cost_table, CompareConfig, CompareReport, FlatCostRow, Policy, PolicyGap,
    PolicyOutcome,
};
pub use grid::{Grid, MAX_GRID_BYTES};
pub use solve::{noise_samples, solve, solve_with_samples, OracleSolution, SolveReport};

use crate::env::EnvError;
use policy_core::dynamics::DynamicsError;
use policy_core::reward::RewardError;
use policy_core::scene::SceneError;
use std::fmt;

/// Largest number of noise samples per expectation; more would only slow the backup.
pub const MAX_SAMPLES: usize = 4096;

/// Errors from the oracle.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum OracleError {
    /// A configuration value is out of range.
    InvalidConfig {
        /// Parameter name.
        name: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// The grid would need more memory than [`MAX_GRID_BYTES`].
    GridTooLarge {
        /// Grid nodes (including the padding ring).
        nodes: usize,
        /// Bytes the solver would allocate.
        bytes: u64,
        /// The cap.
        limit: u64,
    },
    /// The scene failed policy-core's validation.
    Scene(SceneError),
    /// The dynamics failed policy-core's validation.
    Dynamics(DynamicsError),
    /// The reward parameters failed policy-core's validation.
    Reward(RewardError),
    /// The noise source is unusable.
    Noise(String),
    /// The simulator rejected a scene, start or configuration.
    Env(EnvError),
}

impl fmt::Display for OracleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidConfig { name, reason } => write!(f, "oracle `{name}`: {reason}"),
            Self::GridTooLarge {
                nodes,
                bytes,
                limit,
            } => write!(
                f,
                "oracle grid of {nodes} nodes needs {} MiB, more than the {} MiB cap; \
                 use a coarser grid spacing or fewer samples",
                bytes.div_ceil(1 << 20),
                limit >> 20
            ),
            Self::Scene(e) => write!(f, "oracle scene: {e}"),
            Self::Dynamics(e) => write!(f, "oracle dynamics: {e}"),
            Self::Reward(e) => write!(f, "oracle reward parameters: {e}"),
            Self::Noise(e) => write!(f, "oracle noise: {e}"),
            Self::Env(e) => write!(f, "oracle evaluation: {e}"),
        }
    }
}

impl std::error::Error for OracleError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Scene(e) => Some(e),
            Self::Dynamics(e) => Some(e),
            Self::Reward(e) => Some(e),
            Self::Env(e) => Some(e),
            _ => None,
        }
    }
}

impl From<SceneError> for OracleError {
    fn from(e: SceneError) -> Self {
        Self::Scene(e)
    }
}

impl From<DynamicsError> for OracleError {
    fn from(e: DynamicsError) -> Self {
        Self::Dynamics(e)
    }
}

impl From<RewardError> for OracleError {
    fn from(e: RewardError) -> Self {
        Self::Reward(e)
    }
}

impl From<EnvError> for OracleError {
    fn from(e: EnvError) -> Self {
        Self::Env(e)
    }
}

impl From<crate::env::SampleError> for OracleError {
    fn from(e: crate::env::SampleError) -> Self {
        Self::Env(e.into())
    }
}

/// Settings of one value-iteration solve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OracleConfig {
    /// Grid spacing `h` (> 0); 0.1 for the fixed-scene study, 0.25 for many scenes.
    pub grid: f32,
    /// Noise samples `K` per expectation (1..=[`MAX_SAMPLES`]).
    pub samples: usize,
    /// Discount factor in `[0, 1)`.
    pub gamma: f32,
    /// Constant subtracted from every step's backup (0 = the plain training objective).
    pub flat_cost: f32,
    /// Stop when the sup-norm change of `V` is below this (> 0).
    pub tolerance: f32,
    /// Stop after this many sweeps even if not converged (>= 1).
    pub max_iterations: usize,
    /// Seed of the noise sample set.
    pub seed: u64,
}

impl Default for OracleConfig {
    /// `h = 0.1`, 64 samples, `gamma = 0.9`, no flat cost, tolerance `1e-4`, 1000 sweeps.
    fn default() -> Self {
        Self {
            grid: 0.1,
            samples: 64,
            gamma: 0.9,
            flat_cost: 0.0,
            tolerance: 1e-4,
            max_iterations: 1000,
            seed: 0,
        }
    }
}

fn bad(name: &'static str, reason: String) -> OracleError {
    OracleError::InvalidConfig { name, reason }
}

impl OracleConfig {
    /// Checks every field's range (the grid size is checked against the scene later).
    pub fn validate(&self) -> Result<(), OracleError> {
        if !(self.grid.is_finite() && self.grid > 0.0) {
            return Err(bad("grid", format!("spacing {} must be > 0", self.grid)));
        }
        if self.samples == 0 || self.samples > MAX_SAMPLES {
            return Err(bad(
                "samples",
                format!("{} must be in 1..={MAX_SAMPLES}", self.samples),
            ));
        }
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return Err(bad("gamma", format!("{} must be in [0, 1)", self.gamma)));
        }
        if !self.flat_cost.is_finite() {
            return Err(bad(
                "flat_cost",
                format!("{} is not finite", self.flat_cost),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(bad(
                "tolerance",
                format!("{} must be finite and > 0", self.tolerance),
            ));
        }
        if self.max_iterations == 0 {
            return Err(bad("max_iterations", "need at least one sweep".into()));
        }
        Ok(())
    }
}
