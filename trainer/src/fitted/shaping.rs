//! Potential-based reward shaping (Ng, Harada and Russell 1999) with a distance-to-goal
//! potential.
//!
//! With `Phi(x) = r_goal * scale * gamma^max(0, d(x) - R_goal - 1)`, `d` the length of a
//! route to the goal centre (straight, or around the obstacles grown by a margin), `Phi` is
//! the discounted goal reward of that route taken in noise-free unit steps. The network
//! learns `Q_sh(s, a) = Q(s, a) - Phi(s)`. The identity
//! `Q(s, a) - Phi(s) = E[r + gamma (1 - terminal) (Phi(s') + max Q_sh(s'))] - Phi(s)`
//! is exact, so `Q_sh` is the fixed point of the shaped Bellman operator and its argmax over
//! actions is `Q`'s: `Phi(s)` is one number per state. The robust infimum is taken over the
//! unshaped `h(z) = r(z) + gamma (1 - terminal) (Phi(z) + V_sh(z))`, so it is unchanged too.
//! The exported network's Q-values are `Q - Phi(s)`: about 0 where the route is free of
//! risk, negative where noise or obstacles make it worse than the potential.

use policy_core::scene::{Point, Scene};
use serde::{Deserialize, Serialize};

use super::geodesic::Geodesic;

/// Clearance `--shaping geodesic` adds to obstacle radii unless `--shaping-margin` says
/// otherwise.
pub const DEFAULT_GEODESIC_MARGIN: f32 = 0.75;

/// Which potential shapes the targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shaping {
    /// No shaping: the network learns `Q` itself.
    Off,
    /// Straight-line distance to the goal, ignoring obstacles.
    Straight,
    /// Shortest route around the circular obstacles grown by `margin` metres.
    Geodesic {
        /// Clearance added to every obstacle radius.
        margin: f32,
    },
}

impl Shaping {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Straight => "straight",
            Self::Geodesic { .. } => "geodesic",
        }
    }
}

/// The potential of one scene, and the per-state scale of the learned values.
pub struct ScenePotential {
    floor: Option<f32>,
    route: Route,
    goal_radius: f32,
    top: f32,
    gamma: f32,
}

enum Route {
    Off,
    Straight(Point),
    Geodesic(Box<Geodesic>),
}

impl ScenePotential {
    /// The potential of `scene` under `shaping`, `goal_value` at the goal's edge.
    pub fn new(
        shaping: Shaping,
        floor: Option<f32>,
        scene: &Scene<2>,
        goal_value: f32,
        gamma: f32,
    ) -> Self {
        let route = match shaping {
            Shaping::Off => Route::Off,
            Shaping::Straight => Route::Straight(scene.goal.center),
            Shaping::Geodesic { margin } => Route::Geodesic(Box::new(Geodesic::new(scene, margin))),
        };
        Self {
            floor,
            route,
            goal_radius: scene.goal.radius,
            top: goal_value,
            gamma,
        }
    }

    /// `Phi(x)`.
    pub fn at(&self, x: &Point) -> f32 {
        let d = match &self.route {
            Route::Off => return 0.0,
            Route::Straight(g) => (x - g).norm(),
            Route::Geodesic(g) => g.distance(x),
        };
        self.top * self.gamma.powf((d - self.goal_radius - 1.0).max(0.0))
    }

    /// The value scale `c = max(Phi(x), floor)` for a potential `phi` (1 without a floor):
    /// the network learns `(Q - Phi) / c`.
    pub fn scale(&self, phi: f32) -> f32 {
        self.floor.map_or(1.0, |f| phi.abs().max(f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy_core::reward::RewardParams;

    #[test]
    fn potential_is_the_goal_reward_near_the_goal_and_decays_by_gamma_per_metre() {
        let scene = Scene::<2>::paper_default();
        let r = RewardParams::default();
        let g = scene.goal.center;
        let edge = scene.goal.radius;
        let phi = ScenePotential::new(Shaping::Straight, None, &scene, r.r_goal, 0.9);
        let at = |d: f32| phi.at(&Point::new(g.x + edge + d, g.y));
        assert_eq!(at(0.5), 1.0);
        assert!((at(3.0) - 0.81).abs() < 1e-6);
        assert!((at(4.0) / at(3.0) - 0.9).abs() < 1e-6);
        assert_eq!(
            ScenePotential::new(Shaping::Off, None, &scene, r.r_goal, 0.9).at(&g),
            0.0
        );
        // Around obstacles a route is never shorter than the straight line.
        let geo = ScenePotential::new(
            Shaping::Geodesic { margin: 0.5 },
            None,
            &scene,
            r.r_goal,
            0.9,
        );
        for k in 0..100 {
            let p = Point::new(-9.5 + 0.19 * k as f32, -9.0 + 0.18 * k as f32);
            assert!(geo.at(&p) <= phi.at(&p) + 1e-6);
        }
    }
}
