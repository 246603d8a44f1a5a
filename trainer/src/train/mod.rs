//! The training loop: DQN and DRDQN (Algorithm 1, with the Lipschitz or the dual target).
//!
//! Every random choice derives from the run seed and a counter (the step or the episode
//! index), so a run is reproducible from its seed and a checkpoint needs no RNG state: resuming
//! at step `k` draws exactly what the uninterrupted run would have drawn.

pub mod atoms;
pub mod checkpoint;
pub mod config;
pub mod dual;
pub mod lipschitz_state;
pub mod log;
pub mod target;

use policy_core::actions::{policy_action, MOVE_ACTIONS, NULL_ACTION};
use policy_core::radius::RadiusError;
use policy_core::scene::Bounds;
use policy_core::state::InputNorm;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::env::{episode_rng, Env, Lambda, Mode, SceneGenerator, SimRng};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::loss::q_loss;
use crate::nn::mlp::{Head, Mlp, TileScratch, Workspace};
use crate::nn::{Grads, NnError};
use crate::noise::{NoiseSamples, NoiseSource};
use crate::replay::{ReplayBuffer, ReplayConfig, ReplayMode, SampleBatch, Transition, WeightNorm};

pub use atoms::NoiseAtoms;
pub use config::{Algo, DrTarget, DualConfig, RadiusChoice, RewardLipschitz, TrainConfig};
pub use lipschitz_state::LipschitzState;
pub use log::TrainLog;
use target::{dqn_targets, dr_targets, DrContext, DualTables, Robust, STATE};

const STEP_SALT: u64 = 0x5354_4550_0000_0001;
const EPISODE_SALT: u64 = 0x4550_4953_0000_0002;
const ATOM_SALT: u64 = 0x4154_4f4d_0000_0003;

/// Why training cannot start or go on.
#[derive(Debug)]
#[non_exhaustive]
pub enum TrainError {
    /// A configuration value is invalid (the message names it).
    Config(String),
    /// The network, optimiser or loss rejected its input.
    Nn(NnError),
    /// The environment failed (scene sampling, invalid scene).
    Env(crate::env::EnvError),
    /// The replay memory rejected a transition or a batch.
    Replay(crate::replay::ReplayError),
    /// The Wasserstein radius could not be computed from the samples.
    Radius(RadiusError),
    /// The Lipschitz estimator failed.
    Lipschitz(crate::lipschitz::LipschitzError),
    /// Reading or writing a checkpoint failed.
    Checkpoint(String),
    /// The caller stopped the run (an embedding program's progress hook, e.g. Ctrl-C in
    /// Python) after `step` steps; the checkpoint written then keeps the work.
    Stopped {
        /// Steps done when the run stopped.
        step: u64,
    },
}

impl std::fmt::Display for TrainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Config(m) => write!(f, "invalid training configuration: {m}"),
            Self::Nn(e) => write!(f, "network: {e}"),
            Self::Env(e) => write!(f, "environment: {e}"),
            Self::Replay(e) => write!(f, "replay memory: {e}"),
            Self::Radius(e) => write!(f, "Wasserstein radius: {e}"),
            Self::Lipschitz(e) => write!(f, "Lipschitz estimate: {e}"),
            Self::Checkpoint(m) => write!(f, "checkpoint: {m}"),
            Self::Stopped { step } => write!(f, "stopped by the caller after {step} steps"),
        }
    }
}

impl std::error::Error for TrainError {}

macro_rules! from_error {
    ($($variant:ident($ty:ty)),*) => {$(
        impl From<$ty> for TrainError {
            fn from(e: $ty) -> Self {
                Self::$variant(e)
            }
        }
    )*};
}

from_error!(
    Nn(NnError),
    Env(crate::env::EnvError),
    Replay(crate::replay::ReplayError),
    Radius(RadiusError),
    Lipschitz(crate::lipschitz::LipschitzError)
);

impl From<crate::env::SampleError> for TrainError {
    fn from(e: crate::env::SampleError) -> Self {
        Self::Env(e.into())
    }
}

/// The part of the trainer that a checkpoint stores.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerState {
    /// The configuration the run started with.
    pub config: TrainConfig,
    /// Environment steps done.
    pub step: u64,
    /// Episodes started.
    pub episode: u64,
    /// The online Q-network.
    pub online: Mlp,
    /// The target Q-network.
    pub target: Mlp,
    /// Optimiser state.
    pub adam: Adam,
    /// Replay memory.
    pub replay: ReplayBuffer,
    /// Training curves so far.
    pub log: TrainLog,
    /// The current Lipschitz constants and penalty.
    pub lipschitz: LipschitzState,
    /// Training seconds before the current process (resumed runs add up).
    pub seconds_before: f64,
}

/// A running training job.
pub struct Trainer {
    state: TrainerState,
    generator: SceneGenerator,
    samples: NoiseSamples,
    env_noise: NoiseSource,
    atoms: NoiseAtoms,
    epsilon_radius: f32,
    norm: InputNorm<STATE>,
    env: Option<Env>,
    episode_return: f32,
    work: Work,
    started: std::time::Instant,
}

#[derive(Default)]
struct Work {
    ws: Workspace,
    ws_next: Workspace,
    act_ws: Workspace,
    tiles: TileScratch,
    grads: Option<Grads>,
    batch: SampleBatch,
    xs: Vec<f32>,
    xn: Vec<f32>,
    targets: Vec<f32>,
    target_q: Vec<f32>,
    online_next: Vec<f32>,
    dq: Vec<f32>,
    td: Vec<f32>,
    sub_atoms: Option<NoiseAtoms>,
    dual_tables: Option<DualTables>,
    loss_sum: f64,
    loss_count: u64,
}

/// What one call to [`Trainer::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Whether an episode ended with this step.
    pub episode_done: bool,
    /// Whether this step was at an episode boundary (a safe point to checkpoint).
    pub at_boundary: bool,
}

/// The layer widths and head a configuration's networks have.
fn network_shape(config: &TrainConfig) -> (Vec<usize>, Head) {
    let head = if config.dueling {
        Head::Dueling
    } else {
        Head::Plain
    };
    let sizes = vec![
        STATE,
        config.hidden[0],
        config.hidden[1],
        policy_core::actions::ACTION_COUNT,
    ];
    (sizes, head)
}

/// Whether a checkpointed state's networks and replay memory fit its configuration.
fn check_shapes(state: &TrainerState) -> Result<(), TrainError> {
    let (sizes, head) = network_shape(&state.config);
    let outputs = sizes[3] + usize::from(head == Head::Dueling);
    for (name, net) in [("online", &state.online), ("target", &state.target)] {
        let widths: Vec<usize> = net
            .layers
            .iter()
            .map(|l| l.inputs)
            .chain(net.layers.last().map(|l| l.outputs))
            .collect();
        let want = [&sizes[..3], &[outputs]].concat();
        if net.head != head || widths != want {
            return Err(TrainError::Config(format!(
                "checkpoint: the {name} network has widths {widths:?} ({:?} head), its \
                 configuration makes {want:?} ({head:?})",
                net.head
            )));
        }
    }
    if state.replay.state_dim() != STATE || state.replay.position_dim() != 2 {
        return Err(TrainError::Config(
            "checkpoint: the replay memory holds states of another shape".into(),
        ));
    }
    Ok(())
}

impl Trainer {
    /// A new run: validates the configuration and computes the radius from the samples.
    pub fn new(
        config: TrainConfig,
        generator: SceneGenerator,
        samples: NoiseSamples,
        env_noise: NoiseSource,
    ) -> Result<Self, TrainError> {
        config.validate().map_err(TrainError::Config)?;
        let (sizes, head) = network_shape(&config);
        let online = Mlp::new(&sizes, head, config.seed)?;
        let target = online.clone();
        let adam = Adam::new(
            AdamConfig {
                lr: config.lr,
                clip_norm: config.clip_norm,
                ..AdamConfig::default()
            },
            &online,
        )?;
        let replay = ReplayBuffer::new(
            ReplayConfig {
                capacity: config.replay_capacity,
                alpha: config.per_alpha,
                beta_start: config.per_beta_start,
                beta_end: 1.0,
                priority_eps: 1e-6,
                mode: if config.uniform_replay {
                    ReplayMode::Uniform
                } else {
                    ReplayMode::Prioritized
                },
                weight_norm: WeightNorm::BufferMax,
            },
            STATE,
            2,
        )?;
        let state = TrainerState {
            lipschitz: LipschitzState::default(),
            config,
            step: 0,
            episode: 0,
            online,
            target,
            adam,
            replay,
            log: TrainLog::default(),
            seconds_before: 0.0,
        };
        Self::from_state(state, generator, samples, env_noise)
    }

    /// Rebuilds a trainer around a checkpointed state.
    pub fn from_state(
        mut state: TrainerState,
        generator: SceneGenerator,
        samples: NoiseSamples,
        env_noise: NoiseSource,
    ) -> Result<Self, TrainError> {
        // A checkpoint is as untrusted as any file: its configuration gets the checks of a new
        // run, and its networks and replay memory must have the shapes that configuration
        // makes (the checkpoint fuzzer found `noise_atoms = 0` panicking in k-means).
        state.config.validate().map_err(TrainError::Config)?;
        check_shapes(&state)?;
        let config = &state.config;
        generator.validate()?;
        if samples.is_empty() {
            return Err(TrainError::Config("no noise samples".into()));
        }
        let epsilon_radius = config.radius.resolve(&samples.samples)?;
        let atoms = match config.noise_atoms {
            Some(k) => {
                let mut rng = episode_rng(config.seed ^ ATOM_SALT, 0);
                NoiseAtoms::kmeans(&samples.samples, k, &mut rng)
            }
            None => NoiseAtoms::uniform(&samples.samples),
        };
        let norm = InputNorm::<STATE>::for_bounds(&Bounds::default())
            .map_err(|e| TrainError::Config(format!("input normalisation: {e}")))?;
        if config.algo == Algo::DrDqn && state.step == 0 {
            state.lipschitz = LipschitzState::estimate(
                &state.target,
                config,
                &generator,
                &norm,
                epsilon_radius,
                atoms.transport,
                0,
            )?;
            state.log.syncs.push(state.lipschitz.clone());
        }
        Ok(Self {
            state,
            generator,
            samples,
            env_noise,
            atoms,
            epsilon_radius,
            norm,
            env: None,
            episode_return: 0.0,
            work: Work::default(),
            started: std::time::Instant::now(),
        })
    }

    /// Training seconds so far, over every resume.
    pub fn seconds(&self) -> f64 {
        self.state.seconds_before + self.started.elapsed().as_secs_f64()
    }

    /// The state to checkpoint: [`Trainer::state`] with the training time so far.
    pub fn checkpoint_state(&self) -> TrainerState {
        let mut s = self.state.clone();
        s.seconds_before = self.seconds();
        s
    }

    /// The checkpointable state.
    pub fn state(&self) -> &TrainerState {
        &self.state
    }

    /// The radius in use (given, or from Lemma 1), before the atom transport cost.
    pub fn epsilon(&self) -> f32 {
        self.epsilon_radius
    }

    /// The input normalisation the network was trained with.
    pub fn norm(&self) -> &InputNorm<STATE> {
        &self.norm
    }

    /// The noise samples the learner knows.
    pub fn samples(&self) -> &NoiseSamples {
        &self.samples
    }

    /// Whether all configured steps are done.
    pub fn finished(&self) -> bool {
        self.state.step >= self.state.config.steps
    }

    fn progress(&self) -> f64 {
        self.state.step as f64 / self.state.config.steps.max(1) as f64
    }

    fn start_episode(&mut self) -> Result<(), TrainError> {
        let mut rng = episode_rng(self.state.config.seed ^ EPISODE_SALT, self.state.episode);
        let lambda = Lambda::default().lambda_at(self.progress() as f32);
        let (scene, start) = self.generator.sample(&mut rng, lambda)?;
        let cfg = &self.state.config;
        self.env = Some(
            Env::new(scene, start, cfg.dynamics, cfg.reward, Mode::Train)?
                .with_max_steps(cfg.episode_steps)?,
        );
        self.state.episode += 1;
        self.episode_return = 0.0;
        Ok(())
    }

    fn greedy(&mut self, state: &[f32; STATE]) -> Result<usize, TrainError> {
        let x = self.norm.apply(state);
        let q = self.state.online.forward(&x, 1, &mut self.work.act_ws)?;
        Ok(policy_action(q, false))
    }

    /// One environment step and, after warm-up, one gradient step.
    pub fn step(&mut self) -> Result<StepOutcome, TrainError> {
        let at_boundary = self.env.as_ref().is_none_or(|e| e.is_done());
        if at_boundary {
            self.start_episode()?;
        }
        let cfg = self.state.config.clone();
        let mut rng = episode_rng(cfg.seed ^ STEP_SALT, self.state.step);
        let Some(env) = self.env.as_ref() else {
            return Err(TrainError::Config("no episode".into()));
        };
        let s = env.state();
        let from_terminal = env.in_terminal();
        let position = env.position();
        let action = if from_terminal {
            NULL_ACTION
        } else if self.state.step < cfg.warmup
            || rng.random::<f32>() < cfg.epsilon_at(self.state.step)
        {
            rng.random_range(0..MOVE_ACTIONS)
        } else {
            self.greedy(&s)?
        };
        let w = self.env_noise.sample(&mut rng);
        let env = self
            .env
            .as_mut()
            .ok_or_else(|| TrainError::Config("no episode".into()))?;
        let tr = env.step(action, w)?;
        self.episode_return += tr.reward;
        // Transitions out of a terminal state carry no information about the movement
        // policy (the null action is forced there), so they are not replayed.
        if !from_terminal {
            self.state.replay.push(&Transition {
                state: &s,
                action: tr.action as u32,
                reward: tr.reward,
                next_state: &tr.next_state,
                terminal: tr.terminal,
                position: &[position.x, position.y],
            })?;
        }
        if tr.done {
            let reached = tr.region == policy_core::scene::Region::Goal;
            self.state
                .log
                .record_episode(self.state.step + 1, self.episode_return, reached);
        }
        if self.state.step >= cfg.warmup && self.state.replay.len() >= cfg.batch {
            self.learn(&cfg, &mut rng)?;
        }
        self.state.step += 1;
        if self.state.step.is_multiple_of(cfg.sync_every) {
            self.sync_target()?;
        }
        if self.state.step.is_multiple_of(1000) {
            let loss = if self.work.loss_count > 0 {
                self.work.loss_sum / self.work.loss_count as f64
            } else {
                f64::NAN
            };
            self.work.loss_sum = 0.0;
            self.work.loss_count = 0;
            self.state
                .log
                .record_loss(self.state.step, loss, cfg.epsilon_at(self.state.step));
        }
        Ok(StepOutcome {
            episode_done: tr.done,
            at_boundary: tr.done,
        })
    }

    fn sync_target(&mut self) -> Result<(), TrainError> {
        self.state.target.copy_params_from(&self.state.online)?;
        if self.state.config.algo == Algo::DrDqn {
            self.state.lipschitz = LipschitzState::estimate(
                &self.state.target,
                &self.state.config,
                &self.generator,
                &self.norm,
                self.epsilon_radius,
                self.atoms.transport,
                self.state.step,
            )?;
            self.state.log.syncs.push(self.state.lipschitz.clone());
        }
        Ok(())
    }

    fn learn(&mut self, cfg: &TrainConfig, rng: &mut SimRng) -> Result<(), TrainError> {
        let progress = self.progress();
        let w = &mut self.work;
        self.state
            .replay
            .sample(cfg.batch, progress, rng, &mut w.batch)?;
        let n = w.batch.len();
        let actions = policy_core::actions::ACTION_COUNT;
        w.xs.clear();
        w.xn.clear();
        for (s, sn) in w
            .batch
            .states
            .chunks_exact(STATE)
            .zip(w.batch.next_states.chunks_exact(STATE))
        {
            let mut a = [0.0; STATE];
            a.copy_from_slice(s);
            w.xs.extend_from_slice(&self.norm.apply(&a));
            a.copy_from_slice(sn);
            w.xn.extend_from_slice(&self.norm.apply(&a));
        }
        w.targets.resize(n, 0.0);
        match cfg.algo {
            Algo::Dqn => {
                w.target_q.resize(n * actions, 0.0);
                self.state
                    .target
                    .forward_batch(&w.xn, n, &mut w.target_q, &mut w.tiles)?;
                let online_next = if cfg.double_dqn {
                    let q = self.state.online.forward(&w.xn, n, &mut w.ws_next)?;
                    w.online_next.clear();
                    w.online_next.extend_from_slice(q);
                    Some(w.online_next.as_slice())
                } else {
                    None
                };
                dqn_targets(
                    online_next,
                    &w.target_q,
                    actions,
                    &w.batch,
                    cfg.gamma,
                    &mut w.targets,
                );
            }
            Algo::DrDqn => {
                let atoms = match cfg.dr_samples {
                    Some(k) => {
                        let sub = w.sub_atoms.get_or_insert_with(|| NoiseAtoms::uniform(&[]));
                        self.atoms.subsample_into(k, rng, sub);
                        &*sub
                    }
                    None => &self.atoms,
                };
                let lip = &self.state.lipschitz;
                let robust = match cfg.dr_target {
                    DrTarget::Lipschitz => Robust::Lipschitz {
                        penalty: lip.penalty as f32,
                        l_h: lip.l_h as f32,
                    },
                    DrTarget::Dual => Robust::Dual {
                        radius: lip.radius() as f32,
                        config: &cfg.dual,
                        // Fixed atoms: the dual's tables are built once per run (and not at
                        // all at radius 0, where the target is the nominal mean).
                        tables: match cfg.dr_samples {
                            None if target::dual_uses_tables(lip.radius() as f32) => {
                                if w.dual_tables.is_none() {
                                    w.dual_tables = Some(DualTables::new(&self.atoms, &cfg.dual)?);
                                }
                                w.dual_tables.as_ref()
                            }
                            _ => None,
                        },
                    },
                };
                let ctx = DrContext {
                    atoms,
                    robust,
                    gamma: cfg.gamma,
                    dynamics: &cfg.dynamics,
                    reward: &cfg.reward,
                    norm: &self.norm,
                    generator: &self.generator,
                };
                let stats = dr_targets(&self.state.target, &w.batch, &ctx, &mut w.targets)?;
                self.state.log.record_dr(self.state.step, stats);
            }
        }
        let q = self.state.online.forward(&w.xs, n, &mut w.ws)?;
        w.dq.resize(n * actions, 0.0);
        w.td.resize(n, 0.0);
        let loss = q_loss(
            cfg.loss,
            q,
            actions,
            &w.batch.actions,
            &w.targets,
            Some(&w.batch.weights),
            &mut w.dq,
            &mut w.td,
        )?;
        self.state
            .adam
            .descend(&mut self.state.online, &mut w.ws, &w.dq, &mut w.grads)?;
        self.state
            .replay
            .update_priorities(&w.batch.indices, &w.td)?;
        w.loss_sum += loss as f64;
        w.loss_count += 1;
        Ok(())
    }

    /// Runs until `steps` are done, calling `tick` after every step (progress, checkpoints).
    pub fn run(
        &mut self,
        mut tick: impl FnMut(&Trainer, StepOutcome) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        while !self.finished() {
            let outcome = self.step()?;
            tick(self, outcome)?;
        }
        Ok(())
    }

    /// The trained online network (dueling heads still unfolded).
    pub fn network(&self) -> &Mlp {
        &self.state.online
    }
}
