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

/// What [`q_norm`] can fall short of the larger magnitude by, as a factor, with margin.
///
/// `q_norm` returns `m * powf(s, 1/q)` with `m = max(|dx|, |dy|)` and `s >= 1` (one of its
/// two terms is exactly `m/m = 1`), or `hypotf`, or `m` itself. The exact power is `>= 1` and
/// `powf` is accurate to about one ulp, so its result is `>= 1 - 2^-23`; `hypotf` is
/// `>= m` (it rounds the exact `sqrt(x^2 + y^2) >= m` monotonically). This floor leaves
/// sixteen ulps of room below 1, and because rounding is monotone,
/// `fl(m * Q_NORM_FLOOR) <= fl(m * powf(s, 1/q))`: [`q_norm_floor`] never exceeds `q_norm`.
const Q_NORM_FLOOR: f32 = 1.0 - 1.0 / (1u32 << 20) as f32;

/// A value never above [`q_norm`]`(dx, dy, q)` as computed, for every `q`, at the cost of
/// two `fabs` and a multiply: the larger magnitude times [`Q_NORM_FLOOR`].
///
/// It lets callers skip pieces whose exact distance cannot matter without changing any
/// result bit (see [`Obstacle::signed_distance`]). NaN in gives NaN, as `q_norm` does, so a
/// piece whose distance is NaN never looks skippable.
pub(crate) fn q_norm_floor(dx: f32, dy: f32) -> f32 {
    if dx.is_nan() || dy.is_nan() {
        return f32::NAN;
    }
    libm::fabsf(dx).max(libm::fabsf(dy)) * Q_NORM_FLOOR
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

/// Every piece's [`QRect::signed_distance`] at `p` that can be the largest, bit for bit;
/// `-inf` in place of a piece provably below the largest, and in the unused slots.
///
/// The piece with the largest ceiling ([`QRect::signed_distance_ceiling`]) is evaluated
/// first; any other piece whose ceiling is below that exact value is strictly below the
/// maximum, so it cannot be the maximum or tie with it, and its `powf` is skipped. A piece
/// whose distance is NaN has a NaN or `+inf` ceiling and is never skipped. If any distance is
/// NaN (only in an unvalidated scene), every piece is evaluated, so that a caller ordering
/// with NaN sees exactly the values it would have computed itself.
pub(crate) fn piece_distances(pieces: &HVec<QRect, MAX_PIECES>, p: &Point) -> [f32; MAX_PIECES] {
    piece_distances_with(pieces, p, |r| r.signed_distance(p))
}

/// [`piece_distances`] with the exact piece distance supplied by `exact`, so that tests can
/// count the evaluations it saves.
fn piece_distances_with(
    pieces: &HVec<QRect, MAX_PIECES>,
    p: &Point,
    mut exact: impl FnMut(&QRect) -> f32,
) -> [f32; MAX_PIECES] {
    let mut ceilings = [f32::NEG_INFINITY; MAX_PIECES];
    let mut first: Option<(usize, f32)> = None;
    for (j, (slot, r)) in ceilings.iter_mut().zip(pieces).enumerate() {
        *slot = r.signed_distance_ceiling(p);
        if first.is_none_or(|(_, c)| *slot > c) {
            first = Some((j, *slot));
        }
    }
    let mut values = [f32::NEG_INFINITY; MAX_PIECES];
    let Some((first, _)) = first else {
        return values;
    };
    let mut evaluated = [false; MAX_PIECES];
    let best = pieces.get(first).map_or(f32::NEG_INFINITY, &mut exact);
    let slots = values.iter_mut().zip(evaluated.iter_mut()).zip(ceilings);
    for (j, (((value, done), ceiling), r)) in slots.zip(pieces).enumerate() {
        if j == first {
            (*value, *done) = (best, true);
        } else if ceiling < best {
            // Provably below `best`: left at -inf.
        } else {
            (*value, *done) = (exact(r), true);
        }
    }
    if values.iter().any(|v| v.is_nan()) {
        for ((value, done), r) in values.iter_mut().zip(evaluated).zip(pieces) {
            if !done {
                *value = exact(r);
            }
        }
    }
    values
}

/// `max_j d_q,j(p)`: bit for bit the fold of every piece's [`QRect::signed_distance`] with
/// `f32::max`, but powering only the pieces that can be the maximum ([`piece_distances`]).
///
/// A skipped piece is strictly below the maximum, and folding `-inf` in its place changes
/// nothing; `f32::max` ignores NaN either way, and a validated piece never gives `-0.0`
/// (`h > 0`, and `h - h = +0.0`), so no tie between zeros can pick a different sign.
fn union_distance(pieces: &HVec<QRect, MAX_PIECES>, p: &Point) -> f32 {
    piece_distances(pieces, p)
        .into_iter()
        .take(pieces.len())
        .fold(f32::NEG_INFINITY, f32::max)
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

    /// A value never below [`QRect::signed_distance`] as computed (see [`q_norm_floor`]),
    /// without a `powf`: `h - ||p - c||_inf` less a few ulps.
    pub(crate) fn signed_distance_ceiling(&self, p: &Point) -> f32 {
        self.half_extent - q_norm_floor(p.x - self.center.x, p.y - self.center.y)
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
            Self::Stitched(pieces) => union_distance(pieces, p),
        }
    }

    /// Whether `p` is in the closed obstacle (`signed_distance >= 0`); false for NaN.
    ///
    /// A stitched obstacle contains `p` when one of its pieces does, and a piece whose
    /// `signed_distance_ceiling` is negative cannot, so its `powf` is skipped.
    pub fn contains(&self, p: &Point) -> bool {
        match self {
            // `max_j d_j >= 0` exactly when some non-NaN `d_j >= 0`, as `f32::max` skips NaN.
            Self::Stitched(pieces) => pieces
                .iter()
                .any(|r| r.signed_distance_ceiling(p) >= 0.0 && r.signed_distance(p) >= 0.0),
            Self::Circle(_) => self.signed_distance(p) >= 0.0,
        }
    }

    /// For a stitched obstacle, a value never below its [`Obstacle::signed_distance`] at `p`,
    /// computed without any `powf`; `None` for a circle, whose exact distance is as cheap.
    pub fn signed_distance_ceiling(&self, p: &Point) -> Option<f32> {
        match self {
            Self::Circle(_) => None,
            Self::Stitched(pieces) => Some(
                pieces
                    .iter()
                    .map(|r| r.signed_distance_ceiling(p))
                    .fold(f32::NEG_INFINITY, f32::max),
            ),
        }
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

#[cfg(test)]
#[path = "shapes_tests.rs"]
mod tests;
