//! Rewards: the discontinuous reward (paper eqn. discont_reward), its tanh smoothing
//! (eqn. cont_reward) and Lipschitz bounds for the smoothed reward.
//!
//! # The Lipschitz constant near map corners
//!
//! The paper's Theorem states `L_r = max(|r_goal|, |r_obs|) / (2 delta)` (5 for the paper
//! constants), arguing that the terms "do not interfere". That is false in general:
//!
//! * **Corners.** The border term is a sum over the two axes. At a corner such as
//!   `(10, 10)` both axis terms are at their steepest, with orthogonal gradients of norm
//!   `|r_obs| / (2 delta)` each, so the gradient norm is `sqrt(2) |r_obs| / (2 delta)`
//!   (7.0711 for the paper constants). Central differences on the paper scene measure
//!   7.0708 at `(10, 10)` and at most 5.0002 on edges and circle boundaries away from
//!   corners (see the unit tests), so 5 is **not** a valid bound at corners.
//! * **Touching terms.** Assumption 1 only separates the goal from the obstacles. A goal
//!   disk tangent to a border from inside (e.g. goal `(8, 0)`, radius 2, at `(10, 0)`)
//!   or obstacles overlapping each other or the border let two gradients add up to
//!   `(|r_goal| + |r_obs|) / (2 delta)` = 10 (measured: 9.9999 at `(10, 0)`).
//!
//! [`lipschitz`] therefore returns a bound that is valid for every validated scene:
//! each term `k` contributes at most `a_k sech^2(D_k(p) / delta)` to the gradient norm,
//! where `D_k` is the distance to the term's transition set, and two terms whose transition
//! sets are `s_kl` apart satisfy `D_k + D_l >= s_kl`; with `k` the nearest term every other
//! term has `D_l >= s_kl / 2`, giving `L = max_k (a_k + sum_{l != k} a_l sech^2(s_kl / (2 delta)))`.
//! The border counts as one term with `a = sqrt(2) |r_obs| / (2 delta)`. For the paper
//! scene this is 7.0711 (the corner value: the other terms are >= 1.59 apart, so their
//! cross terms are below 1e-6). [`lipschitz_paper`] keeps the paper's formula for
//! reproducing its numbers.

use crate::scene::{Bounds, Disk, Obstacle, Point, QRect, Region, Scene};
use core::f32::consts::SQRT_2;

/// Largest magnitude of `r_travel`, `r_goal`, `r_obs` and `scale`.
///
/// With these and `delta >= ` [`MIN_DELTA`], a reward is below 1.5e13 in magnitude and
/// [`lipschitz`] below 3e19 for any scene (at most 10 terms of amplitude `|r| / (2 delta)`,
/// times 4 pieces), so rewards, Lipschitz constants and the penalties built from them stay
/// finite in `f32`.
pub const MAX_REWARD_MAGNITUDE: f32 = 1e6;
/// Smallest tanh slope `delta`: `1 / delta` and `|r| / (2 delta)` stay far inside `f32`.
pub const MIN_DELTA: f32 = 1e-6;

/// Errors from validating [`RewardParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum RewardError {
    /// A reward constant is NaN or infinite.
    NonFinite {
        /// The field name.
        field: &'static str,
    },
    /// A reward constant is finite but beyond [`MAX_REWARD_MAGNITUDE`] in magnitude.
    TooLarge {
        /// The field name.
        field: &'static str,
        /// The offending value.
        value: f32,
    },
    /// `delta` is not a finite number of at least [`MIN_DELTA`].
    InvalidDelta {
        /// The offending value.
        delta: f32,
    },
    /// `scale` is zero, not finite or beyond [`MAX_REWARD_MAGNITUDE`] in magnitude.
    InvalidScale {
        /// The offending value.
        scale: f32,
    },
    /// `goal_center_frac` is outside `(0, 1]`.
    InvalidGoalCenterFrac {
        /// The offending value.
        frac: f32,
    },
}

impl core::fmt::Display for RewardError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { field } => write!(f, "reward parameter `{field}` is not finite"),
            Self::TooLarge { field, value } => write!(
                f,
                "reward parameter `{field}` = {value:e} exceeds {MAX_REWARD_MAGNITUDE:e} in \
                 magnitude"
            ),
            Self::InvalidDelta { delta } => write!(
                f,
                "tanh slope delta = {delta} must be > 0 (at least {MIN_DELTA:e}) and finite"
            ),
            Self::InvalidScale { scale } => write!(
                f,
                "reward scale {scale} must be finite, non-zero and at most \
                 {MAX_REWARD_MAGNITUDE:e} in magnitude"
            ),
            Self::InvalidGoalCenterFrac { frac } => {
                write!(f, "goal_center_frac {frac} must be in (0, 1]")
            }
        }
    }
}

impl core::error::Error for RewardError {}

/// How the pieces of a stitched obstacle are combined inside its tanh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum StitchRule {
    /// `max_j d_q,j`: the signed distance of the union of pieces; 1-Lipschitz, so the
    /// term keeps the paper's `|r_obs| / (2 delta)`.
    #[default]
    Union,
    /// The paper's literal `sum_j d_q,j`. Its zero set is not the union of the pieces
    /// (with two far-apart pieces the sum is negative everywhere) and its Lipschitz constant
    /// is `M_i |r_obs| / (2 delta)`, not the `|r_obs| / (2 delta)` the paper claims.
    PaperSum,
}

/// Reward constants and the smoothing slope.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RewardParams {
    /// Per-step travel penalty.
    pub r_travel: f32,
    /// Reward for being in the goal.
    pub r_goal: f32,
    /// Penalty for an obstacle or the outside of the map.
    pub r_obs: f32,
    /// tanh slope `delta` (> 0).
    pub delta: f32,
    /// Overall multiplier (the authors' saved models use 0.1).
    pub scale: f32,
    /// The goal tanh is centred at `goal_center_frac * R_goal` (authors: 0.95).
    pub goal_center_frac: f32,
    /// How stitched obstacles are combined.
    pub stitch: StitchRule,
}

impl Default for RewardParams {
    /// The paper's constants, see [`RewardParams::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

impl RewardParams {
    /// The paper: `-0.001, 1, -1`, `delta = 0.1`, no scaling, goal tanh at `R_goal`.
    pub const fn paper() -> Self {
        Self {
            r_travel: -0.001,
            r_goal: 1.0,
            r_obs: -1.0,
            delta: 0.1,
            scale: 1.0,
            goal_center_frac: 1.0,
            stitch: StitchRule::Union,
        }
    }

    /// The authors' code: paper constants, scale 0.1, goal tanh at `0.95 R_goal`.
    pub const fn authors() -> Self {
        Self {
            scale: 0.1,
            goal_center_frac: 0.95,
            ..Self::paper()
        }
    }

    /// Checks that the constants are finite and within [`MAX_REWARD_MAGNITUDE`],
    /// `delta >= ` [`MIN_DELTA`], `scale != 0` and within [`MAX_REWARD_MAGNITUDE`], frac in
    /// `(0, 1]`.
    pub fn validate(&self) -> Result<(), RewardError> {
        for (value, field) in [
            (self.r_travel, "r_travel"),
            (self.r_goal, "r_goal"),
            (self.r_obs, "r_obs"),
        ] {
            if !value.is_finite() {
                return Err(RewardError::NonFinite { field });
            }
            if libm::fabsf(value) > MAX_REWARD_MAGNITUDE {
                return Err(RewardError::TooLarge { field, value });
            }
        }
        if !(self.delta.is_finite() && self.delta >= MIN_DELTA) {
            return Err(RewardError::InvalidDelta { delta: self.delta });
        }
        if !self.scale.is_finite()
            || self.scale == 0.0
            || libm::fabsf(self.scale) > MAX_REWARD_MAGNITUDE
        {
            return Err(RewardError::InvalidScale { scale: self.scale });
        }
        let frac = self.goal_center_frac;
        if !(frac > 0.0 && frac <= 1.0) {
            return Err(RewardError::InvalidGoalCenterFrac { frac });
        }
        Ok(())
    }
}

/// `1 + tanh(z)` computed as `2 / (1 + e^(-2z))`, which has no cancellation when
/// `tanh(z)` is close to -1 (the usual case: far from the shape).
fn one_plus_tanh(z: f32) -> f32 {
    2.0 / (1.0 + libm::expf(-2.0 * z))
}

/// `sech^2(x)` as `4t / (1 + t)^2` with `t = e^(-2|x|)`, overflow-free for any `x`.
fn sech2(x: f32) -> f32 {
    let t = libm::expf(-2.0 * libm::fabsf(x));
    4.0 * t / ((1.0 + t) * (1.0 + t))
}

/// An argument above which `e^x` exceeds `f32::MAX` by more than half an ulp, so every
/// `expf` returns `+inf` (`ln f32::MAX = 88.7228`; the margin covers any rounding).
const EXP_OVERFLOWS_ABOVE: f32 = 89.0;

/// `1 + tanh(d_i / delta)` of one obstacle, bit for bit, skipping the q-norms of a union
/// whose ceiling already saturates the tanh.
///
/// For `d <= c` (the ceiling, [`Obstacle::signed_distance_ceiling`]) and `inv_delta > 0`,
/// rounding is monotone, so `-2 fl(d inv_delta) >= -2 fl(c inv_delta)`; once that exceeds
/// [`EXP_OVERFLOWS_ABOVE`], [`one_plus_tanh`] computes `2 / (1 + inf) = +0.0` whatever `d`
/// is, and that is what is returned. Most of a map is this far (`4.45 delta`) from a shape.
fn obstacle_term(obstacle: &Obstacle, rule: StitchRule, p: &Point, inv_delta: f32) -> f32 {
    if rule == StitchRule::Union && inv_delta > 0.0 && inv_delta.is_finite() {
        if let Some(ceiling) = obstacle.signed_distance_ceiling(p) {
            if -2.0 * (ceiling * inv_delta) > EXP_OVERFLOWS_ABOVE {
                return 0.0;
            }
        }
    }
    one_plus_tanh(obstacle_distance(obstacle, rule, p) * inv_delta)
}

/// The distance function `d_i` of an obstacle inside its tanh, positive inside.
pub fn obstacle_distance(obstacle: &Obstacle, rule: StitchRule, p: &Point) -> f32 {
    match (obstacle, rule) {
        (Obstacle::Stitched(pieces), StitchRule::PaperSum) => {
            pieces.iter().map(|r| r.signed_distance(p)).sum()
        }
        _ => obstacle.signed_distance(p),
    }
}

fn collision_value(params: &RewardParams) -> f32 {
    (params.r_travel + params.r_obs) * params.scale
}

/// Paper eqn. discont_reward: `scale * (r_travel + {r_goal in goal, r_obs on collision})`,
/// with regions from [`Scene::classify`] (so outside the map and non-finite `p` collide).
pub fn discontinuous<const M: usize>(scene: &Scene<M>, params: &RewardParams, p: &Point) -> f32 {
    let bonus = match scene.classify(p) {
        Region::Goal => params.r_goal,
        Region::Collision => params.r_obs,
        Region::Free => 0.0,
    };
    (params.r_travel + bonus) * params.scale
}

/// Paper eqn. cont_reward: the tanh-smoothed reward, times `scale`.
///
/// Goal term centred at `goal_center_frac * R_goal`, one border term per axis, one tanh per
/// obstacle with `d_i` from [`obstacle_distance`]. A non-finite `p` returns the collision
/// value `scale * (r_travel + r_obs)` (as [`discontinuous`] does) instead of NaN. The
/// scene and parameters are assumed validated; otherwise the result may be NaN. Stitched
/// obstacles skip the q-norms that cannot change the result; the value
/// is bit for bit the one every piece gives, so the Lipschitz bounds below are untouched.
pub fn smooth<const M: usize>(scene: &Scene<M>, params: &RewardParams, p: &Point) -> f32 {
    if !(p.x.is_finite() && p.y.is_finite()) {
        return collision_value(params);
    }
    let inv_delta = 1.0 / params.delta;
    let goal_r = params.goal_center_frac * scene.goal.radius;
    let goal_d = goal_r - libm::hypotf(p.x - scene.goal.center.x, p.y - scene.goal.center.y);
    let goal = 0.5 * params.r_goal * one_plus_tanh(goal_d * inv_delta);

    let b = &scene.bounds;
    let border_sum = one_plus_tanh((b.lo.x - p.x) * inv_delta)
        + one_plus_tanh((p.x - b.hi.x) * inv_delta)
        + one_plus_tanh((b.lo.y - p.y) * inv_delta)
        + one_plus_tanh((p.y - b.hi.y) * inv_delta);
    let border = 0.5 * params.r_obs * border_sum;

    let obs_sum: f32 = scene
        .obstacles
        .iter()
        .map(|o| obstacle_term(o, params.stitch, p, inv_delta))
        .sum();
    let obstacles = 0.5 * params.r_obs * obs_sum;

    (params.r_travel + goal + border + obstacles) * params.scale
}

/// The paper's Theorem: `max(|r_goal|, |r_obs|) / (2 delta) * |scale|` (5 for the paper).
///
/// Not a valid bound near map corners or where terms touch; see the module docs and use
/// [`lipschitz`] for anything safety-relevant. Returns `+inf` for invalid parameters.
pub fn lipschitz_paper<const M: usize>(scene: &Scene<M>, params: &RewardParams) -> f32 {
    let _ = scene;
    if params.validate().is_err() {
        return f32::INFINITY;
    }
    libm::fabsf(params.r_goal).max(libm::fabsf(params.r_obs)) / (2.0 * params.delta)
        * libm::fabsf(params.scale)
}

/// Where a term's tanh argument is zero, as far as the separation bound is concerned.
#[derive(Clone, Copy)]
enum Geom<'a> {
    /// Exact Euclidean signed distance to a circle of this radius.
    Circle(Point, f32),
    /// Distance to the four border lines.
    Border(&'a Bounds),
    /// 1-Lipschitz union of q-rectangles.
    Union(&'a [QRect]),
    /// No usable geometry (PaperSum): assumed to touch everything.
    Opaque,
}

#[derive(Clone, Copy)]
struct Term<'a> {
    amp: f32,
    geom: Geom<'a>,
}

fn term<'a, const M: usize>(
    scene: &'a Scene<M>,
    params: &RewardParams,
    k: usize,
) -> Option<Term<'a>> {
    let a_goal = libm::fabsf(params.r_goal) / (2.0 * params.delta);
    let a_obs = libm::fabsf(params.r_obs) / (2.0 * params.delta);
    match k {
        0 => Some(Term {
            amp: a_goal,
            geom: Geom::Circle(
                scene.goal.center,
                params.goal_center_frac * scene.goal.radius,
            ),
        }),
        1 => Some(Term {
            amp: SQRT_2 * a_obs,
            geom: Geom::Border(&scene.bounds),
        }),
        _ => scene
            .obstacles
            .get(k - 2)
            .map(|o| match (o, params.stitch) {
                (Obstacle::Circle(Disk { center, radius }), _) => Term {
                    amp: a_obs,
                    geom: Geom::Circle(*center, *radius),
                },
                (Obstacle::Stitched(p), StitchRule::Union) => Term {
                    amp: if p.is_empty() { 0.0 } else { a_obs },
                    geom: Geom::Union(p),
                },
                (Obstacle::Stitched(p), StitchRule::PaperSum) => Term {
                    amp: a_obs * p.len() as f32,
                    geom: Geom::Opaque,
                },
            }),
    }
}

/// Lower bound on the Euclidean distance from any point of a circle to a square piece.
fn circle_piece_gap(c: Point, r: f32, piece: &QRect) -> f32 {
    let dx = libm::fabsf(c.x - piece.center.x);
    let dy = libm::fabsf(c.y - piece.center.y);
    let h = piece.half_extent;
    let near = libm::hypotf((dx - h).max(0.0), (dy - h).max(0.0));
    let far = libm::hypotf(dx + h, dy + h);
    (near - r).max(r - far).max(0.0)
}

/// Distance from the border lines to a square piece.
fn border_piece_gap(b: &Bounds, piece: &QRect) -> f32 {
    let h = piece.half_extent;
    let c = piece.center;
    [
        libm::fabsf(c.x - b.lo.x),
        libm::fabsf(c.x - b.hi.x),
        libm::fabsf(c.y - b.lo.y),
        libm::fabsf(c.y - b.hi.y),
    ]
    .into_iter()
    .map(|d| (d - h).max(0.0))
    .fold(f32::INFINITY, f32::min)
}

/// Lower bound on `D_k(p) + D_l(p)` for all `p` (see the module docs); 0 if unknown.
fn separation(a: Geom<'_>, b: Geom<'_>) -> f32 {
    // Inside a union, the 1-Lipschitz distance of a point `s` away from every square is
    // at most `-s / sqrt(2)`, because the excess over the square is spread over two axes.
    let union_gap = |pieces: &[QRect], gap: &dyn Fn(&QRect) -> f32| {
        pieces.iter().map(gap).fold(f32::INFINITY, f32::min) / SQRT_2
    };
    let s = match (a, b) {
        (Geom::Circle(c1, r1), Geom::Circle(c2, r2)) => {
            let d = libm::hypotf(c1.x - c2.x, c1.y - c2.y);
            (d - r1 - r2).max(libm::fabsf(r1 - r2) - d)
        }
        (Geom::Circle(c, r), Geom::Border(bd)) | (Geom::Border(bd), Geom::Circle(c, r)) => [
            libm::fabsf(c.x - bd.lo.x),
            libm::fabsf(c.x - bd.hi.x),
            libm::fabsf(c.y - bd.lo.y),
            libm::fabsf(c.y - bd.hi.y),
        ]
        .into_iter()
        .map(|d| d - r)
        .fold(f32::INFINITY, f32::min),
        (Geom::Circle(c, r), Geom::Union(p)) | (Geom::Union(p), Geom::Circle(c, r)) => {
            union_gap(p, &|q| circle_piece_gap(c, r, q))
        }
        (Geom::Border(bd), Geom::Union(p)) | (Geom::Union(p), Geom::Border(bd)) => {
            union_gap(p, &|q| border_piece_gap(bd, q))
        }
        _ => 0.0,
    };
    // NaN (unvalidated geometry) and overlaps both mean "may touch".
    s.max(0.0)
}

/// A Lipschitz bound of [`smooth`] valid everywhere in the plane, including map corners.
///
/// `max_k (a_k + sum_{l != k} a_l sech^2(s_kl / (2 delta))) * |scale|` with the border
/// counted once at `sqrt(2) |r_obs| / (2 delta)`; see the module docs for the derivation.
/// 7.0711 for the paper scene and constants (vs. the paper's 5). Returns `+inf` when the
/// parameters or the scene's shapes are invalid, since no finite bound is known then.
pub fn lipschitz<const M: usize>(scene: &Scene<M>, params: &RewardParams) -> f32 {
    if params.validate().is_err()
        || scene.bounds.validate().is_err()
        || scene.goal.validate(crate::scene::ScenePart::Goal).is_err()
        || scene
            .obstacles
            .iter()
            .enumerate()
            .any(|(i, o)| o.validate(i).is_err())
    {
        return f32::INFINITY;
    }
    let n = M + 2;
    let half_inv_delta = 0.5 / params.delta;
    let mut best = 0.0_f32;
    for k in 0..n {
        let Some(tk) = term(scene, params, k) else {
            continue;
        };
        let mut total = tk.amp;
        for l in (0..n).filter(|&l| l != k) {
            if let Some(tl) = term(scene, params, l) {
                total += tl.amp * sech2(separation(tk.geom, tl.geom) * half_inv_delta);
            }
        }
        best = best.max(total);
    }
    best * libm::fabsf(params.scale)
}

#[cfg(test)]
#[path = "reward_tests.rs"]
mod tests;
