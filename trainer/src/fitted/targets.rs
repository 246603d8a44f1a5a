//! Model-based targets for all eight moves of a batch of states at once.
//!
//! For state `s` with robot position `x` and move `a`, the next positions are
//! `z_i = A x + B u_a + w_i` over the noise atoms `w_i` (weights `p_i`), and
//! `h(z) = r(z)` for a terminal `z`, otherwise `r(z) + gamma (Phi(z) + V_sh(z))` with
//! `V_sh(z) = Q_target(z, a*)`, `a*` the online (double-Q) or target network's greedy move,
//! capped by `bootstrap_cap`. The target is `sum_i p_i h(z_i) - Phi(s)` (radius 0) or the
//! Wasserstein dual over the atoms and collision witnesses minus `Phi(s)`.

use policy_core::actions::{action_vector, MOVE_ACTIONS};
use policy_core::mlp::argmax;
use policy_core::reward::smooth;
use policy_core::scene::{Point, Region};
use policy_core::state::InputNorm;
use rayon::prelude::*;

use super::config::FittedConfig;
use super::shaping::ScenePotential;
use crate::env::SceneGenerator;
use crate::nn::mlp::{Mlp, TileScratch};
use crate::nn::NnError;
use crate::train::atoms::NoiseAtoms;
use crate::train::target::{scene_from_state, DualProblem, DualScratch, DualTables, STATE};

/// States whose next states share one pair of network calls (8 moves x atoms rows each).
const STATES_PER_TASK: usize = 8;

/// Everything the targets need besides the states.
pub struct TargetContext<'a> {
    /// The network that values next states.
    pub target: &'a Mlp,
    /// The network that picks the bootstrap action under double-Q.
    pub online: &'a Mlp,
    /// The run's settings.
    pub config: &'a FittedConfig,
    /// The nominal noise atoms.
    pub atoms: &'a NoiseAtoms,
    /// The dual's atom tables, when the radius is positive.
    pub tables: Option<&'a DualTables>,
    /// Radius of the ball around the atoms (sample radius plus the atoms' transport).
    pub radius: f32,
    /// Network input normalisation.
    pub norm: &'a InputNorm<STATE>,
    /// Scene generator, to rebuild each state's scene.
    pub generator: &'a SceneGenerator,
}

/// Batch diagnostics of the targets.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TargetStats {
    /// Mean nominal (sample-average) unshaped value `sum_i p_i h(z_i)`.
    pub nominal_mean: f64,
    /// Mean robust gap, nominal minus robust.
    pub robust_gap: f64,
    /// Fraction of next states that were terminal.
    pub terminal_fraction: f64,
}

#[derive(Default)]
struct Scratch {
    x: Vec<f32>,
    z: Vec<Point>,
    qt: Vec<f32>,
    qo: Vec<f32>,
    v: Vec<f32>,
    tiles: TileScratch,
    h: Vec<f64>,
    dual: DualScratch,
}

/// Shaped targets for the eight moves of every state in `states` (`n x 8`) into `out`
/// (`n x 8`, move-major per state).
pub fn all_move_targets(
    ctx: &TargetContext<'_>,
    states: &[f32],
    out: &mut [f32],
) -> Result<TargetStats, NnError> {
    let n = states.len() / STATE;
    if states.len() != n * STATE || out.len() != n * MOVE_ACTIONS {
        return Err(NnError::Invalid(format!(
            "targets for {} state values need {} outputs, got {}",
            states.len(),
            n * MOVE_ACTIONS,
            out.len()
        )));
    }
    let parts: Vec<Result<TargetStats, NnError>> = states
        .par_chunks(STATES_PER_TASK * STATE)
        .zip(out.par_chunks_mut(STATES_PER_TASK * MOVE_ACTIONS))
        .map_init(Scratch::default, |scratch, (s, o)| task(ctx, s, o, scratch))
        .collect();
    let mut total = TargetStats::default();
    for p in parts {
        let p = p?;
        total.nominal_mean += p.nominal_mean;
        total.robust_gap += p.robust_gap;
        total.terminal_fraction += p.terminal_fraction;
    }
    let pairs = (n * MOVE_ACTIONS).max(1) as f64;
    total.nominal_mean /= pairs;
    total.robust_gap /= pairs;
    total.terminal_fraction /= pairs * ctx.atoms.points.len().max(1) as f64;
    Ok(total)
}

/// One task's states; the returned stats are sums, normalised by the caller.
fn task(
    ctx: &TargetContext<'_>,
    states: &[f32],
    out: &mut [f32],
    scratch: &mut Scratch,
) -> Result<TargetStats, NnError> {
    let cfg = ctx.config;
    let k = ctx.atoms.points.len();
    scratch.x.clear();
    scratch.z.clear();
    for s in states.chunks_exact(STATE) {
        let mut next = [0.0f32; STATE];
        next.copy_from_slice(s);
        let x = Point::new(s[0], s[1]);
        for a in 0..MOVE_ACTIONS {
            let u = action_vector(a).unwrap_or_else(Point::zeros);
            let mean_next = ctx.config.dynamics.a * x + ctx.config.dynamics.b * u;
            for w in &ctx.atoms.points {
                let z = Point::new(mean_next.x + w[0], mean_next.y + w[1]);
                next[0] = z.x;
                next[1] = z.y;
                cfg.features.extend(&ctx.norm.apply(&next), &mut scratch.x);
                scratch.z.push(z);
            }
        }
    }
    let rows = scratch.z.len();
    let actions = ctx.target.actions();
    scratch.qt.resize(rows * actions, 0.0);
    ctx.target
        .forward_batch(&scratch.x, rows, &mut scratch.qt, &mut scratch.tiles)?;
    if cfg.double_q {
        scratch.qo.resize(rows * actions, 0.0);
        ctx.online
            .forward_batch(&scratch.x, rows, &mut scratch.qo, &mut scratch.tiles)?;
    }
    // The bootstrap value of every next state: the target network at the chosen move.
    scratch.v.clear();
    for r in 0..rows {
        let qt = &scratch.qt[r * actions..r * actions + MOVE_ACTIONS];
        let pick = if cfg.double_q {
            argmax(&scratch.qo[r * actions..r * actions + MOVE_ACTIONS])
        } else {
            argmax(qt)
        };
        let v = qt[pick];
        scratch
            .v
            .push(cfg.bootstrap_cap.map_or(v, |cap| v.min(cap)));
    }
    let bellman = Bellman {
        config: cfg,
        atoms: ctx.atoms,
        tables: ctx.tables,
        radius: ctx.radius,
        generator: ctx.generator,
    };
    let rows_per_state = MOVE_ACTIONS * k;
    let mut stats = TargetStats::default();
    for (j, s) in states.chunks_exact(STATE).enumerate() {
        let range = j * rows_per_state..(j + 1) * rows_per_state;
        let part = bellman.state_targets(
            s,
            &scratch.z[range.clone()],
            &scratch.v[range],
            &mut out[j * MOVE_ACTIONS..(j + 1) * MOVE_ACTIONS],
            &mut scratch.h,
            &mut scratch.dual,
        );
        stats.nominal_mean += part.nominal_mean;
        stats.robust_gap += part.robust_gap;
        stats.terminal_fraction += part.terminal_fraction;
    }
    Ok(stats)
}

/// The Bellman step of one state given the learned values of its next states.
pub struct Bellman<'a> {
    /// The run's settings (shaping, scale, gamma, reward, dynamics, witnesses).
    pub config: &'a FittedConfig,
    /// The nominal noise atoms.
    pub atoms: &'a NoiseAtoms,
    /// The dual's atom tables, when the radius is positive.
    pub tables: Option<&'a DualTables>,
    /// Radius of the ball around the atoms.
    pub radius: f32,
    /// Scene generator, to rebuild the state's scene.
    pub generator: &'a SceneGenerator,
}

impl Bellman<'_> {
    /// Targets of the eight moves of state `s` into `out`, given the next positions `z`
    /// (move-major, one per atom) and the learned bootstrap values `v` there (in the
    /// network's shaped and scaled units). Returns sums over the moves.
    pub fn state_targets(
        &self,
        s: &[f32],
        z: &[Point],
        v: &[f32],
        out: &mut [f32],
        h: &mut Vec<f64>,
        dual: &mut DualScratch,
    ) -> TargetStats {
        let cfg = self.config;
        let k = self.atoms.points.len();
        let scene = scene_from_state(self.generator, s);
        let x = Point::new(s[0], s[1]);
        let top = cfg.goal_value(cfg.reward.r_goal * cfg.reward.scale);
        let potential = ScenePotential::new(cfg.shaping, cfg.scale_floor, &scene, top, cfg.gamma);
        let phi_s = potential.at(&x);
        let scale_s = potential.scale(phi_s);
        let mut stats = TargetStats::default();
        for (a, slot) in out.iter_mut().enumerate().take(MOVE_ACTIONS) {
            h.clear();
            for r in a * k..((a + 1) * k).min(z.len()).min(v.len()) {
                let reward = smooth(&scene, &cfg.reward, &z[r]);
                let region = scene.classify(&z[r]);
                if region != Region::Free {
                    stats.terminal_fraction += 1.0;
                }
                let value = match region {
                    Region::Goal => cfg.goal_value(reward),
                    Region::Collision => reward,
                    Region::Free => {
                        let phi = potential.at(&z[r]);
                        reward + cfg.gamma * (phi + potential.scale(phi) * v[r])
                    }
                };
                h.push(value as f64);
            }
            let nominal: f64 = self
                .atoms
                .weights
                .iter()
                .zip(h.iter())
                .map(|(&p, &h)| p as f64 * h)
                .sum();
            let robust = match self.tables {
                Some(tables) if self.radius > 0.0 => {
                    let u = action_vector(a).unwrap_or_else(Point::zeros);
                    let mean_next = cfg.dynamics.a * x + cfg.dynamics.b * u;
                    let problem = DualProblem {
                        reward: &cfg.reward,
                        atoms: self.atoms,
                        tables,
                        scene: &scene,
                        mean_next: &mean_next,
                        radius: self.radius,
                        witness_depths: &cfg.witness_depths,
                    };
                    problem.solve(h, &[], dual).value
                }
                _ => nominal,
            };
            *slot = ((robust - phi_s as f64) / scale_s as f64) as f32;
            stats.nominal_mean += nominal;
            stats.robust_gap += nominal - robust;
        }
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::episode_rng;
    use crate::fitted::shaping::Shaping;
    use rand::RngExt;

    /// Shaped targets plus `Phi(s)`, from shaped values `v_sh`, equal the unshaped targets
    /// from the values `Phi(z) + v_sh`: the identity behind "shaping leaves the argmax
    /// unchanged", checked on the real code path with the dual on and off.
    #[test]
    fn shaping_leaves_targets_and_their_argmax_unchanged_on_random_states() {
        let samples: Vec<[f32; 2]> = {
            let mut rng = episode_rng(3, 0);
            (0..400)
                .map(|_| [rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5])
                .collect()
        };
        let atoms = NoiseAtoms::kmeans(&samples, 8, &mut episode_rng(3, 1));
        let dual = crate::train::config::DualConfig::default();
        let tables = DualTables::new(&atoms, &dual).unwrap();
        let generator = SceneGenerator::Authors;
        let mut rng = episode_rng(11, 2);
        let mut compared = 0;
        for (radius, absorbing) in [(0.0f32, false), (0.067, false), (0.0, true), (0.067, true)] {
            let mut shaped = FittedConfig::recipe(1);
            shaped.absorbing_goal = absorbing;
            shaped.shaping = Shaping::Straight;
            shaped.bootstrap_cap = None;
            let mut plain = shaped.clone();
            plain.shaping = Shaping::Off;
            let bellman = |c| Bellman {
                config: c,
                atoms: &atoms,
                tables: Some(&tables),
                radius,
                generator: &generator,
            };
            let (bs, bp) = (bellman(&shaped), bellman(&plain));
            let top = shaped.goal_value(shaped.reward.r_goal * shaped.reward.scale);
            for _ in 0..40 {
                let (scene, start) = generator.sample(&mut rng, 20.0).unwrap();
                if scene.is_terminal(&start) {
                    continue;
                }
                let s: [f32; 8] = policy_core::state::assemble(&start, &scene);
                let mut z = Vec::new();
                for a in 0..MOVE_ACTIONS {
                    let u = action_vector(a).unwrap();
                    for w in &atoms.points {
                        z.push(start + u + Point::new(w[0], w[1]));
                    }
                }
                let v_sh: Vec<f32> = z.iter().map(|_| rng.random::<f32>() * 0.4 - 0.3).collect();
                let phi = ScenePotential::new(Shaping::Straight, None, &scene, top, 0.9);
                let v: Vec<f32> = z.iter().zip(&v_sh).map(|(p, v)| phi.at(p) + v).collect();
                let (mut h, mut d) = (Vec::new(), DualScratch::default());
                let (mut ys, mut yp) = ([0.0f32; 8], [0.0f32; 8]);
                bs.state_targets(&s, &z, &v_sh, &mut ys, &mut h, &mut d);
                bp.state_targets(&s, &z, &v, &mut yp, &mut h, &mut d);
                let phi_s = phi.at(&start);
                for (a, b) in ys.iter().zip(&yp) {
                    assert!((a + phi_s - b).abs() < 1e-5, "{a} + {phi_s} vs {b}");
                }
                assert_eq!(argmax(&ys), argmax(&yp));
                compared += 1;
            }
        }
        assert!(compared > 120);
    }
}
