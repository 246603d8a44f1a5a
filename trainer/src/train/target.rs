//! Bellman targets: the DQN target and the DR targets (Algorithm 1's Lipschitz approximation,
//! and the Wasserstein dual of [`crate::train::dual`]).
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
use crate::train::config::DualConfig;
use crate::train::dual::{Candidate, DualSolution, DualSolver};
use policy_core::witness::for_each_witness;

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
            let disk = Disk {
                center: Point::new(0.0, 0.0),
                radius: RADIUS,
            };
            let template = Scene {
                bounds: Bounds::default(),
                goal: disk,
                obstacles: [Obstacle::Circle(disk), Obstacle::Circle(disk)],
            };
            // A training state always has the two-obstacle length; the template is only the
            // answer to a slice of another length, which no caller passes.
            match policy_core::state::scene_of_state(s, &template) {
                Some((_, scene)) => scene,
                None => template,
            }
        }
    }
}

/// How the nominal expectation is made robust.
#[derive(Debug, Clone, Copy)]
pub enum Robust<'a> {
    /// Subtract one scalar `eps * L_h` from every target (the paper's approximation).
    Lipschitz {
        /// `eps * L_h`.
        penalty: f32,
        /// `L_h`, logged as the multiplier this approximation implies.
        l_h: f32,
    },
    /// The Wasserstein dual over the atoms, their collision witnesses and an optional grid.
    Dual {
        /// Radius of the ball around the atoms (the sample radius plus the atoms' transport).
        radius: f32,
        /// Candidate set beyond the atoms.
        config: &'a DualConfig,
        /// [`DualTables`] of these atoms and `config`, if the caller keeps them across
        /// batches (fixed atoms); otherwise they are built for every batch. They must be
        /// built from the same atoms: only their count is checked (so indexing stays safe).
        tables: Option<&'a DualTables>,
    },
}

/// Everything the DR target needs besides the batch.
pub struct DrContext<'a> {
    /// The nominal noise atoms (samples, subsample or k-means compression).
    pub atoms: &'a NoiseAtoms,
    /// Flat penalty or dual.
    pub robust: Robust<'a>,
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
    /// Mean of the robust gap, nominal expectation minus target (the flat penalty for the
    /// Lipschitz target, state-dependent for the dual).
    pub robust_gap: f64,
    /// Largest robust gap in the batch.
    pub robust_gap_max: f64,
    /// Mean optimal multiplier `lambda*` (for the Lipschitz target: `L_h`).
    pub mean_lambda: f64,
}

/// The dual target keeps a K x K atom distance matrix per batch.
pub const MAX_DUAL_ATOMS: usize = 2048;

/// What every transition of the dual target shares: atom-to-atom transport costs, each atom's
/// neighbours by distance, and the grid offsets. They depend only on the atoms and the
/// [`DualConfig`], so a trainer with fixed atoms builds them once.
#[derive(Debug, Clone, Default)]
pub struct DualTables {
    /// `K x K` distances between atoms.
    distances: Vec<f32>,
    /// Row `i`: the atoms in ascending distance from atom `i`, so candidates arrive sorted.
    order: Vec<u32>,
    grid: Vec<[f32; 2]>,
    atoms: usize,
}

impl DualTables {
    /// The tables of `atoms` under `config`; refuses more than [`MAX_DUAL_ATOMS`] atoms.
    pub fn new(atoms: &NoiseAtoms, config: &DualConfig) -> Result<Self, NnError> {
        let pts = &atoms.points;
        if pts.len() > MAX_DUAL_ATOMS {
            return Err(NnError::Invalid(format!(
                "the dual DR target takes at most {MAX_DUAL_ATOMS} noise atoms, got {}; \
                 compress with --noise-atoms K or subsample with --dr-samples K",
                pts.len()
            )));
        }
        // Next states share `A x + B u`, so atom-to-atom distances are noise differences.
        let mut distances = Vec::with_capacity(pts.len() * pts.len());
        for a in pts {
            for b in pts {
                distances.push((a[0] - b[0]).hypot(a[1] - b[1]));
            }
        }
        let k = pts.len();
        let mut order = Vec::with_capacity(k * k);
        for row in distances.chunks_exact(k) {
            let start = order.len();
            order.extend(0..k as u32);
            order[start..].sort_unstable_by(|&a, &b| row[a as usize].total_cmp(&row[b as usize]));
        }
        let g = config.grid;
        let half = (g as f32 - 1.0) * 0.5;
        let grid = (0..g * g)
            .map(|k| {
                let (i, j) = ((k / g) as f32, (k % g) as f32);
                [
                    (i - half) * config.grid_spacing,
                    (j - half) * config.grid_spacing,
                ]
            })
            .collect();
        Ok(Self {
            distances,
            order,
            grid,
            atoms: k,
        })
    }
}

#[derive(Default)]
struct Scratch {
    x: Vec<f32>,
    maxq: Vec<f32>,
    tiles: TileScratch,
    /// `h` of every evaluated point: atoms first, then grid points.
    h: Vec<f64>,
    dual: DualScratch,
}

/// What one transition's target came to.
struct TransitionTarget {
    y: f32,
    nominal: f64,
    terminals: usize,
    lambda: f64,
}

/// Whether the dual target at `radius` reads the atom tables: at radius 0 (or below) it is the
/// nominal mean, so the trainer builds no tables for it.
pub fn dual_uses_tables(radius: f32) -> bool {
    radius > 0.0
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
    let built;
    let shared = match ctx.robust {
        Robust::Dual {
            tables: Some(t), ..
        } if t.atoms == ctx.atoms.points.len() => t,
        Robust::Dual { radius, config, .. } if dual_uses_tables(radius) => {
            built = DualTables::new(ctx.atoms, config)?;
            &built
        }
        // The Lipschitz target and the radius-0 dual never look at the tables.
        Robust::Dual { .. } | Robust::Lipschitz { .. } => {
            built = DualTables::default();
            &built
        }
    };
    let results: Vec<Result<TransitionTarget, NnError>> = (0..n)
        .into_par_iter()
        .map_init(Scratch::default, |scratch, j| {
            transition_target(target, batch, ctx, shared, j, scratch)
        })
        .collect();
    let mut stats = DrStats::default();
    let mut terminal = 0usize;
    for (o, r) in out.iter_mut().zip(results) {
        let t = r?;
        *o = t.y;
        let gap = t.nominal - t.y as f64;
        stats.nominal_mean += t.nominal;
        stats.robust_gap += gap;
        stats.robust_gap_max = stats.robust_gap_max.max(gap);
        stats.mean_lambda += t.lambda;
        terminal += t.terminals;
    }
    let count = n.max(1) as f64;
    stats.nominal_mean /= count;
    stats.robust_gap /= count;
    stats.mean_lambda /= count;
    stats.terminal_fraction = terminal as f64 / (n * ctx.atoms.points.len()).max(1) as f64;
    Ok(stats)
}

/// Evaluates `h` at `mean_next + offset` for every offset, appending to `scratch.h`.
#[allow(clippy::too_many_arguments)]
fn evaluate_h(
    target: &Mlp,
    ctx: &DrContext<'_>,
    scene: &Scene<2>,
    state: &[f32],
    mean_next: &Point,
    offsets: &[[f32; 2]],
    scratch: &mut Scratch,
) -> Result<usize, NnError> {
    let mut rest = [0.0f32; STATE];
    rest.copy_from_slice(state);
    let mut terminals = 0usize;
    for pts in offsets.chunks(TILE) {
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
        for (w, &q) in pts.iter().zip(&scratch.maxq) {
            let z = Point::new(mean_next.x + w[0], mean_next.y + w[1]);
            let r = smooth(scene, ctx.reward, &z);
            let h = if scene.is_terminal(&z) {
                terminals += 1;
                r
            } else {
                r + ctx.gamma * q
            };
            scratch.h.push(h as f64);
        }
    }
    Ok(terminals)
}

fn transition_target(
    target: &Mlp,
    batch: &SampleBatch,
    ctx: &DrContext<'_>,
    shared: &DualTables,
    j: usize,
    scratch: &mut Scratch,
) -> Result<TransitionTarget, NnError> {
    let state = &batch.states[j * STATE..(j + 1) * STATE];
    let pos = Point::new(batch.positions[2 * j], batch.positions[2 * j + 1]);
    let u = action_vector(batch.actions[j] as usize).unwrap_or_else(|| Point::new(0.0, 0.0));
    let mean_next = ctx.dynamics.a * pos + ctx.dynamics.b * u;
    let scene = scene_from_state(ctx.generator, state);
    let atoms = ctx.atoms;
    scratch.h.clear();
    let terminals = evaluate_h(
        target,
        ctx,
        &scene,
        state,
        &mean_next,
        &atoms.points,
        scratch,
    )?;
    let nominal: f64 = atoms
        .weights
        .iter()
        .zip(&scratch.h)
        .map(|(&p, &h)| p as f64 * h)
        .sum();
    let (y, lambda) = match ctx.robust {
        Robust::Lipschitz { penalty, l_h } => (nominal - penalty as f64, l_h as f64),
        // A ball of radius 0 holds only the nominal law; the solver would return the nominal
        // mean too (tested in `dual`), so the candidate set is not built.
        Robust::Dual { radius, .. } if !dual_uses_tables(radius) => (nominal, 0.0),
        Robust::Dual { radius, config, .. } => {
            evaluate_h(
                target,
                ctx,
                &scene,
                state,
                &mean_next,
                &shared.grid,
                scratch,
            )?;
            let sol = dual_target(ctx, shared, &scene, &mean_next, radius, config, scratch);
            (sol.value, sol.lambda)
        }
    };
    Ok(TransitionTarget {
        y: y as f32,
        nominal,
        terminals,
        lambda,
    })
}

/// The dual value over atoms, grid points and collision witnesses of one transition.
fn dual_target(
    ctx: &DrContext<'_>,
    shared: &DualTables,
    scene: &Scene<2>,
    mean_next: &Point,
    radius: f32,
    config: &DualConfig,
    scratch: &mut Scratch,
) -> DualSolution {
    let k = ctx.atoms.points.len();
    let (atom_h, grid_h) = scratch.h.split_at(k);
    let problem = DualProblem {
        reward: ctx.reward,
        atoms: ctx.atoms,
        tables: shared,
        scene,
        mean_next,
        radius,
        witness_depths: &config.witness_depths,
    };
    problem.solve(atom_h, grid_h, &mut scratch.dual)
}

/// Reusable buffers of [`DualProblem::solve`].
#[derive(Debug, Default, Clone)]
pub struct DualScratch {
    candidates: Vec<Candidate>,
    witnesses: Vec<Candidate>,
    depths: Vec<f32>,
    solver: DualSolver,
}

/// One robust expectation `inf_{W1(P, P_hat) <= radius} E_P[h]` for the next states
/// `mean_next + w_i` of one state-action pair, over the atoms, the tables' grid and the
/// collision witnesses.
pub struct DualProblem<'a> {
    /// Reward of a witness (a collision point's `h` is its reward alone).
    pub reward: &'a RewardParams,
    /// The nominal atoms `w_i`.
    pub atoms: &'a NoiseAtoms,
    /// [`DualTables`] built from these atoms.
    pub tables: &'a DualTables,
    /// The scene, for the witnesses.
    pub scene: &'a Scene<2>,
    /// `A x + B u`, the noise-free next position.
    pub mean_next: &'a Point,
    /// Ball radius.
    pub radius: f32,
    /// Witness depths in units of the reward's `delta`.
    pub witness_depths: &'a [f32],
}

impl DualProblem<'_> {
    /// Solves the dual given `h` at every atom (`atom_h`) and grid point (`grid_h`).
    ///
    /// `atom_h` must have one value per atom and `grid_h` one per grid point of the tables;
    /// shorter slices are read as far as they go, so a mismatch cannot index out of range.
    pub fn solve(&self, atom_h: &[f64], grid_h: &[f64], scratch: &mut DualScratch) -> DualSolution {
        let atoms = self.atoms;
        let k = atoms.points.len().min(atom_h.len()).min(self.tables.atoms);
        let mean_next = self.mean_next;
        let scene = self.scene;
        scratch.depths.clear();
        scratch
            .depths
            .extend(self.witness_depths.iter().map(|d| d * self.reward.delta));
        scratch.solver.clear();
        let kt = self.tables.atoms;
        for (i, (w, &p)) in atoms.points.iter().zip(&atoms.weights).take(k).enumerate() {
            let own = atom_h[i];
            let s = Point::new(mean_next.x + w[0], mean_next.y + w[1]);
            // Only points worth less than the atom's own can ever be the adversary's choice.
            let row = &self.tables.distances[i * kt..(i + 1) * kt];
            let sorted_atoms = &mut scratch.candidates;
            sorted_atoms.clear();
            sorted_atoms.extend(
                self.tables.order[i * kt..(i + 1) * kt]
                    .iter()
                    .map(|&m| m as usize)
                    .filter(|&m| m < k && atom_h[m] < own)
                    .map(|m| Candidate {
                        cost: row[m] as f64,
                        value: atom_h[m],
                    }),
            );
            let extra = &mut scratch.witnesses;
            extra.clear();
            for (g, &h) in self.tables.grid.iter().zip(grid_h) {
                if h < own {
                    let z = Point::new(mean_next.x + g[0], mean_next.y + g[1]);
                    extra.push(Candidate {
                        cost: (z - s).norm() as f64,
                        value: h,
                    });
                }
            }
            for_each_witness(scene, &s, &scratch.depths, |z| {
                // A witness is a collision, so h is its reward alone.
                let h = smooth(scene, self.reward, &z) as f64;
                if h < own {
                    extra.push(Candidate {
                        cost: (z - s).norm() as f64,
                        value: h,
                    });
                }
            });
            extra.sort_unstable_by(|a, b| a.cost.total_cmp(&b.cost));
            scratch
                .solver
                .add_atom(p as f64, own, merge_by_cost(sorted_atoms, extra));
        }
        scratch.solver.solve(self.radius as f64)
    }
}

/// Two cost-sorted candidate lists as one sorted stream.
fn merge_by_cost<'a>(
    a: &'a [Candidate],
    b: &'a [Candidate],
) -> impl Iterator<Item = Candidate> + 'a {
    let (mut i, mut j) = (0, 0);
    core::iter::from_fn(move || {
        let next = match (a.get(i), b.get(j)) {
            (Some(x), Some(y)) if x.cost <= y.cost => {
                i += 1;
                *x
            }
            (Some(_), Some(y)) | (None, Some(y)) => {
                j += 1;
                *y
            }
            (Some(x), None) => {
                i += 1;
                *x
            }
            (None, None) => return None,
        };
        Some(next)
    })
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
            robust: Robust::Lipschitz {
                penalty: 0.25,
                l_h: 1.0,
            },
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
