//! Value iteration for one scene on a [`Grid`] with a fixed set of true-noise samples.
//!
//! Speed: everything that does not depend on `V` is computed once before the sweeps —
//! per node and action the expected reward `(1/K) sum_k r(x'_k) - flat_cost` and a bit
//! mask of which successors are free — and the successor offsets `(B u_a + w_k) / h` are
//! precomputed in grid units, so a sweep is only interpolation. Sweeps are Jacobi (read the
//! old `V`, write a new one), parallel over grid rows with rayon; each node's backup is a
//! fixed sequence of f32 operations, so the result is identical for any thread count.

use super::grid::Grid;
use super::{OracleConfig, OracleError, MAX_SAMPLES};
use crate::env::SimRng;
use crate::noise::NoiseSource;
use crate::rng::mix64;
use policy_core::actions::{action_vector, policy_action, MOVE_ACTIONS, NULL_ACTION};
use policy_core::dynamics::Dynamics;
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Point, Region, Scene};
use rand::SeedableRng;
use rayon::prelude::*;
use std::time::Instant;

/// Salt of the oracle's noise-sample stream, so it never coincides with episode noise.
const SAMPLE_SALT: u64 = 0x6f72_6163_6c65_0001;

/// Statistics of one solve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveReport {
    /// Sweeps performed.
    pub iterations: usize,
    /// Sup-norm change of `V` in the last sweep.
    pub residual: f32,
    /// Whether the residual fell below the tolerance.
    pub converged: bool,
    /// Grid nodes, padding included.
    pub nodes: usize,
    /// Free (non-terminal) nodes.
    pub free_nodes: usize,
    /// Noise samples per expectation.
    pub samples: usize,
    /// Grid spacing.
    pub grid: f32,
    /// Wall time of the reward/mask precomputation.
    pub precompute_seconds: f64,
    /// Wall time of the whole solve, precomputation included.
    pub seconds: f64,
}

/// A solved scene: grid values plus everything the greedy policy needs.
#[derive(Debug, Clone)]
pub struct OracleSolution {
    pub(crate) grid: Grid,
    /// `(V, free)` per node; terminal nodes hold `(0, 0)`.
    pub(crate) cells: Vec<[f32; 2]>,
    /// Argmax action per node from the final backup ([`NULL_ACTION`] for terminal nodes).
    pub(crate) best: Vec<u8>,
    pub(crate) scene: Scene<2>,
    pub(crate) dynamics: Dynamics,
    pub(crate) reward: RewardParams,
    pub(crate) samples: Vec<Point>,
    pub(crate) gamma: f32,
    pub(crate) flat_cost: f32,
    pub(crate) report: SolveReport,
}

/// `n` i.i.d. draws of `noise` from a stream seeded by `seed` (the oracle's sample set).
pub fn noise_samples(
    noise: &NoiseSource,
    n: usize,
    seed: u64,
) -> Result<Vec<[f32; 2]>, OracleError> {
    noise
        .validate()
        .map_err(|e| OracleError::Noise(e.to_string()))?;
    let mut rng = SimRng::seed_from_u64(mix64(seed ^ SAMPLE_SALT));
    Ok((0..n).map(|_| noise.sample(&mut rng)).collect())
}

/// Solves `scene` with `config.samples` draws of the true `noise` (seeded by `config.seed`).
pub fn solve(
    scene: &Scene<2>,
    dynamics: &Dynamics,
    reward: &RewardParams,
    noise: &NoiseSource,
    config: &OracleConfig,
) -> Result<OracleSolution, OracleError> {
    config.validate()?;
    let samples = noise_samples(noise, config.samples, config.seed)?;
    solve_with_samples(scene, dynamics, reward, &samples, config)
}

/// Solves `scene` with the given equally weighted noise samples; `config.samples` and
/// `config.seed` are ignored (the slice's length is `K`).
pub fn solve_with_samples(
    scene: &Scene<2>,
    dynamics: &Dynamics,
    reward: &RewardParams,
    samples: &[[f32; 2]],
    config: &OracleConfig,
) -> Result<OracleSolution, OracleError> {
    let start = Instant::now();
    OracleConfig {
        samples: samples.len(),
        ..*config
    }
    .validate()?;
    if samples.iter().flatten().any(|v| !v.is_finite()) {
        return Err(OracleError::Noise("a noise sample is not finite".into()));
    }
    scene.validate(0.0)?;
    dynamics.validate()?;
    reward.validate()?;
    let grid = Grid::new(&scene.bounds, config.grid)?;
    let k = samples.len();
    debug_assert!(k <= MAX_SAMPLES);
    grid.check_memory(k)?;
    let samples: Vec<Point> = samples.iter().map(|&[x, y]| Point::new(x, y)).collect();
    let mut sol = OracleSolution {
        grid,
        cells: Vec::new(),
        best: Vec::new(),
        scene: scene.clone(),
        dynamics: *dynamics,
        reward: *reward,
        samples,
        gamma: config.gamma,
        flat_cost: config.flat_cost,
        report: SolveReport {
            iterations: 0,
            residual: f32::INFINITY,
            converged: false,
            nodes: grid.len(),
            free_nodes: 0,
            samples: k,
            grid: config.grid,
            precompute_seconds: 0.0,
            seconds: 0.0,
        },
    };
    let tables = Tables::build(&sol);
    sol.report.precompute_seconds = start.elapsed().as_secs_f64();
    let mut cur: Vec<[f32; 2]> = (0..grid.ny)
        .flat_map(|j| (0..grid.nx).map(move |i| (i, j)))
        .map(|(i, j)| {
            let free = scene.classify(&grid.node(i, j)) == Region::Free;
            [0.0, if free { 1.0 } else { 0.0 }]
        })
        .collect();
    sol.report.free_nodes = cur.iter().filter(|c| c[1] > 0.0).count();
    let mut next = cur.clone();
    for _ in 0..config.max_iterations {
        let residual = next
            .par_chunks_mut(grid.nx)
            .enumerate()
            .map(|(j, row)| {
                let mut res = 0.0_f32;
                for (i, out) in row.iter_mut().enumerate() {
                    let n = grid.index(i, j);
                    if cur[n][1] == 0.0 {
                        continue;
                    }
                    let q = tables.backup(&sol, &cur, i, j);
                    let v = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    res = res.max((v - cur[n][0]).abs());
                    out[0] = v;
                }
                res
            })
            .reduce(|| 0.0, f32::max);
        std::mem::swap(&mut cur, &mut next);
        sol.report.iterations += 1;
        sol.report.residual = residual;
        if residual < config.tolerance {
            sol.report.converged = true;
            break;
        }
    }
    // The grid policy needs the argmax of the final backup.
    sol.best = (0..grid.len())
        .into_par_iter()
        .map(|n| {
            if cur[n][1] == 0.0 {
                return NULL_ACTION as u8;
            }
            let q = tables.backup(&sol, &cur, n % grid.nx, n / grid.nx);
            policy_action(&q, false) as u8
        })
        .collect();
    sol.cells = cur;
    sol.report.seconds = start.elapsed().as_secs_f64();
    Ok(sol)
}

/// The `V`-independent parts of the backup.
struct Tables {
    /// `(1/K) sum_k r(x'_k) - flat_cost`, index `n * 8 + a`.
    reward: Vec<f32>,
    /// Bit `k` set iff successor `k` is free, `words` u64 per `(n, a)`.
    mask: Vec<u64>,
    words: usize,
    /// `(B u_a + w_k) / h`, index `a * K + k`.
    offsets: Vec<[f32; 2]>,
}

impl Tables {
    fn build(sol: &OracleSolution) -> Self {
        let grid = sol.grid;
        let k = sol.samples.len();
        let words = k.div_ceil(64);
        let h = grid.spacing;
        let moves: Vec<Point> = (0..MOVE_ACTIONS)
            .map(|a| action_vector(a).unwrap_or_else(Point::zeros))
            .collect();
        let offsets = moves
            .iter()
            .flat_map(|u| {
                sol.samples
                    .iter()
                    .map(move |w| sol.dynamics.b * u + w)
                    .map(move |d| [d.x / h, d.y / h])
            })
            .collect();
        let row_len = grid.nx * MOVE_ACTIONS;
        let mut reward = vec![0.0_f32; grid.len() * MOVE_ACTIONS];
        let mut mask = vec![0_u64; grid.len() * MOVE_ACTIONS * words];
        reward
            .par_chunks_mut(row_len)
            .zip(mask.par_chunks_mut(row_len * words))
            .enumerate()
            .for_each(|(j, (rrow, mrow))| {
                for i in 0..grid.nx {
                    let p = grid.node(i, j);
                    if sol.scene.classify(&p) != Region::Free {
                        continue;
                    }
                    for (a, u) in moves.iter().enumerate() {
                        let slot = i * MOVE_ACTIONS + a;
                        let bits = &mut mrow[slot * words..(slot + 1) * words];
                        let mut sum = 0.0_f64;
                        for (s, w) in sol.samples.iter().enumerate() {
                            let x = sol.dynamics.step(&p, u, w);
                            sum += f64::from(smooth(&sol.scene, &sol.reward, &x));
                            if sol.scene.classify(&x) == Region::Free {
                                bits[s / 64] |= 1 << (s % 64);
                            }
                        }
                        rrow[slot] = (sum / k as f64) as f32 - sol.flat_cost;
                    }
                }
            });
        Self {
            reward,
            mask,
            words,
            offsets,
        }
    }

    /// `Q(node (i, j), a)` for the 8 move actions under values `cells`.
    #[inline]
    fn backup(&self, sol: &OracleSolution, cells: &[[f32; 2]], i: usize, j: usize) -> [f32; 8] {
        let grid = &sol.grid;
        let n = grid.index(i, j);
        let ap = sol.dynamics.a * grid.node(i, j);
        let [gx, gy] = grid.coords(&ap);
        let k = sol.samples.len();
        let inv_k = 1.0 / k as f32;
        let mut q = [0.0_f32; MOVE_ACTIONS];
        for (a, qa) in q.iter_mut().enumerate() {
            let slot = n * MOVE_ACTIONS + a;
            let bits = &self.mask[slot * self.words..(slot + 1) * self.words];
            let offs = &self.offsets[a * k..(a + 1) * k];
            let mut future = 0.0_f32;
            for (w, &word) in bits.iter().enumerate() {
                let mut m = word;
                // Visit only the free successors; terminal ones add no future value.
                while m != 0 {
                    let s = w * 64 + m.trailing_zeros() as usize;
                    m &= m - 1;
                    let d = offs[s];
                    future += grid.interpolate(cells, gx + d[0], gy + d[1]);
                }
            }
            *qa = self.reward[slot] + sol.gamma * future * inv_k;
        }
        q
    }
}

impl OracleSolution {
    /// Statistics of the solve (iterations, residual, timings).
    pub fn report(&self) -> &SolveReport {
        &self.report
    }

    /// The lattice the values live on.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The scene this solution is for.
    pub fn scene(&self) -> &Scene<2> {
        &self.scene
    }

    /// The noise samples of the expectation.
    pub fn samples(&self) -> &[Point] {
        &self.samples
    }

    /// `V` at node `(i, j)`; `None` for terminal nodes and indices off the grid.
    pub fn node_value(&self, i: usize, j: usize) -> Option<f32> {
        if i >= self.grid.nx || j >= self.grid.ny {
            return None;
        }
        let c = self.cells[self.grid.index(i, j)];
        (c[1] > 0.0).then_some(c[0])
    }
}
