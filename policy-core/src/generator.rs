//! (`calibrate`) Per-episode scene and start sampling: the scene generators the trainer
//! trains and evaluates on and that calibration states are drawn from.
//!
//! They live here, beside the scene geometry, so the exporter and the host draw the same
//! calibration states (the trainer re-exports them as `trainer::env::SceneGenerator`).

use alloc::string::{String, ToString};
use core::fmt;
use core::str::FromStr;

use rand::Rng;

use crate::rng::{episode_rng, unit_f64};
use crate::scene::{Bounds, Disk, Obstacle, Point, Region, Scene, SceneError, SceneSpec};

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

/// Why a scene or start could not be drawn.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SampleError {
    /// A rejection loop found nothing acceptable within its try budget.
    SamplingFailed {
        /// What was being sampled.
        what: &'static str,
        /// How many candidates were tried.
        tries: usize,
    },
    /// `lambda` is NaN, infinite or negative.
    InvalidLambda {
        /// The offending value.
        lambda: f32,
    },
    /// A scene failed validation.
    Scene(SceneError),
    /// [`SceneGenerator::Uniform`]'s separation is NaN, infinite or negative.
    InvalidSeparation {
        /// The offending value.
        min_separation: f32,
    },
}

impl SampleError {
    /// What is wrong with [`SampleError::InvalidSeparation`]'s value, without the field name.
    pub fn separation_reason(min_separation: f32) -> String {
        alloc::format!("{min_separation} must be finite and >= 0")
    }
}

impl fmt::Display for SampleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SamplingFailed { what, tries } => {
                write!(f, "could not sample a valid {what} in {tries} tries")
            }
            Self::InvalidLambda { lambda } => {
                write!(
                    f,
                    "goal distance bound lambda = {lambda} must be finite and >= 0"
                )
            }
            Self::Scene(e) => write!(f, "invalid scene: {e}"),
            Self::InvalidSeparation { min_separation } => write!(
                f,
                "`min_separation`: {}",
                Self::separation_reason(*min_separation)
            ),
        }
    }
}

impl core::error::Error for SampleError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Scene(e) => Some(e),
            _ => None,
        }
    }
}

impl From<SceneError> for SampleError {
    fn from(e: SceneError) -> Self {
        Self::Scene(e)
    }
}

/// A generator specification ([`SceneGenerator`]'s `FromStr`) that names no generator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecError {
    /// The specification as given.
    pub spec: String,
    /// Why it was rejected.
    pub reason: String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "scene generator {:?}: {}", self.spec, self.reason)
    }
}

impl core::error::Error for SpecError {}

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
fn free_start<R: Rng + ?Sized>(rng: &mut R, scene: &Scene<2>) -> Result<Point, SampleError> {
    for _ in 0..MAX_TRIES {
        let p = uniform_point(rng, scene.bounds.lo, scene.bounds.hi);
        if scene.classify(&p) == Region::Free {
            return Ok(p);
        }
    }
    Err(SampleError::SamplingFailed {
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
    pub fn validate(&self) -> Result<(), SampleError> {
        match self {
            Self::Authors => Ok(()),
            Self::Uniform { min_separation } => {
                if min_separation.is_finite() && *min_separation >= 0.0 {
                    Ok(())
                } else {
                    Err(SampleError::InvalidSeparation {
                        min_separation: *min_separation,
                    })
                }
            }
            Self::Fixed(scene) => Ok(scene.validate(0.0)?),
        }
    }

    /// The network input of draw `k` of seed `seed`: the scene and start of
    /// `sample(&mut episode_rng(seed, k), lambda)` (what evaluation episode `k` starts from).
    pub fn start_state(&self, seed: u64, k: u64, lambda: f32) -> Result<[f32; 8], SampleError> {
        let mut rng = episode_rng(seed, k);
        let (scene, start) = self.sample(&mut rng, lambda)?;
        Ok(crate::state::assemble(&start, &scene))
    }

    /// Draws a scene and a start position; `lambda` bounds the start-goal distance for
    /// [`SceneGenerator::Authors`] only.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        lambda: f32,
    ) -> Result<(Scene<2>, Point), SampleError> {
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(SampleError::InvalidLambda { lambda });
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
) -> Result<(Scene<2>, Point), SampleError> {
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
    Err(SampleError::SamplingFailed {
        what: "authors scene (goal within lambda of the start)",
        tries: MAX_RESTARTS * GOAL_TRIES,
    })
}

fn sample_uniform<R: Rng + ?Sized>(
    rng: &mut R,
    min_separation: f32,
) -> Result<(Scene<2>, Point), SampleError> {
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
    Err(SampleError::SamplingFailed {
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
    type Err = SpecError;

    /// `authors`, `uniform` (separation 0) or `uniform:SEP`; scene files are the caller's.
    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| SpecError {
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
                    .map_err(|_| bad(alloc::format!("separation {sep:?} is not a number")))?,
            },
            _ => return Err(bad("expected `authors`, `uniform` or `uniform:SEP`".into())),
        };
        g.validate().map_err(|e| bad(e.to_string()))?;
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_say_why() {
        assert_eq!("Authors".parse(), Ok(SceneGenerator::Authors));
        assert_eq!(
            " uniform:1.5".parse(),
            Ok(SceneGenerator::Uniform {
                min_separation: 1.5
            })
        );
        for (spec, why) in [
            ("uniform:-1", "`min_separation`: -1 must be finite and >= 0"),
            ("uniform:x", "separation \"x\" is not a number"),
            (
                "authors:1",
                "expected `authors`, `uniform` or `uniform:SEP`",
            ),
        ] {
            let err = spec.parse::<SceneGenerator>().unwrap_err();
            assert_eq!(err.reason, why, "{spec}");
            assert!(
                err.to_string()
                    .starts_with(&alloc::format!("scene generator {spec:?}: ")),
                "{err}"
            );
        }
    }

    #[test]
    fn draws_are_seeded_and_bad_lambdas_refused() {
        let g = SceneGenerator::Authors;
        let a = g.start_state(5, 0, 20.0);
        assert_eq!(a, g.start_state(5, 0, 20.0));
        assert_ne!(a, g.start_state(5, 1, 20.0));
        for lambda in [f32::NAN, -1.0, f32::INFINITY] {
            let err = g.start_state(5, 0, lambda).unwrap_err();
            assert!(matches!(err, SampleError::InvalidLambda { .. }), "{err:?}");
        }
        let err = SceneGenerator::Uniform {
            min_separation: f32::NAN,
        }
        .start_state(1, 0, 20.0)
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "`min_separation`: NaN must be finite and >= 0"
        );
    }
}
