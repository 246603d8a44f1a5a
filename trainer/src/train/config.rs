//! Training configuration: the paper's hyperparameter table as defaults, every choice explicit.

use policy_core::dynamics::Dynamics;
use policy_core::radius::DiameterRule;
use policy_core::reward::RewardParams;
use serde::{Deserialize, Serialize};

use crate::lipschitz::LipschitzMethod;
use crate::nn::loss::LossKind;

/// Largest side of the dual target's extra candidate grid (its points cost network calls).
pub const MAX_DUAL_GRID: usize = 15;

/// Most collision-witness depths the dual target takes (`--dual-depths`): each one adds a
/// candidate per atom and action to every target, so the cost grows with their number.
pub const MAX_WITNESS_DEPTHS: usize = 16;

/// Refuses more witness depths than [`MAX_WITNESS_DEPTHS`] (both recipes' check).
pub fn check_witness_count(depths: &[f32]) -> Result<(), String> {
    if depths.len() <= MAX_WITNESS_DEPTHS {
        Ok(())
    } else {
        Err(format!(
            "--dual-depths takes at most {MAX_WITNESS_DEPTHS} witness depths, got {}",
            depths.len()
        ))
    }
}

/// The learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum Algo {
    /// Deep Q-learning with a dueling head and prioritised replay (the paper's baseline).
    #[value(name = "dqn")]
    Dqn,
    /// Lipschitz-approximated Wasserstein distributionally robust DQN (Algorithm 1).
    #[value(name = "drdqn")]
    DrDqn,
}

impl Algo {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dqn => "dqn",
            Self::DrDqn => "drdqn",
        }
    }
}

/// How the Wasserstein radius is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RadiusChoice {
    /// A given radius (the paper's 0.067, or 0 for the sample-average target).
    Given(f32),
    /// Lemma 1 from the confidence `beta` and the training samples' diameter.
    Beta {
        /// Allowed risk: the true law lies in the ball with probability at least `1 - beta`.
        beta: f32,
        /// Exact hull diameter (paper) or the authors' `2 max ||w - mean||_inf`.
        rule: DiameterRule,
    },
}

impl RadiusChoice {
    /// The radius: the given one, or Lemma 1's from `samples`.
    pub fn resolve(self, samples: &[[f32; 2]]) -> Result<f32, policy_core::radius::RadiusError> {
        match self {
            Self::Given(e) => Ok(e),
            Self::Beta { beta, rule } => {
                policy_core::radius::radius_from_samples_vec(samples, rule, beta)
            }
        }
    }

    /// How the radius was chosen, e.g. `given 0.067` or `beta 0.1 (Exact)`.
    pub fn describe(self) -> String {
        match self {
            Self::Given(e) => format!("given {e}"),
            Self::Beta { beta, rule } => format!("beta {beta} ({rule:?})"),
        }
    }
}

/// Which reward Lipschitz constant enters `L_h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum RewardLipschitz {
    /// The paper's Theorem: `max(|r_goal|, |r_obs|) / (2 delta)` (5 for the paper's constants).
    Paper,
    /// policy-core's bound that also holds at map corners (7.07 for the paper's constants).
    Valid,
}

/// How the robust Bellman target is formed from the nominal samples (DRDQN).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
pub enum DrTarget {
    /// The paper's approximation: nominal mean minus the flat penalty `eps * L_h`.
    #[default]
    Lipschitz,
    /// The Wasserstein dual over a finite candidate set: state-dependent, no flat cost.
    Dual,
}

impl DrTarget {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lipschitz => "lipschitz",
            Self::Dual => "dual",
        }
    }
}

/// The candidate set `Z` of the dual target besides the nominal atoms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DualConfig {
    /// Collision witnesses per atom, obstacle and border at these depths, in units of the
    /// reward's tanh slope `delta` (0 = on the surface).
    pub witness_depths: Vec<f32>,
    /// Side of an optional square grid of extra candidates around each nominal next state
    /// (0 = none); they cost one target-network evaluation each.
    pub grid: usize,
    /// Spacing of that grid in metres.
    pub grid_spacing: f32,
}

impl Default for DualConfig {
    fn default() -> Self {
        Self {
            witness_depths: vec![0.0, 1.0, 2.0],
            grid: 0,
            grid_spacing: 0.25,
        }
    }
}

/// Shared and algorithm-specific hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// DQN or DRDQN.
    pub algo: Algo,
    /// Environment steps (one gradient step each after warm-up).
    pub steps: u64,
    /// Seed of every random choice of the run.
    pub seed: u64,
    /// Discount factor (paper: 0.9).
    pub gamma: f32,
    /// Adam learning rate (paper: 1e-4).
    pub lr: f32,
    /// Global gradient-norm clip, if any.
    pub clip_norm: Option<f32>,
    /// Minibatch size (paper: 32).
    pub batch: usize,
    /// Replay capacity (paper: 5000).
    pub replay_capacity: usize,
    /// Prioritised replay exponent (authors: 0.7).
    pub per_alpha: f64,
    /// Importance-sampling exponent at the start, annealed to 1 (authors: 0.5).
    pub per_beta_start: f64,
    /// Uniform replay instead of prioritised.
    pub uniform_replay: bool,
    /// Random steps before learning starts (authors: 1000).
    pub warmup: u64,
    /// Target network sync period Gamma (paper: 5000 DQN, 1500 DRDQN).
    pub sync_every: u64,
    /// Exploration rate at the start.
    pub eps_start: f32,
    /// Exploration rate after the decay.
    pub eps_end: f32,
    /// Fraction of training over which exploration decays linearly (paper: 3/4).
    pub eps_fraction: f32,
    /// Dueling head (paper: DQN yes; authors' DRDQN: no).
    pub dueling: bool,
    /// Double-DQN action selection in the DQN target (authors: yes).
    pub double_dqn: bool,
    /// Squared error (paper) or Huber.
    pub loss: LossKind,
    /// Hidden layer widths (paper: 150, 150).
    pub hidden: [usize; 2],
    /// Reward constants.
    pub reward: RewardParams,
    /// Robot dynamics.
    pub dynamics: Dynamics,
    /// Wasserstein radius (DRDQN).
    pub radius: RadiusChoice,
    /// Target-network Lipschitz estimator (DRDQN).
    pub lipschitz: LipschitzMethod,
    /// Reward Lipschitz constant used in `L_h`.
    pub reward_lipschitz: RewardLipschitz,
    /// Unbiased Monte Carlo subsample of the noise samples per target (DRDQN).
    pub dr_samples: Option<usize>,
    /// Compress the noise samples into K weighted k-means atoms (DRDQN).
    pub noise_atoms: Option<usize>,
    /// Episode length (paper: 50).
    pub episode_steps: usize,
    /// Lipschitz penalty (the paper) or Wasserstein dual (DRDQN).
    #[serde(default)]
    pub dr_target: DrTarget,
    /// Candidate set of the dual target.
    #[serde(default)]
    pub dual: DualConfig,
}

/// Largest replay memory (about 1 GB of transitions).
pub const MAX_REPLAY: usize = 10_000_000;

impl TrainConfig {
    /// The paper's settings for `algo`, with the authors' code filling what the paper omits.
    pub fn paper(algo: Algo) -> Self {
        let dqn = algo == Algo::Dqn;
        Self {
            algo,
            steps: if dqn { 10_000_000 } else { 240_000 },
            seed: 0,
            gamma: 0.9,
            lr: 1e-4,
            clip_norm: Some(10.0),
            batch: 32,
            replay_capacity: 5000,
            per_alpha: 0.7,
            per_beta_start: 0.5,
            uniform_replay: false,
            warmup: 1000,
            sync_every: if dqn { 5000 } else { 1500 },
            eps_start: 1.0,
            eps_end: 0.1,
            eps_fraction: 0.75,
            dueling: dqn,
            double_dqn: true,
            loss: LossKind::Mse,
            hidden: [150, 150],
            reward: RewardParams::default(),
            dynamics: Dynamics::default(),
            radius: RadiusChoice::Given(0.067),
            lipschitz: LipschitzMethod::LipSdpLayer,
            reward_lipschitz: RewardLipschitz::Paper,
            dr_samples: None,
            noise_atoms: None,
            episode_steps: 50,
            dr_target: DrTarget::Lipschitz,
            dual: DualConfig::default(),
        }
    }

    /// Checks every value a user can set; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be a positive finite number, got {v}"))
            }
        };
        if self.steps == 0 {
            return Err("steps must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!("gamma must be in [0, 1], got {}", self.gamma));
        }
        positive("lr", self.lr as f64)?;
        if let Some(c) = self.clip_norm {
            positive("clip_norm", c as f64)?;
        }
        if self.batch == 0 || self.replay_capacity < self.batch {
            return Err("batch must be >= 1 and at most the replay capacity".into());
        }
        if self.replay_capacity > MAX_REPLAY {
            return Err(format!(
                "replay capacity must be at most {MAX_REPLAY} transitions, got {}",
                self.replay_capacity
            ));
        }
        if self.batch > 65_536 {
            return Err(format!("batch must be at most 65536, got {}", self.batch));
        }
        if let Some(k) = self
            .dr_samples
            .into_iter()
            .chain(self.noise_atoms)
            .find(|&k| k > 1_000_000)
        {
            return Err(format!(
                "dr_samples and noise_atoms must be at most 1000000, got {k}"
            ));
        }
        if self.sync_every == 0 {
            return Err("sync_every must be at least 1".into());
        }
        for (name, v) in [("eps_start", self.eps_start), ("eps_end", self.eps_end)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        if !(0.0..=1.0).contains(&self.eps_fraction) {
            return Err("eps_fraction must be in [0, 1]".into());
        }
        if self.hidden.contains(&0) || self.episode_steps == 0 {
            return Err("hidden widths and episode_steps must be at least 1".into());
        }
        match self.radius {
            RadiusChoice::Given(e) if !(e.is_finite() && e >= 0.0) => {
                return Err(format!("epsilon must be finite and >= 0, got {e}"));
            }
            RadiusChoice::Beta { beta, .. } if !(beta > 0.0 && beta < 1.0) => {
                return Err(format!("beta must be in (0, 1), got {beta}"));
            }
            _ => {}
        }
        if self.dr_samples == Some(0) || self.noise_atoms == Some(0) {
            return Err("dr_samples and noise_atoms must be at least 1".into());
        }
        if self
            .dual
            .witness_depths
            .iter()
            .any(|d| !(d.is_finite() && *d >= 0.0))
        {
            return Err("dual witness depths must be finite and >= 0".into());
        }
        check_witness_count(&self.dual.witness_depths)?;
        if self.dual.grid > MAX_DUAL_GRID {
            return Err(format!(
                "dual grid side must be at most {MAX_DUAL_GRID}, got {}",
                self.dual.grid
            ));
        }
        if self.dual.grid > 0 {
            positive("dual grid_spacing", self.dual.grid_spacing as f64)?;
        }
        self.reward.validate().map_err(|e| format!("reward: {e}"))?;
        self.dynamics
            .validate()
            .map_err(|e| format!("dynamics: {e}"))?;
        Ok(())
    }

    /// Exploration rate at `step`: linear from `eps_start` to `eps_end` over `eps_fraction`.
    pub fn epsilon_at(&self, step: u64) -> f32 {
        let horizon = (self.steps as f64 * self.eps_fraction as f64).max(1.0);
        let t = (step as f64 / horizon).min(1.0) as f32;
        self.eps_start + (self.eps_end - self.eps_start) * t
    }
}
