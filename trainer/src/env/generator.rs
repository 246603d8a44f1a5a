//! Per-episode scene and start sampling, and the goal-distance curriculum.

use super::EnvError;
use crate::rng::unit_f64;
use policy_core::scene::{Bounds, Disk, Obstacle, Point, Region, Scene, SceneSpec};
use rand::Rng;
use std::fmt;
use std::str::FromStr;

/// Candidates a rejection loop may draw before giving up.
pub const MAX_TRIES: usize = 10_000;

/// Full restarts (new obstacles and start) when no goal fits the sampled start.
pub const MAX_RESTARTS: usize = 1000;

/// Goal candidates per start before the start is redrawn. The authors retry the goal
/// only; redrawing differs just for starts whose admissible goal set is (nearly) empty,
/// e.g. `lambda = 0` next to an obstacle, where their loop would never end.
pub const GOAL_TRIES: usize = 1000;

/// Obstacle and goal radius in the paper's example and the authors' generator.
pub const RADIUS: f32 = 2.0;

/// Authors' generator: the second obstacle centre is the first plus this along x.
pub const AUTHORS_OFFSET_X: f32 = 7.0;

/// Authors' generator: range of the first obstacle centre, `[x_lo, x_hi] x [y_lo, y_hi]`.
pub const AUTHORS_FIRST_CENTER: [[f32; 2]; 2] = [[-8.0, 1.0], [-8.0, 8.0]];

/// How scenes and start positions are drawn for each episode.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SceneGenerator {
    /// The authors' code: two radius-2 circles 7 apart along x, first centre uniform in
    /// `[-8,1]x[-8,8]`; start uniform in the map unless inside an obstacle; radius-2 goal
    /// rejection-sampled until it is within `lambda` of the start, its centre is more than
    /// `R_obs + 2` from each obstacle centre and inside the map.
    Authors,
    /// Two radius-2 disjoint circles fully inside the map and a radius-2 goal with its centre
    /// in the map, placed independently and uniformly and kept only if the scene passes
    /// policy-core's validation with this Assumption-1 separation; start uniform in free
    /// space. `lambda` is ignored.
    Uniform {
        /// Minimum goal/obstacle distance `L_min` (>= 0).
        min_separation: f32,
    },
    /// One scene for every episode; start uniform in its free space. `lambda` is ignored.
    Fixed(Scene<2>),
}

/// Uniform `f32` in `[lo, hi]`.
fn uniform<R: Rng + ?Sized>(rng: &mut R, lo: f32, hi: f32) -> f32 {
    (f64::from(lo) + (f64::from(hi) - f64::from(lo)) * unit_f64(rng)) as f32
}

/// Uniform point in the box `[lo, hi]`.
fn uniform_point<R: Rng + ?Sized>(rng: &mut R, lo: Point, hi: Point) -> Point {
    let x = uniform(rng, lo.x, hi.x);
    Point::new(x, uniform(rng, lo.y, hi.y))
}

fn circle(center: Point) -> Obstacle {
    Obstacle::Circle(Disk {
        center,
        radius: RADIUS,
    })
}

/// A start uniform in `scene`'s map whose region is `Free`.
fn free_start<R: Rng + ?Sized>(rng: &mut R, scene: &Scene<2>) -> Result<Point, EnvError> {
    for _ in 0..MAX_TRIES {
        let p = uniform_point(rng, scene.bounds.lo, scene.bounds.hi);
        if scene.classify(&p) == Region::Free {
            return Ok(p);
        }
    }
    Err(EnvError::SamplingFailed {
        what: "free start position",
        tries: MAX_TRIES,
    })
}

impl SceneGenerator {
    /// The scene a model trained on this generator records in its header: the fixed scene,
    /// else the paper's example (whose geometry the random generators share).
    pub fn header_scene(&self) -> SceneSpec {
        match self {
            Self::Fixed(s) => s.to_spec(),
            _ => Scene::<2>::paper_default().to_spec(),
        }
    }

    /// Checks parameters (and the scene of [`SceneGenerator::Fixed`]).
    pub fn validate(&self) -> Result<(), EnvError> {
        match self {
            Self::Authors => Ok(()),
            Self::Uniform { min_separation } => {
                if min_separation.is_finite() && *min_separation >= 0.0 {
                    Ok(())
                } else {
                    Err(EnvError::InvalidConfig {
                        name: "min_separation",
                        reason: format!("{min_separation} must be finite and >= 0"),
                    })
                }
            }
            Self::Fixed(scene) => Ok(scene.validate(0.0)?),
        }
    }

    /// The network input of draw `k` of seed `seed`: the scene and start of
    /// `sample(&mut episode_rng(seed, k), lambda)` (what evaluation episode `k` starts from).
    pub fn start_state(&self, seed: u64, k: u64, lambda: f32) -> Result<[f32; 8], EnvError> {
        let mut rng = super::episode_rng(seed, k);
        let (scene, start) = self.sample(&mut rng, lambda)?;
        Ok(policy_core::state::assemble(&start, &scene))
    }

    /// Draws a scene and a start position; `lambda` bounds the start-goal distance for
    /// [`SceneGenerator::Authors`] only.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        lambda: f32,
    ) -> Result<(Scene<2>, Point), EnvError> {
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(EnvError::InvalidLambda { lambda });
        }
        match self {
            Self::Authors => sample_authors(rng, lambda),
            Self::Uniform { min_separation } => {
                self.validate()?;
                sample_uniform(rng, *min_separation)
            }
            Self::Fixed(scene) => {
                scene.validate(0.0)?;
                Ok((scene.clone(), free_start(rng, scene)?))
            }
        }
    }
}

fn sample_authors<R: Rng + ?Sized>(
    rng: &mut R,
    lambda: f32,
) -> Result<(Scene<2>, Point), EnvError> {
    let bounds = Bounds::default();
    let [[xl, xh], [yl, yh]] = AUTHORS_FIRST_CENTER;
    for _ in 0..MAX_RESTARTS {
        let c1 = Point::new(uniform(rng, xl, xh), uniform(rng, yl, yh));
        let c2 = c1 + Point::new(AUTHORS_OFFSET_X, 0.0);
        let obstacles = [circle(c1), circle(c2)];
        let mut start = None;
        for _ in 0..MAX_TRIES {
            let p = uniform_point(rng, bounds.lo, bounds.hi);
            if !obstacles.iter().any(|o| o.contains(&p)) {
                start = Some(p);
                break;
            }
        }
        let Some(start) = start else {
            continue;
        };
        // Proposing in the map clipped to the lambda-box around the start and rejecting
        // gives the same law as the authors' proposal over the whole map (uniform on the
        // accepted set), with far fewer rejections for small lambda.
        let lo = Point::new(
            (start.x - lambda).max(bounds.lo.x),
            (start.y - lambda).max(bounds.lo.y),
        );
        let hi = Point::new(
            (start.x + lambda).min(bounds.hi.x),
            (start.y + lambda).min(bounds.hi.y),
        );
        let clearance = RADIUS + RADIUS;
        for _ in 0..GOAL_TRIES {
            let g = uniform_point(rng, lo, hi);
            let ok = (g - start).norm() <= lambda
                && bounds.contains(&g)
                && [c1, c2].iter().all(|c| (g - c).norm() > clearance);
            if ok {
                let scene = Scene {
                    bounds,
                    goal: Disk {
                        center: g,
                        radius: RADIUS,
                    },
                    obstacles,
                };
                // The rule above implies Assumption 1 with L_min = 0; checked, not assumed.
                scene.validate(0.0)?;
                return Ok((scene, start));
            }
        }
    }
    Err(EnvError::SamplingFailed {
        what: "authors scene (goal within lambda of the start)",
        tries: MAX_RESTARTS * GOAL_TRIES,
    })
}

fn sample_uniform<R: Rng + ?Sized>(
    rng: &mut R,
    min_separation: f32,
) -> Result<(Scene<2>, Point), EnvError> {
    let bounds = Bounds::default();
    let inset = Point::new(RADIUS, RADIUS);
    for _ in 0..MAX_TRIES {
        let c1 = uniform_point(rng, bounds.lo + inset, bounds.hi - inset);
        let c2 = uniform_point(rng, bounds.lo + inset, bounds.hi - inset);
        let g = uniform_point(rng, bounds.lo, bounds.hi);
        // The paper's obstacles are disjoint.
        if (c1 - c2).norm() <= 2.0 * RADIUS {
            continue;
        }
        let scene = Scene {
            bounds,
            goal: Disk {
                center: g,
                radius: RADIUS,
            },
            obstacles: [circle(c1), circle(c2)],
        };
        if scene.validate(min_separation).is_ok() {
            let start = free_start(rng, &scene)?;
            return Ok((scene, start));
        }
    }
    Err(EnvError::SamplingFailed {
        what: "uniform scene satisfying Assumption 1",
        tries: MAX_TRIES,
    })
}

impl fmt::Display for SceneGenerator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Authors => write!(f, "authors"),
            Self::Uniform { min_separation } => write!(f, "uniform:{min_separation}"),
            Self::Fixed(_) => write!(f, "fixed"),
        }
    }
}

impl FromStr for SceneGenerator {
    type Err = EnvError;

    /// `authors`, `uniform` (separation 0) or `uniform:SEP`; scene files are the caller's.
    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| EnvError::InvalidSpec {
            spec: spec.to_string(),
            reason,
        };
        let lower = spec.trim().to_ascii_lowercase();
        let g = match lower.split_once(':') {
            None if lower == "authors" => Self::Authors,
            None if lower == "uniform" => Self::Uniform {
                min_separation: 0.0,
            },
            Some(("uniform", sep)) => Self::Uniform {
                min_separation: sep
                    .trim()
                    .parse()
                    .map_err(|_| bad(format!("separation {sep:?} is not a number")))?,
            },
            _ => return Err(bad("expected `authors`, `uniform` or `uniform:SEP`".into())),
        };
        g.validate().map_err(|e| bad(e.to_string()))?;
        Ok(g)
    }
}

/// The goal-distance curriculum: `lambda` rises linearly from `start` to `end` over the
/// first `ramp` fraction of training, then stays at `end`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lambda {
    /// Value at progress 0.
    pub start: f32,
    /// Value from progress `ramp` on.
    pub end: f32,
    /// Fraction of training over which the ramp runs, in `[0, 1]`.
    pub ramp: f32,
}

impl Default for Lambda {
    /// The authors' schedule, [`Lambda::authors`].
    fn default() -> Self {
        Self::authors()
    }
}

impl Lambda {
    /// The authors' code: 3 to 40 over the first 75% of training.
    pub const fn authors() -> Self {
        Self {
            start: 3.0,
            end: 40.0,
            ramp: 0.75,
        }
    }

    /// A schedule that is `value` throughout.
    pub const fn constant(value: f32) -> Self {
        Self {
            start: value,
            end: value,
            ramp: 0.0,
        }
    }

    /// `lambda` at training progress `progress` (clamped to `[0, 1]`; NaN counts as 0).
    pub fn lambda_at(&self, progress: f32) -> f32 {
        let p = if progress.is_nan() {
            0.0
        } else {
            progress.clamp(0.0, 1.0)
        };
        // `p >= ramp` also covers ramp == 0 without dividing by zero.
        if p >= self.ramp {
            self.end
        } else {
            self.start + (self.end - self.start) * (p / self.ramp)
        }
    }
}
