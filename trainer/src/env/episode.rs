//! One episode of the MDP: positions, forced null actions in terminal states, smoothed
//! rewards of the next position and the training/evaluation termination rules.

use super::{EnvError, EPISODE_STEPS};
use policy_core::actions::{ACTION_COUNT, NULL_ACTION};
use policy_core::dynamics::Dynamics;
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Point, Region, Scene};
use policy_core::state::assemble;

/// Length of the MDP state for the two-obstacle scenes the network takes (the network's
/// inputs, stated once in policy-core).
pub use policy_core::network::INPUTS as STATE_LEN;

/// When an episode ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    /// Training (paper and authors' code): reaching the goal or the step limit ends the
    /// episode; collisions do not, so the robot can keep gathering experience.
    Train,
    /// Evaluation: the first terminal position (goal, obstacle, outside) or the step limit.
    Eval,
}

/// One step's experience.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// State before the step.
    pub state: [f32; STATE_LEN],
    /// Action actually applied ([`NULL_ACTION`] whenever the robot was in a terminal state).
    pub action: usize,
    /// policy-core's smoothed reward of the next position.
    pub reward: f32,
    /// State after the step.
    pub next_state: [f32; STATE_LEN],
    /// Robot position after the step.
    pub next_position: Point,
    /// Region of the next position.
    pub region: Region,
    /// Whether the next position is terminal (goal, obstacle or outside the map).
    pub terminal: bool,
    /// Whether the episode is over after this step.
    pub done: bool,
}

/// The stepping environment for one robot in a two-obstacle scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Env {
    scene: Scene<2>,
    position: Point,
    steps: usize,
    max_steps: usize,
    dynamics: Dynamics,
    reward: RewardParams,
    mode: Mode,
    done: bool,
    /// Region of `position`, cached because every step needs it twice.
    region: Region,
}

fn check_point(p: &Point, what: &'static str) -> Result<(), EnvError> {
    if p.x.is_finite() && p.y.is_finite() {
        Ok(())
    } else {
        Err(EnvError::NonFinite { what })
    }
}

impl Env {
    /// A new episode at `start`; validates the scene, dynamics and reward parameters.
    pub fn new(
        scene: Scene<2>,
        start: Point,
        dynamics: Dynamics,
        reward: RewardParams,
        mode: Mode,
    ) -> Result<Self, EnvError> {
        dynamics.validate()?;
        reward.validate()?;
        let mut env = Self {
            scene: scene.clone(),
            position: start,
            steps: 0,
            max_steps: EPISODE_STEPS,
            dynamics,
            reward,
            mode,
            done: false,
            region: Region::Free,
        };
        env.reset(scene, start)?;
        Ok(env)
    }

    /// Changes the step limit (default [`EPISODE_STEPS`]); must be at least 1.
    pub fn with_max_steps(mut self, max_steps: usize) -> Result<Self, EnvError> {
        if max_steps == 0 {
            return Err(EnvError::InvalidConfig {
                name: "max_steps",
                reason: "an episode needs at least one step".into(),
            });
        }
        self.max_steps = max_steps;
        Ok(self)
    }

    /// Starts a new episode in `scene` at `start` and returns the initial state.
    pub fn reset(&mut self, scene: Scene<2>, start: Point) -> Result<[f32; STATE_LEN], EnvError> {
        scene.validate(0.0)?;
        self.scene = scene;
        self.reset_position(start)
    }

    /// Starts a new episode in the current scene at `start`.
    pub fn reset_position(&mut self, start: Point) -> Result<[f32; STATE_LEN], EnvError> {
        check_point(&start, "start position")?;
        self.position = start;
        self.region = self.scene.classify(&start);
        self.steps = 0;
        self.done = false;
        Ok(self.state())
    }

    /// The current MDP state `(x, goal centre, obstacle centres)`.
    pub fn state(&self) -> [f32; STATE_LEN] {
        assemble::<2, STATE_LEN>(&self.position, &self.scene)
    }

    /// The current robot position.
    pub fn position(&self) -> Point {
        self.position
    }

    /// The scene of this episode.
    pub fn scene(&self) -> &Scene<2> {
        &self.scene
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Whether the episode is over.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The termination mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Region of the current position.
    pub fn region(&self) -> Region {
        self.region
    }

    /// Whether the current position is terminal, i.e. the next action is forced to null.
    pub fn in_terminal(&self) -> bool {
        self.region != Region::Free
    }

    /// Applies `action` (or the null action if the robot is in a terminal state) and noise `w`.
    pub fn step(&mut self, action: usize, w: [f32; 2]) -> Result<Transition, EnvError> {
        if self.done {
            return Err(EnvError::EpisodeDone);
        }
        if action >= ACTION_COUNT {
            return Err(EnvError::InvalidAction { action });
        }
        let w = Point::new(w[0], w[1]);
        check_point(&w, "noise sample")?;
        let state = self.state();
        // The authors' agent takes the null action in terminal states (it matters in
        // training, where a collision does not end the episode).
        let action = if self.in_terminal() {
            NULL_ACTION
        } else {
            action
        };
        let next = self
            .dynamics
            .step_action(&self.position, action, &w)
            .ok_or(EnvError::InvalidAction { action })?;
        let reward = smooth(&self.scene, &self.reward, &next);
        let region = self.scene.classify(&next);
        let terminal = region != Region::Free;
        self.position = next;
        self.region = region;
        self.steps += 1;
        let ends = match self.mode {
            Mode::Train => region == Region::Goal,
            Mode::Eval => terminal,
        };
        self.done = ends || self.steps >= self.max_steps;
        Ok(Transition {
            state,
            action,
            reward,
            next_state: self.state(),
            next_position: next,
            region,
            terminal,
            done: self.done,
        })
    }
}
