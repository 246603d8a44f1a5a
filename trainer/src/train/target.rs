//! Bellman targets: the DQN target and the Lipschitz-approximated DR target of Algorithm 1.
//!
//! The DR target for a transition `(s, a)` is
//! `y = sum_i p_i h(s'_i) - eps * L_h`, with `s'_i = (A x + B u_a + w_i, goal, obstacles)`,
//! `h(z) = r(z) + gamma * max_a' Q_target(z, a')` for non-terminal `z` and `r(z)` for terminal
//! ones. At N = 1e4 samples a batch of 32 is 320k next states a step, so they are evaluated in
//! tiles that fit in cache, fused with the max over actions and the weighted mean; nothing of
//! size `320k x 150` is ever materialised.

use policy_core::actions::{action_vector, MOVE_ACTIONS};
use policy_core::dynamics::Dynamics;
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Bounds, Disk, Obstacle, Point, Scene};
use policy_core::state::InputNorm;
use rayon::prelude::*;

use crate::env::generator::RADIUS;
use crate::env::SceneGenerator;
use crate::nn::mlp::{Mlp, TileScratch};
use crate::nn::NnError;
use crate::replay::SampleBatch;
use crate::train::atoms::NoiseAtoms;

/// Width of the network input (two obstacles).
pub const STATE: usize = 8;
/// Next states evaluated per network call: 1024 rows x 150 floats is 600 KiB of activations.
pub const TILE: usize = 1024;
/// The movement actions the greedy max ranges over.
pub const MOVES: [usize; MOVE_ACTIONS] = [0, 1, 2, 3, 4, 5, 6, 7];

/// The scene a stored state belongs to.
///
/// Random generators place radius-2 circles and a radius-2 goal, so the centres in the state
/// determine the scene; a fixed scene is its own answer.
pub fn scene_from_state(generator: &SceneGenerator, s: &[f32]) -> Scene<2> {
    match generator {
        SceneGenerator::Fixed(scene) => scene.clone(),
        _ => {
            let disk = |x: f32, y: f32| Disk {
                center: Point::new(x, y),
                radius: RADIUS,
            };
            Scene {
                bounds: Bounds::default(),
                goal: disk(s[2], s[3]),
                obstacles: [
                    Obstacle::Circle(disk(s[4], s[5])),
                    Obstacle::Circle(disk(s[6], s[7])),
                ],
            }
        }
    }
}

/// Everything the DR target needs besides the batch.
pub struct DrContext<'a> {
    /// The nominal noise atoms (samples, subsample or k-means compression).
    pub atoms: &'a NoiseAtoms,
    /// `eps * L_h`, one scalar for every transition (the paper's approximation).
    pub penalty: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Robot dynamics.
    pub dynamics: &'a Dynamics,
    /// Reward constants.
    pub reward: &'a RewardParams,
    /// Network input normalisation.
    pub norm: &'a InputNorm<STATE>,
    /// Scene generator, to rebuild each transition's scene.
    pub generator: &'a SceneGenerator,
}

/// Diagnostics of one batch of DR targets.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DrStats {
    /// Mean over the batch of the nominal expectation `sum_i p_i h(s'_i)`.
    pub nominal_mean: f64,
    /// Fraction of next-state samples that were terminal.
    pub terminal_fraction: f64,
}

struct Scratch {
    x: Vec<f32>,
    maxq: Vec<f32>,
    tiles: TileScratch,
}

/// DR targets `y_j` for every transition of `batch` into `out`.
pub fn dr_targets(
    target: &Mlp,
    batch: &SampleBatch,
    ctx: &DrContext<'_>,
    out: &mut [f32],
) -> Result<DrStats, NnError> {
    let n = batch.len();
    if out.len() != n {
        return Err(NnError::Invalid(
            "target buffer length differs from batch".into(),
        ));
    }
    let results: Vec<Result<(f32, f64, usize), NnError>> = (0..n)
        .into_par_iter()
        .map_init(
            || Scratch {
                x: Vec::with_capacity(TILE * STATE),
                maxq: Vec::with_capacity(TILE),
                tiles: TileScratch::new(),
            },
            |scratch, j| transition_target(target, batch, ctx, j, scratch),
        )
        .collect();
    let mut stats = DrStats::default();
    let mut terminal = 0usize;
    for (o, r) in out.iter_mut().zip(results) {
        let (y, nominal, term) = r?;
        *o = y;
        stats.nominal_mean += nominal;
        terminal += term;
    }
    stats.nominal_mean /= n.max(1) as f64;
    stats.terminal_fraction = terminal as f64 / (n * ctx.atoms.points.len()).max(1) as f64;
    Ok(stats)
}

fn transition_target(
    target: &Mlp,
    batch: &SampleBatch,
    ctx: &DrContext<'_>,
    j: usize,
    scratch: &mut Scratch,
) -> Result<(f32, f64, usize), NnError> {
    let state = &batch.states[j * STATE..(j + 1) * STATE];
    let pos = Point::new(batch.positions[2 * j], batch.positions[2 * j + 1]);
    let u = action_vector(batch.actions[j] as usize).unwrap_or_else(|| Point::new(0.0, 0.0));
    let mean_next = ctx.dynamics.a * pos + ctx.dynamics.b * u;
    let scene = scene_from_state(ctx.generator, state);
    let mut rest = [0.0f32; STATE];
    rest.copy_from_slice(state);
    let mut expectation = 0.0f64;
    let mut terminals = 0usize;
    let atoms = ctx.atoms;
    for (pts, ws) in atoms.points.chunks(TILE).zip(atoms.weights.chunks(TILE)) {
        let rows = pts.len();
        scratch.x.clear();
        for w in pts {
            rest[0] = mean_next.x + w[0];
            rest[1] = mean_next.y + w[1];
            scratch.x.extend_from_slice(&ctx.norm.apply(&rest));
        }
        scratch.maxq.resize(rows, 0.0);
        target.max_q_tiles(
            &scratch.x,
            rows,
            &MOVES,
            &mut scratch.maxq,
            &mut scratch.tiles,
        )?;
        for ((w, &p), &q) in pts.iter().zip(ws).zip(&scratch.maxq) {
            let z = Point::new(mean_next.x + w[0], mean_next.y + w[1]);
            let r = smooth(&scene, ctx.reward, &z);
            let h = if scene.is_terminal(&z) {
                terminals += 1;
                r
            } else {
                r + ctx.gamma * q
            };
            expectation += p as f64 * h as f64;
        }
    }
    Ok((
        (expectation - ctx.penalty as f64) as f32,
        expectation,
        terminals,
    ))
}

/// DQN targets `r + gamma * Q_target(s', a*)` (0 future value for terminal `s'`).
///
/// With `double`, `a*` is the online network's greedy movement action (Double DQN);
/// otherwise the target network's own max.
pub fn dqn_targets(
    online_next_q: Option<&[f32]>,
    target_next_q: &[f32],
    actions: usize,
    batch: &SampleBatch,
    gamma: f32,
    out: &mut [f32],
) {
    for (j, o) in out.iter_mut().enumerate() {
        let tq = &target_next_q[j * actions..(j + 1) * actions];
        let future = match online_next_q {
            Some(oq) => {
                let row = &oq[j * actions..(j + 1) * actions];
                tq[policy_core::actions::policy_action(row, false)]
            }
            None => MOVES
                .iter()
                .map(|&a| tq[a])
                .fold(f32::NEG_INFINITY, f32::max),
        };
        *o = if batch.terminals[j] {
            batch.rewards[j]
        } else {
            batch.rewards[j] + gamma * future
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp::Head;
    use policy_core::state::assemble;

    /// With one atom at zero noise, the DR target is the deterministic Bellman target.
    #[test]
    fn single_zero_atom_gives_the_deterministic_bellman_target() {
        let net = Mlp::new(&[8, 16, 16, 9], Head::Plain, 9).unwrap();
        let scene = Scene::<2>::paper_default();
        let generator = SceneGenerator::Fixed(scene.clone());
        let norm = InputNorm::<8>::for_bounds(&scene.bounds).unwrap();
        let dynamics = Dynamics::default();
        let reward = RewardParams::default();
        let atoms = NoiseAtoms::uniform(&[[0.0, 0.0]]);
        let mut batch = SampleBatch::default();
        let starts = [
            Point::new(-8.0, -8.0),
            Point::new(0.0, 5.0),
            Point::new(6.0, 3.5),
        ];
        for (i, p) in starts.iter().enumerate() {
            let s: [f32; 8] = assemble(p, &scene);
            batch.indices.push(i);
            batch.states.extend_from_slice(&s);
            batch.next_states.extend_from_slice(&s);
            batch.actions.push(2); // +y
            batch.rewards.push(0.0);
            batch.terminals.push(false);
            batch.positions.extend_from_slice(&[p.x, p.y]);
            batch.weights.push(1.0);
        }
        let ctx = DrContext {
            atoms: &atoms,
            penalty: 0.25,
            gamma: 0.9,
            dynamics: &dynamics,
            reward: &reward,
            norm: &norm,
            generator: &generator,
        };
        let mut out = vec![0.0; 3];
        dr_targets(&net, &batch, &ctx, &mut out).unwrap();
        let mut ws = crate::nn::mlp::Workspace::new();
        for (p, y) in starts.iter().zip(&out) {
            let next = Point::new(p.x, p.y + 1.0);
            let s: [f32; 8] = assemble(&next, &scene);
            let q = net.forward(&norm.apply(&s), 1, &mut ws).unwrap();
            let r = smooth(&scene, &reward, &next);
            let expected = if scene.is_terminal(&next) {
                r
            } else {
                r + 0.9 * q[..8].iter().copied().fold(f32::NEG_INFINITY, f32::max)
            } - 0.25;
            assert!((y - expected).abs() < 1e-5, "{y} vs {expected} at {p:?}");
        }
    }
}
