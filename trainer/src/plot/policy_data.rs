//! What the policy figure shows, computed without drawing: greedy actions on a grid, the
//! greedy value on a finer grid, and noisy rollouts through the training simulator.

use policy_core::actions::{policy_action, ACTION_COUNT, NULL_ACTION};
use policy_core::dynamics::Dynamics;
use policy_core::reward::RewardParams;
use policy_core::scene::{Point, Region, Scene};
use policy_core::state::assemble;

use crate::env::episode::STATE_LEN;
use crate::env::{episode_rng, Env, EnvError, Mode};
use crate::noise::NoiseSource;

use super::geometry::{cell_centres, cell_size};

/// A Q-network as the figures see it: raw (un-normalised) state to the 9 Q-values.
pub type QFunction<'a> = &'a (dyn Fn(&[f32; STATE_LEN]) -> [f32; ACTION_COUNT] + Sync);

/// The greedy movement action at each free grid cell centre (terminal cells are left out,
/// because the policy takes the null action there).
pub fn greedy_actions(scene: &Scene<2>, q: QFunction<'_>, cells: usize) -> Vec<(Point, usize)> {
    cell_centres(&scene.bounds, cells)
        .into_iter()
        .filter(|p| scene.classify(p) == Region::Free)
        .map(|p| (p, policy_action(&q(&assemble(&p, scene)), false)))
        .collect()
}

/// The greedy value `max_a Q(s, a)` over an `n` x `n` grid of cells.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueGrid {
    /// Cells per side.
    pub cells: usize,
    /// Cell width and height in map units.
    pub cell: (f32, f32),
    /// Lower-left corner of the grid.
    pub origin: Point,
    /// Values row by row from the bottom; NaN where the network gave no finite value.
    pub values: Vec<f32>,
}

impl ValueGrid {
    /// Smallest and largest finite value, or `None` if there is none.
    pub fn range(&self) -> Option<(f32, f32)> {
        self.values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(None, |acc, v| match acc {
                None => Some((v, v)),
                Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
            })
    }
}

/// Samples the greedy value over the whole map, obstacles included: the network is defined
/// there too, and the obstacle outlines drawn on top show where the robot cannot be.
///
/// The maximum ranges over the movement actions, the ones the greedy policy chooses from.
pub fn value_grid(scene: &Scene<2>, q: QFunction<'_>, cells: usize) -> ValueGrid {
    let values = cell_centres(&scene.bounds, cells)
        .iter()
        .map(|p| {
            let qs = q(&assemble(p, scene));
            let v = qs[policy_action(&qs, false)];
            if v.is_finite() {
                v
            } else {
                f32::NAN
            }
        })
        .collect();
    let (w, h) = cell_size(&scene.bounds, cells);
    ValueGrid {
        cells,
        cell: (w, h),
        origin: scene.bounds.lo,
        values,
    }
}

/// Settings of the noisy rollouts.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSpec {
    /// Start position of every rollout.
    pub start: Point,
    /// Number of rollouts.
    pub count: usize,
    /// The "true" process noise.
    pub noise: NoiseSource,
    /// Robot dynamics.
    pub dynamics: Dynamics,
    /// Reward parameters (the simulator validates them; they do not move the robot).
    pub reward: RewardParams,
    /// Step limit per rollout.
    pub max_steps: usize,
    /// Seed; rollout `i` draws its noise from `episode_rng(seed, i)`.
    pub seed: u64,
}

/// One rollout: the visited positions (start first) and where it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Positions from the start to the last one.
    pub path: Vec<Point>,
    /// Region of the last position (`Free` if the step limit ended it).
    pub end: Region,
}

/// Runs greedy rollouts exactly as `wdrq eval` does: the evaluation termination rule, the
/// null action in terminal states and one noise draw per step.
///
/// Every model gets the same noise streams for the same seed, so side-by-side panels
/// differ only by the policy.
pub fn rollouts(
    scene: &Scene<2>,
    q: QFunction<'_>,
    spec: &RolloutSpec,
) -> Result<Vec<Rollout>, EnvError> {
    spec.noise
        .validate()
        .map_err(|e| EnvError::Noise(e.to_string()))?;
    let template = Env::new(
        scene.clone(),
        spec.start,
        spec.dynamics,
        spec.reward,
        Mode::Eval,
    )?
    .with_max_steps(spec.max_steps)?;
    (0..spec.count)
        .map(|i| {
            let mut env = template.clone();
            let mut rng = episode_rng(spec.seed, i as u64);
            let mut path = vec![env.position()];
            while !env.is_done() {
                let action = if env.in_terminal() {
                    NULL_ACTION
                } else {
                    policy_action(&q(&env.state()), false)
                };
                let w = spec.noise.sample(&mut rng);
                let t = env.step(action, w)?;
                path.push(t.next_position);
            }
            Ok(Rollout {
                path,
                end: env.region(),
            })
        })
        .collect()
}
