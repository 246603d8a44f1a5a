//! Scene geometry: map bounds, goal disk, obstacles, region classification and the
//! validation of the paper's Assumption 1 (goal/obstacle separation).
//!
//! Sign convention: every `signed_distance` is **positive inside** the shape, zero on its
//! boundary and negative outside, matching the paper's `d_2` and `d_q` so that
//! `tanh(d / delta)` is the smoothed indicator of the shape.
//!
//! Boundaries are closed everywhere: a point exactly on an obstacle boundary is a
//! collision, a point exactly on the goal circle is in the goal, and a point exactly on
//! the map border is inside the map. Closed sets make the discrete reward agree with the
//! smoothed one at the level `tanh(0)`, where the smoothed term already pays half.

use heapless::Vec as HVec;

use crate::shapes::{check_point, is_finite_point};

pub use crate::scene_error::{SceneError, ScenePart, MAX_MAP_EXTENT};
pub use crate::shapes::{q_norm, Disk, Obstacle, Point, QRect, MAX_PIECES};

/// Maximum number of obstacles a serialized [`SceneSpec`] can hold.
pub const MAX_OBSTACLES: usize = 8;

/// Axis-aligned map box `[lo, hi]` (the paper's `[p_lo, p_hi]`); closed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bounds {
    /// Lower corner.
    pub lo: Point,
    /// Upper corner.
    pub hi: Point,
}

impl Default for Bounds {
    /// The paper's map `[-10, 10]^2`.
    fn default() -> Self {
        Self {
            lo: Point::new(-10.0, -10.0),
            hi: Point::new(10.0, 10.0),
        }
    }
}

impl Bounds {
    /// Whether `p` lies in the closed box; false for NaN coordinates.
    pub fn contains(&self, p: &Point) -> bool {
        p.x >= self.lo.x && p.x <= self.hi.x && p.y >= self.lo.y && p.y <= self.hi.y
    }

    /// Checks finiteness, `lo < hi` on both axes and sides of at most [`MAX_MAP_EXTENT`].
    pub fn validate(&self) -> Result<(), SceneError> {
        check_point(&self.lo, ScenePart::Bounds, "lo")?;
        check_point(&self.hi, ScenePart::Bounds, "hi")?;
        if !(self.lo.x < self.hi.x && self.lo.y < self.hi.y) {
            return Err(SceneError::InvalidBounds);
        }
        let extent = (self.hi.x - self.lo.x).max(self.hi.y - self.lo.y);
        if !extent.is_finite() || extent > MAX_MAP_EXTENT {
            return Err(SceneError::MapTooLarge { extent });
        }
        Ok(())
    }

    /// Inclusive bounds `(lo, hi)` of state coordinate `index` that a policy accepts: the
    /// map's side on that coordinate's axis (x for even indices, y for odd ones) widened by
    /// half its length on both ends. Room for a robot that stepped off the map; the model
    /// validation bounds the normalised inputs over exactly this box.
    pub fn accepted_range(&self, index: usize) -> (f32, f32) {
        let (a, b) = if index.is_multiple_of(2) {
            (self.lo.x, self.hi.x)
        } else {
            (self.lo.y, self.hi.y)
        };
        let margin = (b - a) * 0.5;
        (a - margin, b + margin)
    }

    /// Whether the closed boxes `[lo, hi]` and this one share a point.
    pub fn intersects(&self, lo: &Point, hi: &Point) -> bool {
        lo.x <= self.hi.x && hi.x >= self.lo.x && lo.y <= self.hi.y && hi.y >= self.lo.y
    }
}

/// Result of classifying a position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Region {
    /// Inside the goal disk (and not colliding).
    Goal,
    /// Outside the map, inside an obstacle, or not a finite position.
    Collision,
    /// Anywhere else; the only non-terminal region.
    Free,
}

/// A scene with exactly `M` obstacles (the paper's numerical example has `M = 2`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene<const M: usize = 2> {
    /// Map bounds.
    pub bounds: Bounds,
    /// Goal disk.
    pub goal: Disk,
    /// Obstacles, in the order their centres appear in the MDP state.
    pub obstacles: [Obstacle; M],
}

/// Serializable, obstacle-count-erased form of a [`Scene`]; what model files store.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneSpec {
    /// Map bounds.
    pub bounds: Bounds,
    /// Goal disk.
    pub goal: Disk,
    /// Obstacles in state order.
    pub obstacles: HVec<Obstacle, MAX_OBSTACLES>,
}

fn validate_parts(
    bounds: &Bounds,
    goal: &Disk,
    obstacles: &[Obstacle],
    min_separation: f32,
) -> Result<(), SceneError> {
    bounds.validate()?;
    goal.validate(ScenePart::Goal)?;
    if !bounds.contains(&goal.center) {
        return Err(SceneError::GoalOutOfBounds);
    }
    for (i, o) in obstacles.iter().enumerate() {
        o.validate(i)?;
        let (lo, hi) = o.bounding_box();
        if !bounds.intersects(&lo, &hi) {
            return Err(SceneError::ObstacleOutsideMap { obstacle: i });
        }
    }
    for (i, a) in obstacles.iter().enumerate() {
        for (j, b) in obstacles.iter().enumerate().skip(i + 1) {
            if a.overlaps(b) {
                return Err(SceneError::ObstaclesOverlap {
                    first: i,
                    second: j,
                });
            }
        }
    }
    if !(min_separation.is_finite() && min_separation >= 0.0) {
        return Err(SceneError::InvalidMinSeparation {
            value: min_separation,
        });
    }
    for (i, o) in obstacles.iter().enumerate() {
        let distance = o.distance_to_disk(goal);
        if distance.is_nan() || distance < min_separation {
            return Err(SceneError::SeparationViolated {
                obstacle: i,
                distance,
                required: min_separation,
            });
        }
    }
    Ok(())
}

impl<const M: usize> Scene<M> {
    /// Checks every number, shape parameter and Assumption 1 with `L_min = min_separation`.
    ///
    /// Separation is measured from the goal disk to each obstacle: exactly for circles,
    /// and for q-rectangle pieces to the enclosing axis-aligned square, a conservative
    /// lower bound because the q-ball lies inside that square.
    pub fn validate(&self, min_separation: f32) -> Result<(), SceneError> {
        validate_parts(&self.bounds, &self.goal, &self.obstacles, min_separation)
    }

    /// Region of `p`. Precedence: non-finite or outside the bounds, then inside any
    /// obstacle (both `Collision`), then inside the goal (`Goal`), else `Free`.
    ///
    /// Collision wins over goal so an invalid scene with overlapping goal and obstacle
    /// can never reward a crash.
    pub fn classify(&self, p: &Point) -> Region {
        if !is_finite_point(p) || !self.bounds.contains(p) {
            return Region::Collision;
        }
        if self.obstacles.iter().any(|o| o.contains(p)) {
            return Region::Collision;
        }
        if self.goal.contains(p) {
            return Region::Goal;
        }
        Region::Free
    }

    /// Whether `p` is a terminal position (goal or collision).
    pub fn is_terminal(&self, p: &Point) -> bool {
        self.classify(p) != Region::Free
    }

    /// The serializable form of this scene.
    pub fn to_spec(&self) -> SceneSpec {
        const {
            assert!(
                M <= MAX_OBSTACLES,
                "Scene has more obstacles than a SceneSpec holds"
            )
        };
        let mut obstacles = HVec::new();
        for o in &self.obstacles {
            // Cannot fail: the const assertion above bounds M by the capacity.
            if obstacles.push(o.clone()).is_err() {
                break;
            }
        }
        SceneSpec {
            bounds: self.bounds,
            goal: self.goal,
            obstacles,
        }
    }
}

impl Scene<2> {
    /// The paper's numerical example: map `[-10,10]^2`, radius-2 circles at `(±3.5, 0)`
    /// and a radius-2 goal at `(6, 5)`.
    ///
    /// The goal is valid: it is 1.59 from the nearer obstacle (centre distance 5.59 > 4,
    /// the authors' sampling rule) and its disk stays inside the map.
    pub fn paper_default() -> Self {
        Self {
            bounds: Bounds::default(),
            goal: Disk {
                center: Point::new(6.0, 5.0),
                radius: 2.0,
            },
            obstacles: [
                Obstacle::Circle(Disk {
                    center: Point::new(-3.5, 0.0),
                    radius: 2.0,
                }),
                Obstacle::Circle(Disk {
                    center: Point::new(3.5, 0.0),
                    radius: 2.0,
                }),
            ],
        }
    }
}

impl SceneSpec {
    /// Same checks as [`Scene::validate`], without knowing the obstacle count statically.
    pub fn validate(&self, min_separation: f32) -> Result<(), SceneError> {
        validate_parts(&self.bounds, &self.goal, &self.obstacles, min_separation)
    }
}

impl<const M: usize> TryFrom<&SceneSpec> for Scene<M> {
    type Error = SceneError;

    /// Fails with [`SceneError::ObstacleCountMismatch`] if the spec has `!= M` obstacles.
    fn try_from(spec: &SceneSpec) -> Result<Self, Self::Error> {
        let found = spec.obstacles.len();
        let arr: &[Obstacle; M] = spec
            .obstacles
            .as_slice()
            .try_into()
            .map_err(|_| SceneError::ObstacleCountMismatch { expected: M, found })?;
        Ok(Self {
            bounds: spec.bounds,
            goal: spec.goal,
            obstacles: arr.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x: f32, y: f32, h: f32, q: u8) -> QRect {
        let center = Point::new(x, y);
        QRect {
            center,
            half_extent: h,
            q,
        }
    }

    /// Validation result of the paper scene after applying `edit`.
    fn edited(edit: impl FnOnce(&mut Scene<2>)) -> Result<(), SceneError> {
        let mut s = Scene::paper_default();
        edit(&mut s);
        s.validate(0.0)
    }

    #[test]
    fn huge_maps_obstacles_off_the_map_and_overlapping_obstacles_are_refused() {
        let mut s = Scene::paper_default();
        s.bounds.lo = Point::new(-3e38, -3e38);
        s.bounds.hi = Point::new(3e38, 3e38);
        assert!(matches!(
            s.validate(0.0),
            Err(SceneError::MapTooLarge { .. })
        ));
        let mut s = Scene::paper_default();
        s.obstacles[1] = Obstacle::Circle(Disk {
            center: Point::new(30.0, 0.0),
            radius: 2.0,
        });
        assert_eq!(
            s.validate(0.0),
            Err(SceneError::ObstacleOutsideMap { obstacle: 1 })
        );
        // Partly outside is allowed (the authors' scenes touch the border).
        s.obstacles[1] = Obstacle::Circle(Disk {
            center: Point::new(11.0, 0.0),
            radius: 2.0,
        });
        assert_eq!(s.validate(0.0), Ok(()));
        let mut s = Scene::paper_default();
        s.obstacles[1] = s.obstacles[0].clone();
        assert_eq!(
            s.validate(0.0),
            Err(SceneError::ObstaclesOverlap {
                first: 0,
                second: 1
            })
        );
        s.obstacles[1] = Obstacle::Circle(Disk {
            center: Point::new(-1.0, 0.0),
            radius: 2.0,
        });
        assert_eq!(
            s.validate(0.0),
            Err(SceneError::ObstaclesOverlap {
                first: 0,
                second: 1
            })
        );
    }

    #[test]
    fn paper_default_is_valid_and_classifies() {
        let s = Scene::paper_default();
        assert_eq!(s.validate(1.0), Ok(()));
        for (x, y, want) in [
            (6.0, 5.0, Region::Goal),
            (6.0, 7.0, Region::Goal),
            (3.5, 0.0, Region::Collision),
            (5.5, 0.0, Region::Collision),
            (10.001, 0.0, Region::Collision),
            (f32::NAN, 0.0, Region::Collision),
            (f32::INFINITY, 0.0, Region::Collision),
            (0.0, 0.0, Region::Free),
            (10.0, 10.0, Region::Free),
        ] {
            assert_eq!(s.classify(&Point::new(x, y)), want, "({x}, {y})");
        }
        assert!(s.is_terminal(&Point::new(8.0, 5.0)));
        assert!(!s.is_terminal(&Point::new(-8.0, 5.0)));
    }

    #[test]
    fn validation_names_the_bad_field() {
        let bad_disk = Obstacle::Circle(Disk {
            center: Point::new(3.5, 0.0),
            radius: -1.0,
        });
        let part = ScenePart::Obstacle(1);
        assert_eq!(
            edited(|s| s.obstacles[1] = bad_disk),
            Err(SceneError::InvalidRadius { part, value: -1.0 })
        );
        let (part, field) = (ScenePart::Goal, "center");
        assert_eq!(
            edited(|s| s.goal.center.x = f32::NAN),
            Err(SceneError::NonFinite { part, field })
        );
        assert_eq!(
            edited(|s| s.goal.center.x = 11.0),
            Err(SceneError::GoalOutOfBounds)
        );
        assert_eq!(
            edited(|s| s.bounds.lo.x = 10.0),
            Err(SceneError::InvalidBounds)
        );
        let s = Scene::paper_default();
        let Err(SceneError::SeparationViolated {
            obstacle: 1,
            distance,
            required,
        }) = s.validate(2.0)
        else {
            panic!("separation not checked");
        };
        assert!((distance - (libm::sqrtf(31.25) - 4.0)).abs() < 1e-5 && required == 2.0);
        let nan = s.validate(f32::NAN);
        assert!(matches!(nan, Err(SceneError::InvalidMinSeparation { .. })));
    }

    #[test]
    fn stitched_validation_and_union() {
        let mut pieces = HVec::new();
        assert!(pieces.push(rect(-4.0, 0.0, 1.0, 8)).is_ok());
        assert!(pieces.push(rect(-3.0, 0.0, 1.0, 8)).is_ok());
        let obs = Obstacle::Stitched(pieces.clone());
        assert_eq!(obs.center(), Point::new(-3.5, 0.0));
        assert!(obs.contains(&Point::new(-4.9, 0.0)) && obs.contains(&Point::new(-2.1, 0.0)));
        assert!(!obs.contains(&Point::new(-1.9, 0.0)));
        assert!((obs.signed_distance(&Point::new(-3.0, 0.0)) - 1.0).abs() < 1e-6);
        let goal = Disk {
            center: Point::new(5.0, 5.0),
            radius: 1.0,
        };
        let mut s = Scene {
            bounds: Bounds::default(),
            goal,
            obstacles: [obs],
        };
        assert_eq!(s.validate(1.0), Ok(()));
        if let Some(r) = pieces.get_mut(1) {
            r.q = 3;
        }
        s.obstacles[0] = Obstacle::Stitched(pieces);
        let part = ScenePart::Piece {
            obstacle: 0,
            piece: 1,
        };
        assert_eq!(
            s.validate(0.0),
            Err(SceneError::InvalidExponent { part, q: 3 })
        );
        s.obstacles[0] = Obstacle::Stitched(HVec::new());
        assert_eq!(
            s.validate(0.0),
            Err(SceneError::EmptyObstacle { obstacle: 0 })
        );
        assert_eq!(
            s.obstacles[0].signed_distance(&Point::zeros()),
            f32::NEG_INFINITY
        );
        assert_eq!(s.obstacles[0].center(), Point::zeros());
        assert!(matches!(
            QRect::new(Point::zeros(), 1.0, 0),
            Err(SceneError::InvalidExponent { q: 0, .. })
        ));
        assert!(matches!(
            QRect::new(Point::zeros(), 0.0, 2),
            Err(SceneError::InvalidRadius { value: 0.0, .. })
        ));
        assert!(QRect::new(Point::zeros(), 1.0, 254).is_ok());
    }

    #[test]
    fn q_norm_is_robust_and_between_inf_and_2_norms() {
        assert_eq!(q_norm(0.0, 0.0, 8), 0.0);
        assert_eq!(q_norm(3.0, 4.0, 2), 5.0);
        assert!((1e30..=1.01e30).contains(&q_norm(1e30, 1e30, 200)));
        assert!((q_norm(1e-30, 0.0, 8) - 1e-30).abs() <= 1e-36);
        assert_eq!(q_norm(f32::INFINITY, 1.0, 8), f32::INFINITY);
        assert!(q_norm(f32::NAN, 1.0, 8).is_nan());
        for (x, y) in [(0.3_f32, -0.7_f32), (5.0, 5.0), (-2.0, 0.1)] {
            for q in [2_u8, 4, 10, 64] {
                let n = q_norm(x, y, q);
                assert!(n >= x.abs().max(y.abs()) * (1.0 - 1e-6));
                assert!(n <= libm::hypotf(x, y) * (1.0 + 1e-6));
            }
        }
        assert!((q_norm(1.0, 1.0, 4) - libm::powf(2.0, 0.25)).abs() < 1e-6);
    }

    #[test]
    fn spec_roundtrip_and_count_mismatch() {
        let s = Scene::paper_default();
        let spec = s.to_spec();
        assert_eq!(spec.validate(1.0), Ok(()));
        assert_eq!(Scene::<2>::try_from(&spec).as_ref(), Ok(&s));
        let mismatch = SceneError::ObstacleCountMismatch {
            expected: 3,
            found: 2,
        };
        assert_eq!(Scene::<3>::try_from(&spec), Err(mismatch));
        let mut buf = [0u8; 256];
        let decoded = postcard::to_slice(&spec, &mut buf)
            .and_then(|bytes| postcard::from_bytes::<SceneSpec>(bytes));
        assert_eq!(decoded, Ok(spec));
    }
}
