//! The fitted-Q recipe's settings: every lever of docs/LEARNING.md is a field, and the
//! defaults are the shipped recipe.

use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use serde::{Deserialize, Serialize};

use super::features::FeatureMap;
use super::shaping::Shaping;
use crate::train::RadiusChoice;

/// Gradient steps of the main job's fitted run (see the README for its wall time).
pub const MAIN_JOB_FITTED_STEPS: u64 = 3000;

/// Gradient steps of `wdrq train --preset long`, the longer recipe (docs/LEARNING.md).
pub const LONG_FITTED_STEPS: u64 = 12_000;

/// Settings of a fitted-Q run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedConfig {
    /// Gradient steps.
    pub steps: u64,
    /// Seed of every random choice of the run.
    pub seed: u64,
    /// Discount factor (paper: 0.9).
    pub gamma: f32,
    /// States per step whose targets are computed; each gets a target for every move.
    pub batch: usize,
    /// Gradient updates per step: the first on the step's fresh batch, the others on
    /// `batch` rows drawn from the target memory (targets are the costly part; a row's
    /// targets stay useful for a few steps because the target network moves slowly).
    pub updates: usize,
    /// Batches of targets kept in the target memory (1: only the current one).
    pub memory_batches: usize,
    /// Greedy walkers whose states fill `batch - fresh` rows of every batch.
    pub walkers: usize,
    /// Probability that a walker takes a random move instead of the greedy one.
    pub walker_epsilon: f32,
    /// Share of the fresh rows drawn within 3 m of an obstacle's surface.
    pub near_obstacle_fraction: f32,
    /// Goal-distance bound `lambda` of the freshly generated states.
    pub fresh_lambda: f32,
    /// Weighted k-means atoms the noise samples are compressed into for the targets.
    pub atoms: usize,
    /// Wasserstein radius of the robust target (0: the nominal expectation).
    pub radius: RadiusChoice,
    /// Grow the radius by the atoms' transport cost to the samples, so the ball around the
    /// atoms contains the ball around the samples (off: the ball is centred on the atoms).
    pub transport_in_radius: bool,
    /// Collision-witness depths of the dual, in units of the reward's `delta`.
    pub witness_depths: Vec<f32>,
    /// Adam learning rate at the start.
    pub lr_start: f32,
    /// Adam learning rate at the end (linear decay).
    pub lr_end: f32,
    /// Global gradient-norm clip, if any.
    pub clip_norm: Option<f32>,
    /// Polyak rate of the target network per step.
    pub tau: f32,
    /// Potential-based shaping and its potential.
    pub shaping: Shaping,
    /// Per-state value scale: the network learns `(Q - Phi(s)) / max(Phi(s), floor)`
    /// (None: scale 1). A positive per-state scale leaves the argmax unchanged and makes the
    /// action gaps far from the goal as large as near it.
    pub scale_floor: Option<f32>,
    /// Double-Q: the online network picks the bootstrap action, the target network values it.
    pub double_q: bool,
    /// The goal is absorbing: reaching it is worth its reward every step after,
    /// `r(z) / (1 - gamma)` (the authors' as-trained nets never masked the goal), instead
    /// of the reward once. Collisions stay terminal.
    pub absorbing_goal: bool,
    /// Upper bound on the bootstrapped shaped value (`V - Phi`), if any.
    pub bootstrap_cap: Option<f32>,
    /// Extra loss weight on the errors' differences between actions of one state.
    pub gap_weight: f32,
    /// Input features the network is trained on (folded into the first layer at export).
    pub features: FeatureMap,
    /// Gradient steps between validation evaluations (0: never; the last network is kept).
    pub validate_every: u64,
    /// Episodes of each validation evaluation.
    pub validate_episodes: usize,
    /// Collision weight of the validation score `reached - w * collided`.
    pub collision_weight: f64,
    /// Hidden layer widths (paper: 150, 150).
    pub hidden: [usize; 2],
    /// Reward constants.
    pub reward: RewardParams,
    /// Robot dynamics.
    pub dynamics: Dynamics,
}

impl FittedConfig {
    /// The shipped recipe (docs/LEARNING.md) at `steps` gradient steps.
    pub fn recipe(steps: u64) -> Self {
        Self {
            steps,
            seed: 0,
            gamma: 0.9,
            batch: 256,
            updates: 16,
            memory_batches: 16,
            walkers: 192,
            walker_epsilon: 0.0,
            near_obstacle_fraction: 0.0,
            fresh_lambda: 28.0,
            atoms: 16,
            radius: RadiusChoice::Given(0.067),
            transport_in_radius: false,
            witness_depths: vec![0.0, 1.0, 2.0],
            lr_start: 1e-3,
            lr_end: 3e-4,
            clip_norm: Some(10.0),
            tau: 0.01,
            shaping: Shaping::Straight,
            scale_floor: None,
            double_q: true,
            absorbing_goal: true,
            bootstrap_cap: Some(0.0),
            gap_weight: 4.0,
            features: FeatureMap::Relative,
            validate_every: 250,
            validate_episodes: 2000,
            collision_weight: 3.0,
            hidden: [150, 150],
            reward: RewardParams::default(),
            dynamics: Dynamics::default(),
        }
    }

    /// Checks every value a user can set; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let finite_in = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} must be in [{lo}, {hi}], got {v}"))
            }
        };
        if self.steps == 0 {
            return Err("steps must be at least 1".into());
        }
        finite_in("gamma", self.gamma as f64, 0.0, 1.0)?;
        if self.absorbing_goal && self.gamma >= 0.999 {
            return Err(format!(
                "an absorbing goal needs gamma below 0.999, got {}",
                self.gamma
            ));
        }
        if self.batch == 0 || self.batch > 65_536 {
            return Err(format!("batch must be in [1, 65536], got {}", self.batch));
        }
        if self.updates == 0 || self.updates > 1024 {
            return Err(format!(
                "updates must be in [1, 1024], got {}",
                self.updates
            ));
        }
        if self.memory_batches == 0 || self.memory_batches > 4096 {
            return Err(format!(
                "memory_batches must be in [1, 4096], got {}",
                self.memory_batches
            ));
        }
        if self.walkers > self.batch {
            return Err(format!(
                "walkers ({}) must be at most the batch ({})",
                self.walkers, self.batch
            ));
        }
        finite_in("walker_epsilon", self.walker_epsilon as f64, 0.0, 1.0)?;
        finite_in(
            "near_obstacle_fraction",
            self.near_obstacle_fraction as f64,
            0.0,
            1.0,
        )?;
        finite_in("fresh_lambda", self.fresh_lambda as f64, 0.0, 1e6)?;
        if self.atoms == 0 || self.atoms > crate::train::target::MAX_DUAL_ATOMS {
            return Err(format!(
                "atoms must be in [1, {}], got {}",
                crate::train::target::MAX_DUAL_ATOMS,
                self.atoms
            ));
        }
        match self.radius {
            RadiusChoice::Given(e) => finite_in("epsilon", e as f64, 0.0, 1e3)?,
            RadiusChoice::Beta { beta, .. } if !(beta > 0.0 && beta < 1.0) => {
                return Err(format!("beta must be in (0, 1), got {beta}"));
            }
            RadiusChoice::Beta { .. } => {}
        }
        if self
            .witness_depths
            .iter()
            .any(|d| !(d.is_finite() && *d >= 0.0))
        {
            return Err("witness depths must be finite and >= 0".into());
        }
        crate::train::config::check_witness_count(&self.witness_depths)?;
        finite_in("lr_start", self.lr_start as f64, 1e-9, 1.0)?;
        finite_in("lr_end", self.lr_end as f64, 1e-9, 1.0)?;
        if let Some(c) = self.clip_norm {
            finite_in("clip_norm", c as f64, 1e-9, 1e9)?;
        }
        finite_in("tau", self.tau as f64, 1e-6, 1.0)?;
        if let Some(c) = self.bootstrap_cap {
            finite_in("bootstrap_cap", c as f64, -1e3, 1e3)?;
        }
        if let Shaping::Geodesic { margin } = self.shaping {
            finite_in("shaping margin", margin as f64, 0.0, 100.0)?;
        }
        if let Some(f) = self.scale_floor {
            finite_in("scale_floor", f as f64, 1e-3, 1e3)?;
        }
        finite_in("gap_weight", self.gap_weight as f64, 0.0, 1e3)?;
        if self.validate_every > 0 && self.validate_episodes == 0 {
            return Err("validate_episodes must be at least 1 when validating".into());
        }
        if self.validate_episodes > 1_000_000 {
            return Err(format!(
                "validate_episodes must be at most 1000000, got {}",
                self.validate_episodes
            ));
        }
        finite_in("collision_weight", self.collision_weight, 0.0, 1e3)?;
        if self.hidden.contains(&0) || self.hidden.iter().any(|&h| h > 4096) {
            return Err(format!(
                "hidden widths must be in [1, 4096], got {:?}",
                self.hidden
            ));
        }
        self.reward.validate().map_err(|e| format!("reward: {e}"))?;
        self.dynamics
            .validate()
            .map_err(|e| format!("dynamics: {e}"))?;
        Ok(())
    }

    /// Learning rate at `step`: linear from `lr_start` to `lr_end`.
    pub fn lr_at(&self, step: u64) -> f32 {
        let t = (step as f64 / self.steps.max(1) as f64).min(1.0) as f32;
        self.lr_start + (self.lr_end - self.lr_start) * t
    }

    /// The value of a next state in the goal with reward `r`: `r`, or `r / (1 - gamma)`
    /// when the goal is absorbing.
    pub fn goal_value(&self, r: f32) -> f32 {
        if self.absorbing_goal {
            r / (1.0 - self.gamma)
        } else {
            r
        }
    }

    /// Rows of every batch drawn fresh from the scene generator.
    pub fn fresh_rows(&self) -> usize {
        self.batch - self.walkers
    }
}
