//! Greedy-policy evaluation over many random episodes (paper Tables I and II).
//!
//! Episodes are grouped into fixed-size chunks that rayon runs in parallel; each episode
//! draws everything from [`episode_rng`]`(seed, index)` and chunk results are merged in
//! chunk order, so the report is bit-identical for any number of threads.

use super::episode::STATE_LEN;
use super::{
    episode_rng, Env, EnvError, Mode, SampleError, SceneGenerator, EPISODE_STEPS, EVAL_LAMBDA,
};
use crate::noise::NoiseSource;
use crate::rng::mix64;
use policy_core::actions::{MOVE_ACTIONS, NULL_ACTION};
use policy_core::dynamics::Dynamics;
use policy_core::mlp::F32Mlp;
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Region, Scene};
use rayon::prelude::*;

/// Episodes per parallel work item; fixed so results do not depend on the thread count.
const CHUNK: usize = 64;

/// Most episodes one evaluation runs (1e8 full episodes take hours here; beyond that a
/// count is a typo, and its bookkeeping would not fit in memory).
pub const MAX_EPISODES: usize = 100_000_000;

/// Evaluation settings beyond the scene, noise and model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalConfig {
    /// Number of episodes.
    pub episodes: usize,
    /// Goal-distance bound passed to the generator.
    pub lambda: f32,
    /// Step limit per episode.
    pub max_steps: usize,
    /// Master seed.
    pub seed: u64,
}

impl EvalConfig {
    /// The authors' settings: `lambda = 20`, 50 steps.
    pub fn new(episodes: usize, seed: u64) -> Self {
        Self {
            episodes,
            lambda: EVAL_LAMBDA,
            max_steps: EPISODE_STEPS,
            seed,
        }
    }
}

/// Outcome statistics of an evaluation run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalReport {
    /// Number of episodes run.
    pub episodes: usize,
    /// Fraction that ended in the goal.
    pub reached: f64,
    /// Fraction that ended in an obstacle or outside the map.
    pub collided: f64,
    /// Fraction that did neither within the step limit.
    pub wandered: f64,
    /// Episodes that ended in the goal.
    pub reached_count: usize,
    /// Episodes that ended in a collision.
    pub collided_count: usize,
    /// Episodes that wandered.
    pub wandered_count: usize,
    /// Mean total undiscounted smoothed reward per episode.
    pub reward_mean: f64,
    /// Population standard deviation (divisor `n`) of the total reward.
    pub reward_std: f64,
    /// Mean steps of the episodes that reached the goal; `None` if none did.
    pub mean_steps_to_goal: Option<f64>,
    /// Mean steps over all episodes (the simulation work done per episode).
    pub mean_steps: f64,
}

/// Per-chunk partial results; merged with Chan et al.'s parallel variance formula.
#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: u64,
    mean: f64,
    m2: f64,
    reached: u64,
    collided: u64,
    goal_steps: u64,
    steps: u64,
}

impl Acc {
    fn push(&mut self, total: f64, region: Region, steps: usize) {
        self.n += 1;
        let d = total - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (total - self.mean);
        self.steps += steps as u64;
        match region {
            Region::Goal => {
                self.reached += 1;
                self.goal_steps += steps as u64;
            }
            Region::Collision => self.collided += 1,
            Region::Free => {}
        }
    }

    fn merge(self, o: Self) -> Self {
        if o.n == 0 {
            return self;
        }
        if self.n == 0 {
            return o;
        }
        let n = self.n + o.n;
        let d = o.mean - self.mean;
        Self {
            n,
            mean: self.mean + d * (o.n as f64 / n as f64),
            m2: self.m2 + o.m2 + d * d * (self.n as f64 * o.n as f64 / n as f64),
            reached: self.reached + o.reached,
            collided: self.collided + o.collided,
            goal_steps: self.goal_steps + o.goal_steps,
            steps: self.steps + o.steps,
        }
    }
}

/// `wdrq eval --json` output.
#[derive(Debug, serde::Serialize)]
pub struct EvalOutput {
    /// Model file.
    pub model: String,
    /// Inference path used.
    pub quant: &'static str,
    /// Whether a float model was quantized for this run.
    pub quantized_on_the_fly: bool,
    /// The figures.
    pub report: EvalReport,
}

/// Evaluates `policy` for `episodes` episodes with the authors' settings
/// ([`EvalConfig::new`]: `lambda = 20`, 50 steps).
///
/// The policy sees raw (un-normalised) states and is only asked in non-terminal states;
/// it may return any action index below `ACTION_COUNT`.
pub fn evaluate(
    policy: &(dyn Fn(&[f32; STATE_LEN]) -> usize + Sync),
    episodes: usize,
    generator: &SceneGenerator,
    noise: &NoiseSource,
    reward: &RewardParams,
    dynamics: &Dynamics,
    seed: u64,
) -> Result<EvalReport, EnvError> {
    let config = EvalConfig::new(episodes, seed);
    evaluate_with(policy, &config, generator, noise, reward, dynamics)
}

/// [`evaluate`] with explicit `lambda`, step limit and seed.
pub fn evaluate_with(
    policy: &(dyn Fn(&[f32; STATE_LEN]) -> usize + Sync),
    config: &EvalConfig,
    generator: &SceneGenerator,
    noise: &NoiseSource,
    reward: &RewardParams,
    dynamics: &Dynamics,
) -> Result<EvalReport, EnvError> {
    let batch = |states: &[[f32; STATE_LEN]], actions: &mut [usize]| {
        for (s, a) in states.iter().zip(actions.iter_mut()) {
            *a = policy(s);
        }
    };
    evaluate_batched(&batch, config, generator, noise, reward, dynamics)
}

/// A policy that fills `actions[i]` for `states[i]`; both slices have the same length
/// (at most 64 rows), so a network can use one matrix product per call.
pub type BatchPolicy<'a> = dyn Fn(&[[f32; STATE_LEN]], &mut [usize]) + Sync + 'a;

/// [`evaluate_with`] for a batched policy: the episodes of each chunk run in lockstep and
/// the policy is called once per step for all of them that are in a non-terminal state.
///
/// Every episode still draws from its own generator in the same order, so for a policy
/// that acts row by row the report equals [`evaluate_with`]'s exactly.
pub fn evaluate_batched(
    policy: &BatchPolicy<'_>,
    config: &EvalConfig,
    generator: &SceneGenerator,
    noise: &NoiseSource,
    reward: &RewardParams,
    dynamics: &Dynamics,
) -> Result<EvalReport, EnvError> {
    if config.episodes == 0 || config.episodes > MAX_EPISODES {
        return Err(EnvError::InvalidConfig {
            name: "episodes",
            reason: format!("need 1 to {MAX_EPISODES} episodes, got {}", config.episodes),
        });
    }
    if !(config.lambda.is_finite() && config.lambda >= 0.0) {
        return Err(EnvError::Sample(SampleError::InvalidLambda {
            lambda: config.lambda,
        }));
    }
    generator.validate()?;
    noise
        .validate()
        .map_err(|e| EnvError::Noise(e.to_string()))?;
    // Built once to validate dynamics, reward and step limit before spawning work.
    let template = Env::new(
        Scene::paper_default(),
        Point::zeros(),
        *dynamics,
        *reward,
        Mode::Eval,
    )?
    .with_max_steps(config.max_steps)?;
    let run = ChunkRunner {
        policy,
        template: &template,
        generator,
        noise,
        config,
    };
    let chunks = config.episodes.div_ceil(CHUNK);
    let parts: Vec<Result<Acc, EnvError>> = (0..chunks)
        .into_par_iter()
        .map(|c| run.chunk(c * CHUNK..((c + 1) * CHUNK).min(config.episodes)))
        .collect();
    let mut total = Acc::default();
    for part in parts {
        total = total.merge(part?);
    }
    Ok(report(&total, config.episodes))
}

/// Everything a chunk of episodes needs, shared read-only by all workers.
struct ChunkRunner<'a, 'p> {
    policy: &'a BatchPolicy<'p>,
    template: &'a Env,
    generator: &'a SceneGenerator,
    noise: &'a NoiseSource,
    config: &'a EvalConfig,
}

impl ChunkRunner<'_, '_> {
    /// Runs episodes `range` in lockstep; buffers are allocated per chunk, not per step.
    fn chunk(&self, range: std::ops::Range<usize>) -> Result<Acc, EnvError> {
        let n = range.len();
        let mut envs = Vec::with_capacity(n);
        let mut rngs = Vec::with_capacity(n);
        for index in range {
            let mut rng = episode_rng(self.config.seed, index as u64);
            let (scene, start) = self.generator.sample(&mut rng, self.config.lambda)?;
            let mut env = self.template.clone();
            env.reset(scene, start)?;
            envs.push(env);
            rngs.push(rng);
        }
        let mut totals = vec![0.0_f64; n];
        let mut active: Vec<usize> = (0..n).collect();
        let mut asked = Vec::with_capacity(n);
        let mut states = Vec::with_capacity(n);
        let mut actions = vec![0_usize; n];
        while !active.is_empty() {
            asked.clear();
            states.clear();
            for &e in &active {
                // Terminal states get the null action anyway; skipping the network saves time.
                if !envs[e].in_terminal() {
                    asked.push(e);
                    states.push(envs[e].state());
                }
            }
            if !states.is_empty() {
                (self.policy)(&states, &mut actions[..states.len()]);
            }
            let mut next_asked = asked.iter().zip(&actions).peekable();
            for &e in &active {
                let action = match next_asked.peek() {
                    Some(&(&a, &act)) if a == e => {
                        next_asked.next();
                        act
                    }
                    _ => NULL_ACTION,
                };
                let w = self.noise.sample(&mut rngs[e]);
                totals[e] += f64::from(envs[e].step(action, w)?.reward);
            }
            active.retain(|&e| !envs[e].is_done());
        }
        let mut acc = Acc::default();
        for (env, total) in envs.iter().zip(totals) {
            acc.push(total, env.region(), env.steps());
        }
        Ok(acc)
    }
}

fn report(acc: &Acc, episodes: usize) -> EvalReport {
    let n = acc.n.max(1) as f64;
    let wandered = acc.n - acc.reached - acc.collided;
    EvalReport {
        episodes,
        reached: acc.reached as f64 / n,
        collided: acc.collided as f64 / n,
        wandered: wandered as f64 / n,
        reached_count: acc.reached as usize,
        collided_count: acc.collided as usize,
        wandered_count: wandered as usize,
        reward_mean: acc.mean,
        reward_std: (acc.m2 / n).max(0.0).sqrt(),
        mean_steps_to_goal: (acc.reached > 0).then(|| acc.goal_steps as f64 / acc.reached as f64),
        mean_steps: acc.steps as f64 / n,
    }
}

/// The paper's greedy policy of a float network: the best movement action.
pub fn mlp_policy<'a, const H1: usize, const H2: usize, const O: usize>(
    mlp: &'a F32Mlp<'a, STATE_LEN, H1, H2, O>,
) -> impl Fn(&[f32; STATE_LEN]) -> usize + Sync + 'a {
    move |s| policy_core::actions::policy_action(&mlp.q_values(s), false)
}

/// A stateless baseline that picks one of the 8 movement actions uniformly.
///
/// The action is a hash of the seed and the state's bits, so it needs no mutable RNG (and
/// stays deterministic under parallel evaluation); with noise every state is new, so the
/// choices behave as independent uniform draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RandomPolicy {
    /// Seed mixed into every hash.
    pub seed: u64,
}

impl RandomPolicy {
    /// A baseline with the given seed.
    pub fn new(seed: u64) -> Self {
        Self { seed }
    }

    /// A movement action in `0..MOVE_ACTIONS`.
    pub fn act(&self, state: &[f32; STATE_LEN]) -> usize {
        let mut h = mix64(self.seed);
        for v in state {
            h = mix64(h ^ u64::from(v.to_bits()));
        }
        // High bits of the mixer output are the best distributed.
        ((h >> 32) % MOVE_ACTIONS as u64) as usize
    }
}
