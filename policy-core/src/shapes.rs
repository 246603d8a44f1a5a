//! Obstacle and goal shapes: points, disks and the paper's stitched q-norm rectangles, with
//! the checks that make them valid.

use heapless::Vec as HVec;

use crate::scene_error::{SceneError, ScenePart};

/// The robot position / point type used throughout the crate.
pub type Point = nalgebra::Vector2<f32>;

/// Maximum number of q-rectangle pieces in one stitched obstacle.
pub const MAX_PIECES: usize = 4;

/// Whether both coordinates are finite.
pub(crate) fn is_finite_point(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

/// `NonFinite` at `part.field` unless `p` is finite.
pub(crate) fn check_point(
    p: &Point,
    part: ScenePart,
    field: &'static str,
) -> Result<(), SceneError> {
    if is_finite_point(p) {
        Ok(())
    } else {
        Err(SceneError::NonFinite { part, field })
    }
}

/// `NonFinite` or `InvalidRadius` at `part.field` unless `r` is finite and positive.
pub(crate) fn check_radius(r: f32, part: ScenePart, field: &'static str) -> Result<(), SceneError> {
    if !r.is_finite() {
        Err(SceneError::NonFinite { part, field })
    } else if r <= 0.0 {
        Err(SceneError::InvalidRadius { part, value: r })
    } else {
        Ok(())
    }
}

/// A closed disk; used for the goal region and circular obstacles.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Disk {
    /// Centre.
    pub center: Point,
    /// Radius (> 0 once validated).
    pub radius: f32,
}

impl Disk {
    /// `R - ||p - c||`, positive inside; `hypot` keeps far-away points from overflowing.
    pub fn signed_distance(&self, p: &Point) -> f32 {
        self.radius - libm::hypotf(p.x - self.center.x, p.y - self.center.y)
    }

    /// Whether `p` lies in the closed disk.
    pub fn contains(&self, p: &Point) -> bool {
        self.signed_distance(p) >= 0.0
    }

    pub(crate) fn validate(&self, part: ScenePart) -> Result<(), SceneError> {
        check_point(&self.center, part, "center")?;
        check_radius(self.radius, part, "radius")
    }
}

/// One piece of the paper's stitched polytope: a rounded square `||p - c||_q <= h`.
///
/// `d_q(p) = h - (|dx|^q + |dy|^q)^(1/q)`. Only one exponent shared by both axes is
/// supported: the paper allows per-axis exponents `(|dx|^q1 + |dy|^q2)^(1/max q)`, but that
/// expression is not a norm, is not 1-Lipschitz (its gradient is unbounded near the
/// centre when `q1 != q2`) and therefore breaks the paper's Lipschitz constant
/// `|A| / (2 delta)`. For equal `q >= 2` the q-norm never exceeds the 2-norm and is
/// 1-Lipschitz in the Euclidean metric, so `d_q` is too and the constant holds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QRect {
    /// Centre of the piece.
    pub center: Point,
    /// Half side length of the square the piece approximates.
    pub half_extent: f32,
    /// Even exponent `q >= 2`; larger values give sharper corners.
    pub q: u8,
}

/// `base^exp` by squaring; `core` has no `powi` and the base here is always in `[0, 1]`.
fn powi_unit(base: f32, exp: u8) -> f32 {
    let mut result = 1.0_f32;
    let mut b = base;
    let mut e = exp;
    while e > 0 {
        if e & 1 == 1 {
            result *= b;
        }
        b *= b;
        e >>= 1;
    }
    result
}

/// `(|dx|^q + |dy|^q)^(1/q)`, scaled by the larger magnitude so powering cannot overflow.
pub fn q_norm(dx: f32, dy: f32, q: u8) -> f32 {
    let ax = libm::fabsf(dx);
    let ay = libm::fabsf(dy);
    if ax.is_nan() || ay.is_nan() {
        return f32::NAN;
    }
    if q == 2 {
        return libm::hypotf(ax, ay);
    }
    let m = ax.max(ay);
    if m == 0.0 {
        return 0.0;
    }
    if m.is_infinite() || q == 0 {
        return m;
    }
    let s = powi_unit(ax / m, q) + powi_unit(ay / m, q);
    m * libm::powf(s, 1.0 / f32::from(q))
}

impl QRect {
    /// Builds a validated piece.
    pub fn new(center: Point, half_extent: f32, q: u8) -> Result<Self, SceneError> {
        let r = Self {
            center,
            half_extent,
            q,
        };
        r.validate(ScenePart::Piece {
            obstacle: 0,
            piece: 0,
        })?;
        Ok(r)
    }

    /// `h - ||p - c||_q`, positive inside.
    pub fn signed_distance(&self, p: &Point) -> f32 {
        self.half_extent - q_norm(p.x - self.center.x, p.y - self.center.y, self.q)
    }

    /// Euclidean distance from `p` to the axis-aligned square of half-width `h`.
    ///
    /// The q-ball lies inside that square, so this never exceeds the distance to the piece.
    pub fn square_distance(&self, p: &Point) -> f32 {
        let dx = (libm::fabsf(p.x - self.center.x) - self.half_extent).max(0.0);
        let dy = (libm::fabsf(p.y - self.center.y) - self.half_extent).max(0.0);
        libm::hypotf(dx, dy)
    }

    fn validate(&self, part: ScenePart) -> Result<(), SceneError> {
        check_point(&self.center, part, "center")?;
        check_radius(self.half_extent, part, "half_extent")?;
        if self.q < 2 || self.q & 1 != 0 {
            return Err(SceneError::InvalidExponent { part, q: self.q });
        }
        Ok(())
    }
}

/// A static obstacle: a disk, or a union of q-rectangle pieces (the paper's stitching).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Obstacle {
    /// Circular obstacle.
    Circle(Disk),
    /// Union of up to [`MAX_PIECES`] q-rectangles.
    Stitched(HVec<QRect, MAX_PIECES>),
}

impl Obstacle {
    /// Positive inside: `R - ||p - c||` for a circle, `max_j d_q,j` (the union) if stitched.
    ///
    /// NaN coordinates give NaN; an empty stitched obstacle (rejected by validation) is
    /// nowhere, so it returns `-inf`.
    pub fn signed_distance(&self, p: &Point) -> f32 {
        if p.x.is_nan() || p.y.is_nan() {
            return f32::NAN;
        }
        match self {
            Self::Circle(d) => d.signed_distance(p),
            Self::Stitched(pieces) => pieces
                .iter()
                .map(|r| r.signed_distance(p))
                .fold(f32::NEG_INFINITY, f32::max),
        }
    }

    /// Whether `p` is in the closed obstacle (`signed_distance >= 0`); false for NaN.
    pub fn contains(&self, p: &Point) -> bool {
        self.signed_distance(p) >= 0.0
    }

    /// The position fed into the MDP state: the circle centre, or the mean piece centre.
    ///
    /// An empty stitched obstacle (rejected by validation) reports the origin.
    pub fn center(&self) -> Point {
        match self {
            Self::Circle(d) => d.center,
            Self::Stitched(pieces) => {
                if pieces.is_empty() {
                    return Point::zeros();
                }
                let sum = pieces.iter().fold(Point::zeros(), |acc, r| acc + r.center);
                sum / pieces.len() as f32
            }
        }
    }

    /// The same obstacle moved so that its [`Obstacle::center`] is `center` (every piece of a
    /// stitched one moves by the same offset).
    pub fn moved_to(&self, center: Point) -> Self {
        let delta = center - self.center();
        match self {
            Self::Circle(d) => Self::Circle(Disk {
                center,
                radius: d.radius,
            }),
            Self::Stitched(pieces) => {
                let mut moved = pieces.clone();
                for r in moved.iter_mut() {
                    r.center += delta;
                }
                Self::Stitched(moved)
            }
        }
    }

    /// The smallest axis-aligned box `(lo, hi)` holding the obstacle (each piece's square).
    pub fn bounding_box(&self) -> (Point, Point) {
        match self {
            Self::Circle(d) => {
                let r = Point::new(d.radius, d.radius);
                (d.center - r, d.center + r)
            }
            Self::Stitched(pieces) => pieces.iter().fold(
                (
                    Point::new(f32::INFINITY, f32::INFINITY),
                    Point::new(f32::NEG_INFINITY, f32::NEG_INFINITY),
                ),
                |(lo, hi), r| {
                    let h = Point::new(r.half_extent, r.half_extent);
                    let (a, b) = (r.center - h, r.center + h);
                    (
                        Point::new(lo.x.min(a.x), lo.y.min(a.y)),
                        Point::new(hi.x.max(b.x), hi.y.max(b.y)),
                    )
                },
            ),
        }
    }

    /// Whether two obstacles share a point: exact for two circles; otherwise only identical
    /// obstacles count (stitched shapes may legitimately touch).
    pub fn overlaps(&self, other: &Obstacle) -> bool {
        match (self, other) {
            (Self::Circle(a), Self::Circle(b)) => {
                libm::hypotf(a.center.x - b.center.x, a.center.y - b.center.y)
                    <= a.radius + b.radius
            }
            _ => self == other,
        }
    }

    /// Conservative Euclidean distance from the goal disk to this obstacle.
    ///
    /// Exact for circles; for stitched obstacles it uses each piece's bounding square, so
    /// it may underestimate (never overestimate) the true separation.
    pub fn distance_to_disk(&self, disk: &Disk) -> f32 {
        match self {
            Self::Circle(o) => {
                libm::hypotf(disk.center.x - o.center.x, disk.center.y - o.center.y)
                    - disk.radius
                    - o.radius
            }
            Self::Stitched(pieces) => pieces
                .iter()
                .map(|r| r.square_distance(&disk.center) - disk.radius)
                .fold(f32::INFINITY, f32::min),
        }
    }

    pub(crate) fn validate(&self, index: usize) -> Result<(), SceneError> {
        match self {
            Self::Circle(d) => d.validate(ScenePart::Obstacle(index)),
            Self::Stitched(pieces) => {
                if pieces.is_empty() {
                    return Err(SceneError::EmptyObstacle { obstacle: index });
                }
                pieces.iter().enumerate().try_for_each(|(j, r)| {
                    r.validate(ScenePart::Piece {
                        obstacle: index,
                        piece: j,
                    })
                })
            }
        }
    }
}
