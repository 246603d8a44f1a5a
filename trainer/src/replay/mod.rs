//! Experience replay: prioritized (Schaul et al. 2016, proportional variant) or uniform.
//!
//! Transitions live in flat struct-of-arrays buffers (`capacity x width` row-major), so
//! a sampled batch is gathered with a few `memcpy`s straight into the network's input
//! layout. Once full, each new transition overwrites the oldest (FIFO), as in the paper.

pub mod sum_tree;

pub use sum_tree::{MinTree, SumTree};

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Errors from the replay buffer.
#[derive(Clone, Debug, PartialEq)]
pub enum ReplayError {
    /// The configuration is unusable.
    Config(String),
    /// A transition or argument had the wrong width.
    Shape {
        /// Which field was wrong.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A slot index outside the stored transitions.
    Index(usize),
    /// A priority that is negative or not finite.
    Priority(f64),
    /// A transition contained a NaN or infinite value.
    NonFinite(&'static str),
    /// Sampling from an empty buffer or with batch size 0.
    Empty,
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::Config(m) => write!(f, "invalid replay config: {m}"),
            ReplayError::Shape {
                what,
                expected,
                got,
            } => write!(f, "{what}: expected length {expected}, got {got}"),
            ReplayError::Index(i) => write!(f, "replay index {i} is not a stored transition"),
            ReplayError::Priority(p) => write!(f, "invalid priority {p}"),
            ReplayError::NonFinite(w) => write!(f, "non-finite value in {w}"),
            ReplayError::Empty => write!(f, "cannot sample: empty buffer or zero batch"),
        }
    }
}

impl std::error::Error for ReplayError {}

/// Whether sampling is proportional to priority or uniform.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReplayMode {
    /// Proportional prioritized replay with stratified sampling and IS weights.
    Prioritized,
    /// Uniform sampling with replacement; all weights are 1.
    Uniform,
}

/// What the importance weights are divided by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum WeightNorm {
    /// The largest weight any stored transition could get (from the minimum priority,
    /// as in OpenAI baselines): weights are comparable across batches.
    BufferMax,
    /// The largest weight in the sampled batch (many simpler implementations).
    BatchMax,
}

/// Replay configuration; the defaults are the paper's / Schaul et al.'s values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayConfig {
    /// Maximum number of stored transitions (paper: 5000).
    pub capacity: usize,
    /// Priority exponent (0.7).
    pub alpha: f64,
    /// Importance-sampling exponent at progress 0 (0.5).
    pub beta_start: f64,
    /// Importance-sampling exponent at progress 1 (1.0).
    pub beta_end: f64,
    /// Added to |TD| so that no transition gets zero probability.
    pub priority_eps: f64,
    /// Prioritized or uniform sampling.
    pub mode: ReplayMode,
    /// Importance-weight normalisation.
    pub weight_norm: WeightNorm,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            capacity: 5000,
            alpha: 0.7,
            beta_start: 0.5,
            beta_end: 1.0,
            priority_eps: 1e-6,
            mode: ReplayMode::Prioritized,
            weight_norm: WeightNorm::BufferMax,
        }
    }
}

/// One transition, borrowed (for [`ReplayBuffer::push`] and [`ReplayBuffer::get`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// State `s` (`state_dim` values).
    pub state: &'a [f32],
    /// Index of the action taken.
    pub action: u32,
    /// Reward received.
    pub reward: f32,
    /// Next state `s'` (`state_dim` values).
    pub next_state: &'a [f32],
    /// Whether `s'` is terminal (no bootstrapping).
    pub terminal: bool,
    /// Robot position (`position_dim` values) from which the DR target rebuilds the
    /// noisy next states `x + u + w_i`.
    pub position: &'a [f32],
}

/// A sampled mini-batch in struct-of-arrays layout; reuse it across calls.
#[derive(Clone, Debug, Default)]
pub struct SampleBatch {
    /// Buffer slots of the samples (pass back to [`ReplayBuffer::update_priorities`]).
    pub indices: Vec<usize>,
    /// States, `batch x state_dim`.
    pub states: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<u32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Next states, `batch x state_dim`.
    pub next_states: Vec<f32>,
    /// Terminal flags of the next states.
    pub terminals: Vec<bool>,
    /// Robot positions, `batch x position_dim`.
    pub positions: Vec<f32>,
    /// Normalised importance-sampling weights (all 1 in uniform mode).
    pub weights: Vec<f32>,
}

impl SampleBatch {
    /// Number of sampled transitions.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }
}

/// Fixed-capacity FIFO replay memory with optional proportional prioritization.
///
/// Serializable for checkpoints: the trees are stored as their leaf priorities and
/// rebuilt (and every length re-validated) on deserialisation.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(into = "ReplayBufferData", try_from = "ReplayBufferData")]
pub struct ReplayBuffer {
    cfg: ReplayConfig,
    state_dim: usize,
    position_dim: usize,
    len: usize,
    next: usize,
    states: Vec<f32>,
    next_states: Vec<f32>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    positions: Vec<f32>,
    sum: SumTree,
    min: MinTree,
    max_priority: f64,
}

/// The serialized form of a [`ReplayBuffer`].
#[derive(Clone, Debug, Serialize, Deserialize)]
struct ReplayBufferData {
    cfg: ReplayConfig,
    state_dim: usize,
    position_dim: usize,
    len: usize,
    next: usize,
    states: Vec<f32>,
    next_states: Vec<f32>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    positions: Vec<f32>,
    priorities: Vec<f64>,
    max_priority: f64,
}

impl From<ReplayBuffer> for ReplayBufferData {
    fn from(b: ReplayBuffer) -> Self {
        let priorities = (0..b.len).map(|i| b.sum.get(i)).collect();
        ReplayBufferData {
            cfg: b.cfg,
            state_dim: b.state_dim,
            position_dim: b.position_dim,
            len: b.len,
            next: b.next,
            states: b.states,
            next_states: b.next_states,
            actions: b.actions,
            rewards: b.rewards,
            terminals: b.terminals,
            positions: b.positions,
            priorities,
            max_priority: b.max_priority,
        }
    }
}

impl TryFrom<ReplayBufferData> for ReplayBuffer {
    type Error = ReplayError;

    fn try_from(d: ReplayBufferData) -> Result<Self, Self::Error> {
        let c = d.cfg.capacity;
        if d.len > c || d.next >= c || (d.len < c && d.next != d.len) {
            return Err(ReplayError::Config(
                "inconsistent len/next in checkpoint".into(),
            ));
        }
        // Every length is checked before anything is allocated: the stored vectors hold what
        // the capacity claims, so a few bytes claiming a huge capacity allocate nothing (the
        // checkpoint fuzzer found a 210-byte body that allocated 4.2 GB here).
        let (states, positions) = (
            scaled(c, d.state_dim, "states")?,
            scaled(c, d.position_dim, "positions")?,
        );
        check_len("states", states, d.states.len())?;
        check_len("next_states", states, d.next_states.len())?;
        check_len("positions", positions, d.positions.len())?;
        check_len("actions", c, d.actions.len())?;
        check_len("rewards", c, d.rewards.len())?;
        check_len("terminals", c, d.terminals.len())?;
        check_len("priorities", d.len, d.priorities.len())?;
        let mut b = ReplayBuffer::new(d.cfg, d.state_dim, d.position_dim)?;
        if !(d.max_priority.is_finite() && d.max_priority > 0.0) {
            return Err(ReplayError::Priority(d.max_priority));
        }
        for (i, &p) in d.priorities.iter().enumerate() {
            b.set_priority(i, p)?;
        }
        b.len = d.len;
        b.next = d.next;
        b.states = d.states;
        b.next_states = d.next_states;
        b.actions = d.actions;
        b.rewards = d.rewards;
        b.terminals = d.terminals;
        b.positions = d.positions;
        b.max_priority = d.max_priority;
        Ok(b)
    }
}

/// `capacity * dim`, or an error naming the buffer when it overflows.
fn scaled(capacity: usize, dim: usize, what: &str) -> Result<usize, ReplayError> {
    capacity
        .checked_mul(dim)
        .ok_or_else(|| ReplayError::Config(format!("{what}: {capacity} x {dim} overflows")))
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), ReplayError> {
    if expected == got {
        Ok(())
    } else {
        Err(ReplayError::Shape {
            what,
            expected,
            got,
        })
    }
}

impl ReplayBuffer {
    /// An empty buffer for states of `state_dim` floats and positions of `position_dim`.
    pub fn new(
        cfg: ReplayConfig,
        state_dim: usize,
        position_dim: usize,
    ) -> Result<Self, ReplayError> {
        let bad = |m: &str| Err(ReplayError::Config(m.into()));
        if cfg.capacity == 0 || state_dim == 0 {
            return bad("capacity and state_dim must be > 0");
        }
        if !(cfg.alpha.is_finite() && cfg.alpha >= 0.0) {
            return bad("alpha must be finite and >= 0");
        }
        if ![cfg.beta_start, cfg.beta_end]
            .iter()
            .all(|b| b.is_finite() && *b >= 0.0)
        {
            return bad("beta must be finite and >= 0");
        }
        if !(cfg.priority_eps.is_finite() && cfg.priority_eps > 0.0) {
            return bad("priority_eps must be finite and > 0");
        }
        let c = cfg.capacity;
        let (states, positions) = (
            scaled(c, state_dim, "states")?,
            scaled(c, position_dim, "positions")?,
        );
        Ok(ReplayBuffer {
            cfg,
            state_dim,
            position_dim,
            len: 0,
            next: 0,
            states: vec![0.0; states],
            next_states: vec![0.0; states],
            actions: vec![0; c],
            rewards: vec![0.0; c],
            terminals: vec![false; c],
            positions: vec![0.0; positions],
            sum: SumTree::new(c)?,
            min: MinTree::new(c)?,
            // Schaul et al.: new transitions get the maximal priority seen so far (p_1 = 1).
            max_priority: 1.0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ReplayConfig {
        &self.cfg
    }

    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum number of stored transitions.
    pub fn capacity(&self) -> usize {
        self.cfg.capacity
    }

    /// Width of the stored states.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Width of the stored positions.
    pub fn position_dim(&self) -> usize {
        self.position_dim
    }

    /// Slot that the next [`ReplayBuffer::push`] will write.
    pub fn next_slot(&self) -> usize {
        self.next
    }

    /// Stored priority `p_i = (|TD| + eps)^alpha` of slot `i` (0 if unused).
    pub fn priority(&self, i: usize) -> f64 {
        self.sum.get(i)
    }

    /// Sum of all stored priorities.
    pub fn total_priority(&self) -> f64 {
        self.sum.total()
    }

    /// Largest priority assigned so far (given to new transitions).
    pub fn max_priority(&self) -> f64 {
        self.max_priority
    }

    /// The importance-sampling exponent at training `progress` in [0, 1] (clamped).
    pub fn beta(&self, progress: f64) -> f64 {
        let p = if progress.is_nan() {
            0.0
        } else {
            progress.clamp(0.0, 1.0)
        };
        self.cfg.beta_start + p * (self.cfg.beta_end - self.cfg.beta_start)
    }

    /// Stores a transition (overwriting the oldest when full); returns its slot.
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        let (sd, pd) = (self.state_dim, self.position_dim);
        check_len("state", sd, t.state.len())?;
        check_len("next_state", sd, t.next_state.len())?;
        check_len("position", pd, t.position.len())?;
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !(finite(t.state) && finite(t.next_state) && finite(t.position) && t.reward.is_finite())
        {
            return Err(ReplayError::NonFinite("transition"));
        }
        let i = self.next;
        self.states[i * sd..(i + 1) * sd].copy_from_slice(t.state);
        self.next_states[i * sd..(i + 1) * sd].copy_from_slice(t.next_state);
        self.positions[i * pd..(i + 1) * pd].copy_from_slice(t.position);
        self.actions[i] = t.action;
        self.rewards[i] = t.reward;
        self.terminals[i] = t.terminal;
        self.set_priority(i, self.max_priority)?;
        self.next = (i + 1) % self.cfg.capacity;
        self.len = (self.len + 1).min(self.cfg.capacity);
        Ok(i)
    }

    /// The transition stored in slot `i`, if any.
    pub fn get(&self, i: usize) -> Option<Transition<'_>> {
        if i >= self.len {
            return None;
        }
        let (sd, pd) = (self.state_dim, self.position_dim);
        Some(Transition {
            state: &self.states[i * sd..(i + 1) * sd],
            action: self.actions[i],
            reward: self.rewards[i],
            next_state: &self.next_states[i * sd..(i + 1) * sd],
            terminal: self.terminals[i],
            position: &self.positions[i * pd..(i + 1) * pd],
        })
    }

    fn set_priority(&mut self, i: usize, p: f64) -> Result<(), ReplayError> {
        self.sum.set(i, p)?;
        self.min.set(i, p)
    }

    /// Samples `batch` transitions into `out` at training `progress` (for beta).
    ///
    /// Prioritized mode splits the total priority into `batch` equal segments and draws
    /// one sample uniformly inside each (stratified sampling); weights are
    /// `w_i = (N P(i))^-beta` divided by the maximum weight (see [`WeightNorm`]).
    pub fn sample<R: Rng + ?Sized>(
        &self,
        batch: usize,
        progress: f64,
        rng: &mut R,
        out: &mut SampleBatch,
    ) -> Result<(), ReplayError> {
        if batch == 0 || self.len == 0 {
            return Err(ReplayError::Empty);
        }
        out.indices.clear();
        out.weights.clear();
        match self.cfg.mode {
            ReplayMode::Uniform => {
                out.indices
                    .extend((0..batch).map(|_| rng.random_range(0..self.len)));
                out.weights.resize(batch, 1.0);
            }
            ReplayMode::Prioritized => self.sample_prioritized(batch, progress, rng, out)?,
        }
        self.gather(out);
        Ok(())
    }

    fn sample_prioritized<R: Rng + ?Sized>(
        &self,
        batch: usize,
        progress: f64,
        rng: &mut R,
        out: &mut SampleBatch,
    ) -> Result<(), ReplayError> {
        let total = self.sum.total();
        if total <= 0.0 {
            return Err(ReplayError::Empty);
        }
        let seg = total / batch as f64;
        for k in 0..batch {
            let u = (k as f64 + rng.random::<f64>()) * seg;
            // total > 0, so a slot with positive priority is always found.
            out.indices
                .push(self.sum.find_prefix(u).ok_or(ReplayError::Empty)?);
        }
        let beta = self.beta(progress);
        let n = self.len as f64;
        // w_i = (N p_i / total)^-beta, computed in log space to avoid overflow for tiny p.
        let weight = |p: f64| (-beta * (n * p / total).ln()).exp();
        let max_w = match self.cfg.weight_norm {
            WeightNorm::BufferMax => weight(self.min.min()),
            WeightNorm::BatchMax => out
                .indices
                .iter()
                .map(|&i| weight(self.sum.get(i)))
                .fold(0.0, f64::max),
        };
        out.weights.extend(
            out.indices
                .iter()
                .map(|&i| (weight(self.sum.get(i)) / max_w) as f32),
        );
        Ok(())
    }

    fn gather(&self, out: &mut SampleBatch) {
        let (sd, pd) = (self.state_dim, self.position_dim);
        out.states.clear();
        out.next_states.clear();
        out.positions.clear();
        out.actions.clear();
        out.rewards.clear();
        out.terminals.clear();
        for &i in &out.indices {
            out.states
                .extend_from_slice(&self.states[i * sd..(i + 1) * sd]);
            out.next_states
                .extend_from_slice(&self.next_states[i * sd..(i + 1) * sd]);
            out.positions
                .extend_from_slice(&self.positions[i * pd..(i + 1) * pd]);
            out.actions.push(self.actions[i]);
            out.rewards.push(self.rewards[i]);
            out.terminals.push(self.terminals[i]);
        }
    }

    /// Sets the priorities of `indices` from their TD errors: `p = (|td| + eps)^alpha`.
    ///
    /// A no-op in uniform mode (after validating the arguments). Call it before the next
    /// [`ReplayBuffer::push`]: a slot overwritten since sampling would get the old TD error.
    pub fn update_priorities(
        &mut self,
        indices: &[usize],
        td_errors: &[f32],
    ) -> Result<(), ReplayError> {
        check_len("td_errors", indices.len(), td_errors.len())?;
        if let Some(&bad) = indices.iter().find(|&&i| i >= self.len) {
            return Err(ReplayError::Index(bad));
        }
        if let Some(&bad) = td_errors.iter().find(|x| !x.is_finite()) {
            return Err(ReplayError::Priority(f64::from(bad)));
        }
        if self.cfg.mode == ReplayMode::Uniform {
            return Ok(());
        }
        for (&i, &td) in indices.iter().zip(td_errors) {
            let p = (f64::from(td).abs() + self.cfg.priority_eps).powf(self.cfg.alpha);
            self.set_priority(i, p)?;
            self.max_priority = self.max_priority.max(p);
        }
        Ok(())
    }

    /// Recomputes the sum tree from its leaves (not needed for correctness: updates
    /// never accumulate drift; offered for paranoid long runs).
    pub fn rebuild_tree(&mut self) {
        self.sum.rebuild();
    }

    /// The sum tree (for diagnostics and tests).
    pub fn sum_tree(&self) -> &SumTree {
        &self.sum
    }
}
