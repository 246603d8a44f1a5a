//! The fitted-Q recipe: model-based targets for all eight moves of freshly drawn states,
//! potential-based shaping, double-Q with a capped bootstrap, a Polyak target network and
//! model selection on validation seeds (docs/LEARNING.md has the ablation behind each).
//!
//! Unlike the paper's recipe ([`crate::train`]), no transition is replayed: every gradient
//! step draws `batch` states (most from the scene generator, the rest from greedy walkers
//! of the current network), and the known dynamics `x' = A x + B u + w` over the noise atoms
//! give each state's targets for every move at once. The result is the same plain
//! 8-150-150-9 network, exported on policy-core's normalised state.
//!
//! As in [`crate::train`], every random choice derives from the seed and a counter, so a
//! checkpoint holds no RNG state and a resumed run is bit-identical.

pub mod config;
pub mod features;
pub mod geodesic;
pub mod log;
pub mod memory;
pub mod shaping;
pub mod targets;

use policy_core::actions::MOVE_ACTIONS;
use policy_core::mlp::argmax;
use policy_core::scene::{Bounds, Point};
use policy_core::state::{assemble, InputNorm};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::env::eval::{evaluate_batched, EvalConfig, EvalReport};
use crate::env::{episode_rng, SceneGenerator, EPISODE_STEPS};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::loss::action_gap_loss;
use crate::nn::mlp::{Head, Mlp, Workspace};
use crate::nn::Grads;
use crate::noise::{NoiseSamples, NoiseSource};
use crate::train::atoms::NoiseAtoms;
use crate::train::config::DualConfig;
use crate::train::target::{scene_from_state, DualTables, STATE};
use crate::train::TrainError;

pub use config::FittedConfig;
pub use features::FeatureMap;
pub use log::{FittedLog, StepRecord, ValidationRecord};
use memory::TargetMemory;
pub use shaping::Shaping;
use targets::{all_move_targets, TargetContext};

const STEP_SALT: u64 = 0x4649_5454_0000_0001;
const WALKER_SALT: u64 = 0x4649_5454_0000_0002;
const ATOM_SALT: u64 = 0x4649_5454_0000_0003;
const MEMORY_SALT: u64 = 0x4649_5454_0000_0004;
/// Validation episodes come from their own seed stream, disjoint from `wdrq train`'s final
/// evaluation (`seed + 1_000_003`) and from `wdrq eval`'s.
pub const VALIDATION_SALT: u64 = 0x5641_4c49_4441_5445;
/// Rows of the loss curve: one record per this many steps.
pub const LOG_EVERY: u64 = 50;

/// One greedy walker: a robot following the current network, reset when done.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Walker {
    /// Its state (position, goal, obstacles).
    pub state: [f32; STATE],
    /// Steps since its episode started.
    pub steps: u32,
}

/// The best network seen by validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// The network (in training features; fold with [`FeatureMap::fold`]).
    pub net: Mlp,
    /// Its validation report.
    pub record: ValidationRecord,
}

/// Everything a checkpoint of a fitted-Q run stores.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FittedState {
    /// The configuration the run started with.
    pub config: FittedConfig,
    /// Gradient steps done.
    pub step: u64,
    /// The online network.
    pub online: Mlp,
    /// The Polyak-averaged target network.
    pub target: Mlp,
    /// Optimiser state.
    pub adam: Adam,
    /// The greedy walkers.
    pub walkers: Vec<Walker>,
    /// Walker episodes started (the counter their scenes derive from).
    pub walker_resets: u64,
    /// Computed targets kept for the extra updates of each step.
    pub memory: TargetMemory,
    /// The best validated network so far.
    pub best: Option<Best>,
    /// Curves.
    pub log: FittedLog,
    /// Training seconds before the current process (resumed runs add up).
    pub seconds_before: f64,
}

/// A running fitted-Q job.
pub struct FittedTrainer {
    state: FittedState,
    generator: SceneGenerator,
    env_noise: NoiseSource,
    atoms: NoiseAtoms,
    tables: Option<DualTables>,
    epsilon_radius: f32,
    norm: InputNorm<STATE>,
    started: std::time::Instant,
    work: Work,
}

#[derive(Default)]
struct Work {
    ws: Workspace,
    act_ws: Workspace,
    grads: Option<Grads>,
    states: Vec<f32>,
    xs: Vec<f32>,
    targets: Vec<f32>,
    dq: Vec<f32>,
    memory_x: Vec<f32>,
    memory_t: Vec<f32>,
    loss_sum: f64,
    gap_sum: f64,
    nominal_sum: f64,
    count: u64,
}

impl FittedTrainer {
    /// A new run: validates the configuration, builds the atoms and the first walkers.
    pub fn new(
        config: FittedConfig,
        generator: SceneGenerator,
        samples: NoiseSamples,
        env_noise: NoiseSource,
    ) -> Result<Self, TrainError> {
        config.validate().map_err(TrainError::Config)?;
        let sizes = [
            STATE,
            config.hidden[0],
            config.hidden[1],
            policy_core::actions::ACTION_COUNT,
        ];
        let mut online = Mlp::new(&sizes, Head::Plain, config.seed)?;
        // A zero output layer starts at Q_sh = 0 everywhere: with shaping, the initial
        // bootstrap is the obstacle-free potential itself.
        if let Some(last) = online.layers.last_mut() {
            last.w.fill(0.0);
            last.b.fill(0.0);
        }
        let target = online.clone();
        let adam = Adam::new(
            AdamConfig {
                lr: config.lr_start,
                clip_norm: config.clip_norm,
                ..AdamConfig::default()
            },
            &online,
        )?;
        let memory = TargetMemory::new(STATE, memory_rows(&config));
        let state = FittedState {
            memory,
            config,
            step: 0,
            online,
            target,
            adam,
            walkers: Vec::new(),
            walker_resets: 0,
            best: None,
            log: FittedLog::default(),
            seconds_before: 0.0,
        };
        let mut t = Self::from_state(state, generator, samples, env_noise)?;
        let walkers = t.state.config.walkers;
        for _ in 0..walkers {
            let w = t.new_walker()?;
            t.state.walkers.push(w);
        }
        Ok(t)
    }

    /// Rebuilds a trainer around a checkpointed state.
    pub fn from_state(
        state: FittedState,
        generator: SceneGenerator,
        samples: NoiseSamples,
        env_noise: NoiseSource,
    ) -> Result<Self, TrainError> {
        state.config.validate().map_err(TrainError::Config)?;
        generator.validate()?;
        env_noise
            .validate()
            .map_err(|e| TrainError::Config(format!("training noise: {e}")))?;
        if samples.is_empty() {
            return Err(TrainError::Config("no noise samples".into()));
        }
        let config = &state.config;
        let epsilon_radius = config.radius.resolve(&samples.samples)?;
        let mut rng = episode_rng(config.seed ^ ATOM_SALT, 0);
        let atoms = NoiseAtoms::kmeans(&samples.samples, config.atoms, &mut rng);
        let tables = if epsilon_radius > 0.0 {
            let dual = DualConfig {
                witness_depths: config.witness_depths.clone(),
                grid: 0,
                grid_spacing: 0.25,
            };
            Some(DualTables::new(&atoms, &dual)?)
        } else {
            None
        };
        let norm = InputNorm::<STATE>::for_bounds(&Bounds::default())
            .map_err(|e| TrainError::Config(format!("input normalisation: {e}")))?;
        Ok(Self {
            state,
            generator,
            env_noise,
            atoms,
            tables,
            epsilon_radius,
            norm,
            started: std::time::Instant::now(),
            work: Work::default(),
        })
    }

    /// The checkpointable state (with the training time so far).
    pub fn state(&self) -> FittedState {
        let mut s = self.state.clone();
        s.seconds_before = self.seconds();
        s
    }

    /// Training seconds so far, over every resume.
    pub fn seconds(&self) -> f64 {
        self.state.seconds_before + self.started.elapsed().as_secs_f64()
    }

    /// Gradient steps done.
    pub fn step_count(&self) -> u64 {
        self.state.step
    }

    /// The configuration.
    pub fn config(&self) -> &FittedConfig {
        &self.state.config
    }

    /// Curves so far.
    pub fn log(&self) -> &FittedLog {
        &self.state.log
    }

    /// The radius in use (given, or from Lemma 1), before the atoms' transport cost.
    pub fn epsilon(&self) -> f32 {
        self.epsilon_radius
    }

    /// The radius of the robust target around the atoms (radius plus transport), 0 if off.
    pub fn target_radius(&self) -> f32 {
        if self.epsilon_radius > 0.0 && self.state.config.transport_in_radius {
            self.epsilon_radius + self.atoms.transport
        } else if self.epsilon_radius > 0.0 {
            self.epsilon_radius
        } else {
            0.0
        }
    }

    /// The input normalisation of the exported network.
    pub fn norm(&self) -> &InputNorm<STATE> {
        &self.norm
    }

    /// Whether all configured steps are done.
    pub fn finished(&self) -> bool {
        self.state.step >= self.state.config.steps
    }

    /// The network to ship, on normalised states: the best validated one, else the online.
    pub fn network(&self) -> Result<Mlp, TrainError> {
        let net = self
            .state
            .best
            .as_ref()
            .map_or(&self.state.online, |b| &b.net);
        Ok(self.state.config.features.fold(net)?)
    }

    /// The best validation record, if validation ran.
    pub fn best_record(&self) -> Option<&ValidationRecord> {
        self.state.best.as_ref().map(|b| &b.record)
    }

    fn new_walker(&mut self) -> Result<Walker, TrainError> {
        let cfg = &self.state.config;
        let mut rng = episode_rng(cfg.seed ^ WALKER_SALT, self.state.walker_resets);
        self.state.walker_resets += 1;
        let state = fresh_state(&self.generator, &mut rng, cfg.fresh_lambda)?;
        Ok(Walker { state, steps: 0 })
    }

    fn features(&self, states: &[f32], out: &mut Vec<f32>) {
        out.clear();
        for s in states.chunks_exact(STATE) {
            let mut a = [0.0; STATE];
            a.copy_from_slice(s);
            self.state.config.features.extend(&self.norm.apply(&a), out);
        }
    }

    /// Moves every walker one greedy step with the training noise.
    fn advance_walkers(&mut self, rng: &mut crate::env::SimRng) -> Result<(), TrainError> {
        let n = self.state.walkers.len();
        if n == 0 {
            return Ok(());
        }
        let mut states = std::mem::take(&mut self.work.states);
        states.clear();
        for w in &self.state.walkers {
            states.extend_from_slice(&w.state);
        }
        let mut xs = std::mem::take(&mut self.work.xs);
        self.features(&states, &mut xs);
        let q = self
            .state
            .online
            .forward(&xs, n, &mut self.work.act_ws)?
            .to_vec();
        self.work.states = states;
        self.work.xs = xs;
        let actions = self.state.online.actions();
        for i in 0..n {
            let explore = self.state.config.walker_epsilon;
            let a = if explore > 0.0 && rng.random::<f32>() < explore {
                rng.random_range(0..MOVE_ACTIONS)
            } else {
                argmax(&q[i * actions..i * actions + MOVE_ACTIONS])
            };
            let w = self.env_noise.sample(rng);
            let s = self.state.walkers[i].state;
            let x = Point::new(s[0], s[1]);
            let z = self
                .state
                .config
                .dynamics
                .step_action(&x, a, &Point::new(w[0], w[1]))
                .unwrap_or(x);
            let scene = scene_from_state(&self.generator, &s);
            let steps = self.state.walkers[i].steps + 1;
            if scene.is_terminal(&z) || steps as usize >= EPISODE_STEPS {
                self.state.walkers[i] = self.new_walker()?;
            } else {
                let walker = &mut self.state.walkers[i];
                walker.state = assemble(&z, &scene);
                walker.steps = steps;
            }
        }
        Ok(())
    }

    /// One gradient step (and a validation when one is due).
    pub fn step(&mut self) -> Result<(), TrainError> {
        let cfg = self.state.config.clone();
        let mut rng = episode_rng(cfg.seed ^ STEP_SALT, self.state.step);
        self.advance_walkers(&mut rng)?;
        let mut states = std::mem::take(&mut self.work.states);
        states.clear();
        let near = (cfg.fresh_rows() as f32 * cfg.near_obstacle_fraction).round() as usize;
        for k in 0..cfg.fresh_rows() {
            let s = if k < near {
                near_obstacle_state(&self.generator, &mut rng, cfg.fresh_lambda, 3.0)?
            } else {
                fresh_state(&self.generator, &mut rng, cfg.fresh_lambda)?
            };
            states.extend_from_slice(&s);
        }
        for w in &self.state.walkers {
            states.extend_from_slice(&w.state);
        }
        let n = states.len() / STATE;
        let mut targets = std::mem::take(&mut self.work.targets);
        targets.resize(n * MOVE_ACTIONS, 0.0);
        let ctx = TargetContext {
            target: &self.state.target,
            online: &self.state.online,
            config: &cfg,
            atoms: &self.atoms,
            tables: self.tables.as_ref(),
            radius: self.target_radius(),
            norm: &self.norm,
            generator: &self.generator,
        };
        let stats = all_move_targets(&ctx, &states, &mut targets)?;
        let mut xs = std::mem::take(&mut self.work.xs);
        self.features(&states, &mut xs);
        self.state.adam.config.lr = cfg.lr_at(self.state.step);
        let loss = self.update(&xs, &targets, n)?;
        if cfg.updates > 1 {
            self.state.memory.push(&xs, &targets);
            let mut mrng = episode_rng(cfg.seed ^ MEMORY_SALT, self.state.step);
            let mut mx = std::mem::take(&mut self.work.memory_x);
            let mut mt = std::mem::take(&mut self.work.memory_t);
            for _ in 1..cfg.updates {
                self.state
                    .memory
                    .sample(&mut mrng, cfg.batch, &mut mx, &mut mt);
                self.update(&mx, &mt, cfg.batch)?;
            }
            self.work.memory_x = mx;
            self.work.memory_t = mt;
        }
        polyak(&mut self.state.target, &self.state.online, cfg.tau);
        let w = &mut self.work;
        w.states = states;
        w.xs = xs;
        w.targets = targets;
        w.loss_sum += loss as f64;
        w.gap_sum += stats.robust_gap;
        w.nominal_sum += stats.nominal_mean;
        w.count += 1;
        self.state.step += 1;
        let step = self.state.step;
        if step.is_multiple_of(LOG_EVERY) || step == cfg.steps {
            let seconds = self.seconds();
            let w = &mut self.work;
            let c = w.count.max(1) as f64;
            let record = StepRecord {
                step,
                seconds,
                loss: w.loss_sum / c,
                robust_gap: w.gap_sum / c,
                nominal_mean: w.nominal_sum / c,
                lr: cfg.lr_at(step - 1),
            };
            w.loss_sum = 0.0;
            w.gap_sum = 0.0;
            w.nominal_sum = 0.0;
            w.count = 0;
            self.state.log.steps.push(record);
        }
        let due = cfg.validate_every > 0
            && (step.is_multiple_of(cfg.validate_every) || step == cfg.steps);
        if due {
            self.validate()?;
        }
        Ok(())
    }

    /// One Adam update of the online network on `n` rows of features and targets.
    fn update(&mut self, xs: &[f32], targets: &[f32], n: usize) -> Result<f32, TrainError> {
        let w = &mut self.work;
        let q = self.state.online.forward(xs, n, &mut w.ws)?;
        w.dq.resize(q.len(), 0.0);
        let loss = action_gap_loss(
            q,
            self.state.online.actions(),
            targets,
            self.state.config.gap_weight,
            &mut w.dq,
        )?;
        self.state
            .adam
            .descend(&mut self.state.online, &mut w.ws, &w.dq, &mut w.grads)?;
        Ok(loss)
    }

    /// Scores the online and the target network on the validation seeds; keeps the best.
    fn validate(&mut self) -> Result<(), TrainError> {
        let cfg = &self.state.config;
        let eval = EvalConfig::new(cfg.validate_episodes, cfg.seed ^ VALIDATION_SALT);
        for (which, net) in [
            ("online", &self.state.online),
            ("target", &self.state.target),
        ] {
            let report = self.evaluate(net, &eval)?;
            let record = ValidationRecord::new(
                self.state.step,
                self.seconds(),
                which,
                &report,
                cfg.collision_weight,
            );
            let better = self
                .state
                .best
                .as_ref()
                .is_none_or(|b| record.score > b.record.score);
            if better {
                self.state.best = Some(Best {
                    net: net.clone(),
                    record: record.clone(),
                });
            }
            self.state.log.validations.push(record);
        }
        Ok(())
    }

    /// Greedy evaluation of a training-feature network with the training noise.
    pub fn evaluate(&self, net: &Mlp, eval: &EvalConfig) -> Result<EvalReport, TrainError> {
        let folded = self.state.config.features.fold(net)?;
        let policy = policy_of(&folded, &self.norm);
        let report = evaluate_batched(
            &policy,
            eval,
            &self.generator,
            &self.env_noise,
            &self.state.config.reward,
            &self.state.config.dynamics,
        )?;
        Ok(report)
    }

    /// Runs until all steps are done, calling `tick` after every step.
    pub fn run(
        &mut self,
        mut tick: impl FnMut(&FittedTrainer) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        while !self.finished() {
            self.step()?;
            tick(self)?;
        }
        Ok(())
    }
}

/// The greedy movement policy of a network on normalised states, batched for evaluation.
pub fn policy_of<'a>(
    net: &'a Mlp,
    norm: &'a InputNorm<STATE>,
) -> impl Fn(&[[f32; STATE]], &mut [usize]) + Sync + 'a {
    move |states, actions| {
        let mut x = Vec::with_capacity(states.len() * STATE);
        for s in states {
            x.extend_from_slice(&norm.apply(s));
        }
        let a = net.actions();
        let mut q = vec![0.0f32; states.len() * a];
        // The thread's own tile scratch: a fresh one per call would allocate two 150 KiB
        // buffers for every lockstep step of every validation chunk.
        if net.par_forward_batch(&x, states.len(), &mut q).is_ok() {
            for (row, act) in q.chunks_exact(a).zip(actions.iter_mut()) {
                *act = argmax(&row[..MOVE_ACTIONS]);
            }
        } else {
            actions.fill(0);
        }
    }
}

/// A non-terminal state of a generated scene within `band` metres of one of its obstacles'
/// surfaces (the region where the value bends round the obstacles).
fn near_obstacle_state(
    generator: &SceneGenerator,
    rng: &mut crate::env::SimRng,
    lambda: f32,
    band: f32,
) -> Result<[f32; STATE], TrainError> {
    const TRIES: usize = 1000;
    for _ in 0..TRIES {
        let (scene, _) = generator.sample(rng, lambda)?;
        let k = rng.random_range(0..scene.obstacles.len());
        let policy_core::scene::Obstacle::Circle(d) = &scene.obstacles[k] else {
            // Stitched obstacles have no simple band; a uniform start stands in.
            return fresh_state(generator, rng, lambda);
        };
        let angle = rng.random::<f32>() * core::f32::consts::TAU;
        let r = d.radius + rng.random::<f32>() * band;
        let p = Point::new(d.center.x + r * angle.cos(), d.center.y + r * angle.sin());
        if !scene.is_terminal(&p) {
            return Ok(assemble(&p, &scene));
        }
    }
    Err(crate::env::SampleError::SamplingFailed {
        what: "training state near an obstacle",
        tries: TRIES,
    }
    .into())
}

/// A non-terminal state from the generator at goal-distance bound `lambda`.
fn fresh_state(
    generator: &SceneGenerator,
    rng: &mut crate::env::SimRng,
    lambda: f32,
) -> Result<[f32; STATE], TrainError> {
    const TRIES: usize = 1000;
    for _ in 0..TRIES {
        let (scene, start) = generator.sample(rng, lambda)?;
        if !scene.is_terminal(&start) {
            return Ok(assemble(&start, &scene));
        }
    }
    Err(crate::env::SampleError::SamplingFailed {
        what: "non-terminal training state",
        tries: TRIES,
    }
    .into())
}

/// Rows the target memory holds: none when every step makes one update.
fn memory_rows(config: &FittedConfig) -> usize {
    if config.updates > 1 {
        config.batch * config.memory_batches
    } else {
        0
    }
}

/// `target <- (1 - tau) target + tau online`, parameter by parameter.
fn polyak(target: &mut Mlp, online: &Mlp, tau: f32) {
    for (t, o) in target.layers.iter_mut().zip(&online.layers) {
        for (a, b) in t.w.iter_mut().zip(&o.w) {
            *a += tau * (b - *a);
        }
        for (a, b) in t.b.iter_mut().zip(&o.b) {
            *a += tau * (b - *a);
        }
    }
}
