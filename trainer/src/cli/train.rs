//! `wdrq train`'s flags: both recipes' settings and the choices they take.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use super::NoiseArgs;
use crate::fitted::FeatureMap;
use crate::lipschitz::LipschitzMethod;
use crate::train::{Algo, DrTarget, RewardLipschitz};

/// Training recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RecipeArg {
    /// Fitted Q: model-based targets for all moves of fresh states, shaping, double-Q,
    /// validation-selected (docs/LEARNING.md).
    Fitted,
    /// The paper's stated recipe: epsilon-greedy transitions, prioritised replay, target syncs.
    Paper,
}

/// Budget preset of the fitted recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrainPresetArg {
    /// The main job.
    Main,
    /// The longer recipe.
    Long,
}

/// Shaping potential of the fitted recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ShapingArg {
    /// No shaping.
    Off,
    /// Straight-line distance to the goal.
    Straight,
    /// Shortest route around the obstacles grown by `--shaping-margin`.
    Geodesic,
}

/// Sample-set diameter rule for Lemma 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DiameterArg {
    /// Exact diameter (convex hull), as the paper's Lemma states.
    Exact,
    /// The authors' code: `2 * max ||w - mean||_inf`.
    Authors,
}

/// Loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LossArg {
    /// Squared TD error (the paper).
    Mse,
    /// Huber with delta 1.
    Huber,
}

/// `wdrq train`.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Training recipe: `fitted` (default) or the paper's stated recipe.
    #[arg(long, value_enum, default_value_t = RecipeArg::Fitted)]
    pub recipe: RecipeArg,
    /// Learner.
    #[arg(long, value_enum, default_value_t = Algo::DrDqn)]
    pub algo: Algo,
    /// Wasserstein radius (paper: 0.067; 0 gives the sample-average target).
    #[arg(long, conflicts_with = "beta")]
    pub epsilon: Option<f32>,
    /// Compute the radius from Lemma 1 with this confidence (paper: 0.1).
    #[arg(long)]
    pub beta: Option<f32>,
    /// Diameter rule for `--beta`.
    #[arg(long, value_enum, default_value_t = DiameterArg::Exact)]
    pub diameter: DiameterArg,
    /// Lipschitz estimator for the target network.
    #[arg(long, value_enum, default_value_t = LipschitzMethod::LipSdpLayer)]
    pub lipschitz: LipschitzMethod,
    /// Reward Lipschitz constant in `L_h`.
    #[arg(long, value_enum, default_value_t = RewardLipschitz::Paper)]
    pub reward_lipschitz: RewardLipschitz,
    /// Robust target: the Wasserstein dual (default: safer at a higher goal rate in
    /// docs/RESULTS.md) or the paper's Lipschitz penalty.
    #[arg(long, value_enum, default_value_t = DrTarget::Dual)]
    pub dr_target: DrTarget,
    /// Dual target: collision-witness depths in units of the reward's delta, comma-separated
    /// (at most 16).
    #[arg(long, value_name = "D,D,...", value_delimiter = ',', default_values_t = [0.0, 1.0, 2.0])]
    pub dual_depths: Vec<f32>,
    /// Dual target: side of an extra square grid of candidates around each next state.
    #[arg(long, value_name = "G", default_value_t = 0)]
    pub dual_grid: usize,
    /// Dual target: spacing of that grid in metres.
    #[arg(long, value_name = "M", default_value_t = 0.25)]
    pub dual_grid_spacing: f32,
    /// Training noise samples.
    #[command(flatten)]
    pub noise: NoiseArgs,
    /// Scene generator: authors, uniform, uniform:MIN_SEP, or a TOML/JSON scene file.
    #[arg(long, default_value = "authors")]
    pub scenes: String,
    /// Environment steps (fitted recipe: gradient steps; default: the preset's budget).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Fitted recipe: budget preset, `main` (3,000 steps, about 4 min on 2 cores) or `long`
    /// (12,000 steps, about 17 min); `--steps` overrides it.
    #[arg(long, value_enum, default_value_t = TrainPresetArg::Main)]
    pub preset: TrainPresetArg,
    /// Seed of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Unbiased Monte Carlo subsample of K noise samples per DR target.
    #[arg(long, value_name = "K")]
    pub dr_samples: Option<usize>,
    /// Compress the noise samples into K weighted k-means atoms (radius grows by the
    /// transport cost).
    #[arg(long, value_name = "K")]
    pub noise_atoms: Option<usize>,
    /// Use every noise sample in the DR target (overrides the main job's atoms).
    #[arg(long, conflicts_with = "noise_atoms")]
    pub full_samples: bool,
    /// Adam learning rate.
    #[arg(long)]
    pub lr: Option<f32>,
    /// Minibatch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Target sync period Gamma.
    #[arg(long)]
    pub sync_every: Option<u64>,
    /// Replay capacity.
    #[arg(long)]
    pub replay: Option<usize>,
    /// Random warm-up steps.
    #[arg(long)]
    pub warmup: Option<u64>,
    /// Loss.
    #[arg(long, value_enum)]
    pub loss: Option<LossArg>,
    /// Force a dueling head on (or, with `--no-dueling`, off).
    #[arg(long, conflicts_with = "no_dueling")]
    pub dueling: bool,
    /// Force a plain head.
    #[arg(long)]
    pub no_dueling: bool,
    /// Plain max in the DQN target instead of Double DQN.
    #[arg(long)]
    pub no_double: bool,
    /// Uniform replay instead of prioritised.
    #[arg(long)]
    pub uniform_replay: bool,
    /// Fitted recipe: final learning rate (linear decay from `--lr`, default 1e-3).
    #[arg(long)]
    pub lr_end: Option<f32>,
    /// Fitted recipe: gradient updates per step (the extra ones on rows of the target memory;
    /// default 16).
    #[arg(long)]
    pub updates: Option<usize>,
    /// Fitted recipe: batches of computed targets kept for the extra updates (default 16).
    #[arg(long)]
    pub memory_batches: Option<usize>,
    /// Fitted recipe: greedy walkers whose states fill that many rows of each batch.
    #[arg(long)]
    pub walkers: Option<usize>,
    /// Fitted recipe: probability of a random move for the walkers.
    #[arg(long)]
    pub walker_epsilon: Option<f32>,
    /// Fitted recipe: share of the fresh rows drawn within 3 m of an obstacle.
    #[arg(long)]
    pub near_obstacle_fraction: Option<f32>,
    /// Fitted recipe: goal-distance bound of the freshly generated states.
    #[arg(long)]
    pub fresh_lambda: Option<f32>,
    /// Fitted recipe: Polyak rate of the target network per step.
    #[arg(long)]
    pub tau: Option<f32>,
    /// Fitted recipe: grow the radius by the noise atoms' transport cost to the samples, so
    /// the ball around the atoms contains the ball around the samples (default: the ball is
    /// centred on the atoms).
    #[arg(long)]
    pub transport_radius: bool,
    /// Fitted recipe: shaping potential (off, straight, geodesic).
    #[arg(long, value_enum)]
    pub shaping: Option<ShapingArg>,
    /// Fitted recipe: learn `(Q - Phi(s)) / max(Phi(s), F)` (default: `Q - Phi(s)`, unscaled).
    #[arg(long, value_name = "F")]
    pub scale_floor: Option<f32>,
    /// Fitted recipe: clearance in metres the geodesic potential adds to obstacle radii.
    #[arg(long)]
    pub shaping_margin: Option<f32>,
    /// Fitted recipe: cap on the bootstrapped shaped value (default 0).
    #[arg(long, conflicts_with = "no_bootstrap_cap")]
    pub bootstrap_cap: Option<f32>,
    /// Fitted recipe: the goal's reward counts once (the paper's stated target) instead of
    /// every step after reaching it (absorbing, as the authors' published nets were trained).
    #[arg(long)]
    pub terminal_goal: bool,
    /// Fitted recipe: no cap on the bootstrapped shaped value.
    #[arg(long)]
    pub no_bootstrap_cap: bool,
    /// Fitted recipe: extra loss weight on the action gaps (0: plain squared error).
    #[arg(long)]
    pub gap_weight: Option<f32>,
    /// Fitted recipe: input features.
    #[arg(long, value_enum)]
    pub features: Option<FeatureMap>,
    /// Fitted recipe: steps between validations (0: keep the last network).
    #[arg(long)]
    pub validate_every: Option<u64>,
    /// Fitted recipe: episodes per validation (validation seeds, never the evaluation's).
    #[arg(long)]
    pub validate_episodes: Option<usize>,
    /// Fitted recipe: collision weight of the validation score `reached - w * collided`.
    #[arg(long)]
    pub collision_weight: Option<f64>,
    /// Output model file.
    #[arg(long, default_value = "wdrq-out/drdqn.wdrq")]
    pub out: PathBuf,
    /// Minutes between checkpoints.
    #[arg(long, default_value_t = 2.0)]
    pub checkpoint_minutes: f64,
    /// Continue from the checkpoint next to `--out`.
    #[arg(long)]
    pub resume: bool,
    /// Evaluation episodes after training (0 skips).
    #[arg(long, default_value_t = 10_000)]
    pub eval_episodes: usize,
    /// Noise covariance of the post-training evaluation.
    #[arg(long, default_value_t = 0.15)]
    pub eval_noise_cov: f32,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}
