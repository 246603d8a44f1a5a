//! The greedy oracle policy.
//!
//! [`OracleSolution::action`] does a one-step lookahead at the continuous position: the
//! same backup as value iteration (same noise samples, exact successor classification,
//! exact reward, interpolated `V`), maximised over the 8 movement actions. This is the
//! default because it uses the robot's real position: the grid argmax of the nearest node
//! ([`OracleSolution::action_nearest`]) acts as if the robot stood up to `h / sqrt 2`
//! away, which matters next to obstacles, where one step decides a collision. The grid
//! argmax is kept as a cheap alternative (no reward evaluations per decision).
//!
//! Measured on the paper scene (Sigma = 0.15 I, 64 samples, 1e4 episodes, docs/ORACLE.md)
//! the two agree within Monte Carlo error at h = 0.25 and 0.1 (reached 99.68 vs 99.70% at
//! flat cost 0, 45.06 vs 44.75% at 0.335, h = 0.25), and the grid argmax is over 100x cheaper
//! per decision. Lookahead stays the default: next to a solve its cost is negligible, and it
//! has no snapping error on the coarse grids used for many scenes.

use super::solve::OracleSolution;
use crate::env::episode::STATE_LEN;
use policy_core::actions::{action_vector, policy_action, MOVE_ACTIONS, NULL_ACTION};
use policy_core::reward::smooth;
use policy_core::scene::{Point, Region};

impl OracleSolution {
    /// Interpolated `V` at `p` (free corners only, see [`super::grid`]); 0 if terminal.
    pub fn value(&self, p: &Point) -> f32 {
        if self.scene.classify(p) != Region::Free {
            return 0.0;
        }
        let [gx, gy] = self.grid.coords(p);
        self.grid.interpolate(&self.cells, gx, gy)
    }

    /// Lookahead `Q(p, a)` of the 8 movement actions (the value-iteration backup at `p`).
    pub fn q_values(&self, p: &Point) -> [f32; MOVE_ACTIONS] {
        let inv_k = 1.0 / self.samples.len().max(1) as f32;
        let mut q = [0.0_f32; MOVE_ACTIONS];
        for (a, qa) in q.iter_mut().enumerate() {
            let u = action_vector(a).unwrap_or_else(Point::zeros);
            let mut sum = 0.0_f32;
            for w in &self.samples {
                let x = self.dynamics.step(p, &u, w);
                sum += smooth(&self.scene, &self.reward, &x) + self.gamma * self.value(&x);
            }
            *qa = sum * inv_k - self.flat_cost;
        }
        q
    }

    /// Greedy lookahead action at `p`: a movement action, or [`NULL_ACTION`] if `p` is
    /// terminal (the simulator forces the null action there anyway).
    pub fn action(&self, p: &Point) -> usize {
        if self.scene.classify(p) != Region::Free {
            return NULL_ACTION;
        }
        policy_action(&self.q_values(p), false)
    }

    /// Grid argmax of the node nearest to `p`; falls back to [`OracleSolution::action`]
    /// when that node is terminal (a free position just outside a terminal set).
    pub fn action_nearest(&self, p: &Point) -> usize {
        if self.scene.classify(p) != Region::Free {
            return NULL_ACTION;
        }
        match self.grid.nearest(p).map(|(i, j)| self.grid.index(i, j)) {
            Some(n)
                if self
                    .best
                    .get(n)
                    .is_some_and(|&a| usize::from(a) < MOVE_ACTIONS) =>
            {
                usize::from(self.best[n])
            }
            _ => self.action(p),
        }
    }

    /// [`OracleSolution::action`] over the simulator's 8-float state. Only the robot
    /// position (entries 0 and 1) is read: the solution is valid for its own scene only.
    pub fn policy(&self) -> impl Fn(&[f32; STATE_LEN]) -> usize + Sync + '_ {
        move |s| self.action(&Point::new(s[0], s[1]))
    }

    /// [`OracleSolution::action_nearest`] over the 8-float state (own scene only).
    pub fn policy_nearest(&self) -> impl Fn(&[f32; STATE_LEN]) -> usize + Sync + '_ {
        move |s| self.action_nearest(&Point::new(s[0], s[1]))
    }
}
