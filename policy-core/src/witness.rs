//! Collision witnesses: points just inside an obstacle, or just outside the map, near a position.
//!
//! The Wasserstein dual of the robust Bellman target minimises `h(z) + lambda * ||z - s||`
//! over positions `z`. The cheapest way for an adversary to hurt the robot is to move a sample
//! `s` the short way into a collision, so these are the candidate points that matter most. They
//! need not be exactly the nearest collision points: any collision point is a valid candidate
//! (the dual over a finite set can only overestimate the inner minimum), so a witness is good
//! when it is close, and it is always checked to really collide.

use crate::scene::{Bounds, Point, Region, Scene};
use crate::shapes::{piece_distances, Disk, Obstacle, QRect};

/// Newton steps towards a stitched piece's surface; q-norm level sets are smooth and convex.
const NEWTON_STEPS: usize = 8;

/// A point at least `depth` inside `disk`, on the ray from its centre through `p`.
///
/// At the centre any direction is as near, so +x is used.
fn disk_witness(disk: &Disk, p: &Point, depth: f32) -> Point {
    let d = p - disk.center;
    let norm = libm::hypotf(d.x, d.y);
    let dir = if norm > 0.0 {
        d / norm
    } else {
        Point::new(1.0, 0.0)
    };
    disk.center + dir * (disk.radius - depth).max(0.0)
}

/// The gradient of `||v||_q` at `v`, given `norm = ||v||_q > 0`.
///
/// Written in terms of `v / norm`, whose entries are at most 1 in magnitude, so large
/// exponents cannot overflow.
fn q_norm_gradient(v: &Point, norm: f32, q: u8) -> Point {
    let e = f32::from(q) - 1.0;
    let g = |c: f32| libm::powf(libm::fabsf(c / norm), e).copysign(c);
    Point::new(g(v.x), g(v.y))
}

/// The first Newton step's data at the start point `p`, shared by every depth.
#[derive(Clone, Copy)]
struct PieceStart<'a> {
    piece: &'a QRect,
    /// `piece.signed_distance(p)`.
    sd: f32,
    /// The gradient of the q-norm at `p` and its Euclidean length.
    g: Point,
    g_norm: f32,
}

impl<'a> PieceStart<'a> {
    fn new(piece: &'a QRect, p: &Point, sd: f32) -> Self {
        let (g, g_norm) = piece_gradient(piece, p, piece.half_extent - sd);
        Self {
            piece,
            sd,
            g,
            g_norm,
        }
    }
}

/// The q-norm's gradient at `z` relative to `piece`'s centre, and its Euclidean length.
fn piece_gradient(piece: &QRect, z: &Point, norm: f32) -> (Point, f32) {
    let g = q_norm_gradient(&(z - piece.center), norm, piece.q);
    (g, libm::hypotf(g.x, g.y))
}

/// A point at least `depth` inside the start's piece near `p`: Newton steps along the
/// level-set normal, then bisection on the segment to the centre if they fall short.
fn piece_witness(start: &PieceStart<'_>, p: &Point, depth: f32) -> Point {
    let piece = start.piece;
    let depth = depth.min(piece.half_extent);
    let mut z = *p;
    for step_index in 0..NEWTON_STEPS {
        let first = step_index == 0;
        let sd = if first {
            start.sd
        } else {
            piece.signed_distance(&z)
        };
        if sd >= depth {
            return z;
        }
        let norm = piece.half_extent - sd;
        let (g, g_norm) = if first {
            (start.g, start.g_norm)
        } else {
            piece_gradient(piece, &z, norm)
        };
        if !(g_norm > 0.0 && norm > 0.0) {
            break;
        }
        // The norm falls at rate |g| along -g/|g|; the small overshoot makes rounding land
        // inside rather than on the level set.
        let step = (depth - sd) / g_norm * 1.0001 + 1e-6;
        z -= g / g_norm * step;
    }
    bisect_to_depth(piece, p, depth)
}

/// A point at least `depth` inside `piece` on the segment from `p` to its centre, by
/// bisection: the centre is `half_extent >= depth` inside, so the segment crosses the level
/// set.
fn bisect_to_depth(piece: &QRect, p: &Point, depth: f32) -> Point {
    let (mut inside, mut outside) = (piece.center, *p);
    for _ in 0..24 {
        let mid = (inside + outside) * 0.5;
        if piece.signed_distance(&mid) >= depth {
            inside = mid;
        } else {
            outside = mid;
        }
    }
    inside
}

/// What an obstacle's witnesses of one position start from, found once for all depths.
enum WitnessStart<'a> {
    Circle(&'a Disk),
    /// The piece whose surface is nearest, with its first Newton step.
    Piece(PieceStart<'a>),
    /// An empty stitched obstacle: nowhere to go.
    Empty,
}

impl<'a> WitnessStart<'a> {
    fn new(obstacle: &'a Obstacle, p: &Point) -> Self {
        match obstacle {
            Obstacle::Circle(disk) => Self::Circle(disk),
            Obstacle::Stitched(pieces) => {
                // The last piece of largest signed distance; pieces provably below the
                // largest read -inf, which cannot change which one that is.
                let distances = piece_distances(pieces, p);
                let nearest = pieces.iter().zip(distances).max_by(|(_, a), (_, b)| {
                    a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal)
                });
                match nearest {
                    Some((piece, sd)) => Self::Piece(PieceStart::new(piece, p, sd)),
                    None => Self::Empty,
                }
            }
        }
    }

    fn witness(&self, p: &Point, depth: f32) -> Point {
        let depth = if depth.is_finite() {
            depth.max(0.0)
        } else {
            0.0
        };
        match self {
            Self::Circle(disk) => disk_witness(disk, p, depth),
            Self::Piece(start) => piece_witness(start, p, depth),
            Self::Empty => *p,
        }
    }
}

/// A point `depth` inside `obstacle` near `p` (or `p` itself if already that deep); a depth
/// beyond the shape's radius or half-extent clamps to its centre, which is less deep.
///
/// For a circle it is the nearest such point; for a stitched obstacle it is near the piece
/// whose surface is closest.
pub fn obstacle_witness(obstacle: &Obstacle, p: &Point, depth: f32) -> Point {
    WitnessStart::new(obstacle, p).witness(p, depth)
}

/// Points `depth` outside the nearer vertical and the nearer horizontal border of `bounds`,
/// straight across from `p` (the nearest outside points when `p` is inside the map).
pub fn border_witnesses(bounds: &Bounds, p: &Point, depth: f32) -> [Point; 2] {
    let depth = if depth.is_finite() {
        depth.max(0.0)
    } else {
        0.0
    };
    let x = if p.x - bounds.lo.x <= bounds.hi.x - p.x {
        bounds.lo.x - depth
    } else {
        bounds.hi.x + depth
    };
    let y = if p.y - bounds.lo.y <= bounds.hi.y - p.y {
        bounds.lo.y - depth
    } else {
        bounds.hi.y + depth
    };
    [Point::new(x, p.y), Point::new(p.x, y)]
}

/// Calls `f` with every collision witness of `p` in `scene` at each of `depths`: one per
/// obstacle and two for the borders per depth. Witnesses that do not classify as a collision
/// (possible only through rounding on a surface) are skipped, so every point passed collides.
pub fn for_each_witness<const M: usize>(
    scene: &Scene<M>,
    p: &Point,
    depths: &[f32],
    mut f: impl FnMut(Point),
) {
    let mut emit = |z: Point| {
        if scene.classify(&z) == Region::Collision {
            f(z);
        }
    };
    // Every depth starts from the same nearest piece and first Newton step.
    let starts = scene.obstacles.each_ref().map(|o| WitnessStart::new(o, p));
    for &depth in depths {
        for start in &starts {
            emit(start.witness(p, depth));
        }
        for z in border_witnesses(&scene.bounds, p, depth) {
            emit(z);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heapless::Vec as HVec;

    fn dist(a: &Point, b: &Point) -> f32 {
        libm::hypotf(a.x - b.x, a.y - b.y)
    }

    #[test]
    fn circle_witness_is_the_nearest_point_at_depth() {
        let scene = Scene::<2>::paper_default();
        let p = Point::new(0.0, 0.0); // 1.5 from each obstacle's surface
        let z = obstacle_witness(&scene.obstacles[0], &p, 0.1);
        assert!((scene.obstacles[0].signed_distance(&z) - 0.1).abs() < 1e-5);
        assert!((dist(&p, &z) - 1.6).abs() < 1e-5);
        // already deep inside: the witness does not move it further than needed
        let inside = Point::new(3.5, 0.0);
        let z = obstacle_witness(&scene.obstacles[0], &inside, 0.1);
        assert!(scene.obstacles[0].contains(&z));
    }

    #[test]
    fn stitched_witness_lands_inside_near_the_surface() {
        let mut pieces = HVec::new();
        pieces
            .push(QRect::new(Point::new(0.0, 0.0), 1.0, 4).unwrap())
            .unwrap();
        pieces
            .push(QRect::new(Point::new(1.5, 0.0), 1.0, 8).unwrap())
            .unwrap();
        let obstacle = Obstacle::Stitched(pieces);
        for (x, y) in [
            (0.0, 3.0),
            (-2.5, 1.7),
            (3.4, -0.2),
            (1.2, 1.9),
            (-0.9, -2.2),
        ] {
            let p = Point::new(x, y);
            for depth in [0.0, 0.05, 0.2] {
                let z = obstacle_witness(&obstacle, &p, depth);
                let sd = obstacle.signed_distance(&z);
                assert!(sd >= depth - 1e-5, "{p:?} depth {depth}: sd {sd}");
                // the surface is at most -sd(p) away in Euclidean terms only for the 2-norm;
                // for q-norms it is nearer, and the witness must not wander off
                let outside = -obstacle.signed_distance(&p);
                assert!(
                    dist(&p, &z) <= 1.5 * (outside + depth) + 1e-3,
                    "{p:?}: witness {z:?} is {} away",
                    dist(&p, &z)
                );
            }
        }
    }

    /// The witness as computed before its start was shared between depths: every piece
    /// powered for the choice (twice per comparison) and each depth's Newton from scratch.
    fn witness_from_scratch(obstacle: &Obstacle, p: &Point, depth: f32) -> Point {
        let depth = if depth.is_finite() {
            depth.max(0.0)
        } else {
            0.0
        };
        let pieces = match obstacle {
            Obstacle::Circle(disk) => return disk_witness(disk, p, depth),
            Obstacle::Stitched(pieces) => pieces,
        };
        let Some(piece) = pieces.iter().max_by(|a, b| {
            a.signed_distance(p)
                .partial_cmp(&b.signed_distance(p))
                .unwrap_or(core::cmp::Ordering::Equal)
        }) else {
            return *p;
        };
        let depth = depth.min(piece.half_extent);
        let mut z = *p;
        for _ in 0..NEWTON_STEPS {
            let sd = piece.signed_distance(&z);
            if sd >= depth {
                return z;
            }
            let norm = piece.half_extent - sd;
            let g = q_norm_gradient(&(z - piece.center), norm, piece.q);
            let g_norm = libm::hypotf(g.x, g.y);
            if !(g_norm > 0.0 && norm > 0.0) {
                break;
            }
            z -= g / g_norm * ((depth - sd) / g_norm * 1.0001 + 1e-6);
        }
        // The bisection is unchanged code; the reference differs in the choice and Newton.
        bisect_to_depth(piece, p, depth)
    }

    fn bits(z: &Point) -> (u32, u32) {
        (z.x.to_bits(), z.y.to_bits())
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(500))]

        #[test]
        fn shared_starts_give_the_witnesses_bit_for_bit(
            pieces in proptest::collection::vec(
                (-4.0_f32..4.0, -4.0_f32..4.0, 0.05_f32..3.0, 1_u8..=40), 1..=4),
            points in proptest::collection::vec((-12.0_f32..12.0, -12.0_f32..12.0), 16),
        ) {
            let mut stitched = HVec::new();
            for (x, y, h, half_q) in pieces {
                let r = QRect { center: Point::new(x, y), half_extent: h, q: 2 * half_q };
                proptest::prop_assert!(stitched.push(r).is_ok());
            }
            let scene = Scene {
                bounds: Bounds::default(),
                goal: Disk { center: Point::new(8.0, 8.0), radius: 1.0 },
                obstacles: [
                    Obstacle::Stitched(stitched),
                    Obstacle::Circle(Disk { center: Point::new(5.0, -5.0), radius: 1.5 }),
                ],
            };
            let depths = [0.0, 0.1, 0.2, 5.0];
            for (x, y) in points {
                let p = Point::new(x, y);
                let mut want = std::vec::Vec::new();
                for &depth in &depths {
                    for o in &scene.obstacles {
                        let z = witness_from_scratch(o, &p, depth);
                        proptest::prop_assert_eq!(bits(&obstacle_witness(o, &p, depth)), bits(&z));
                        want.push(z);
                    }
                    want.extend(border_witnesses(&scene.bounds, &p, depth));
                }
                want.retain(|z| scene.classify(z) == Region::Collision);
                let mut got = std::vec::Vec::new();
                for_each_witness(&scene, &p, &depths, |z| got.push(z));
                let got: std::vec::Vec<_> = got.iter().map(bits).collect();
                let want: std::vec::Vec<_> = want.iter().map(bits).collect();
                proptest::prop_assert_eq!(got, want);
            }
        }
    }

    #[test]
    fn border_witnesses_cross_the_nearer_borders() {
        let b = Bounds::default();
        let [wx, wy] = border_witnesses(&b, &Point::new(9.0, -7.0), 0.2);
        assert_eq!(wx, Point::new(10.2, -7.0));
        assert_eq!(wy, Point::new(9.0, -10.2));
        assert!(!b.contains(&wx) && !b.contains(&wy));
    }

    #[test]
    fn every_emitted_witness_collides() {
        let scene = Scene::<2>::paper_default();
        let mut n = 0;
        for_each_witness(&scene, &Point::new(1.0, 2.0), &[0.0, 0.1, 0.2], |z| {
            assert_eq!(scene.classify(&z), Region::Collision);
            n += 1;
        });
        // 2 obstacles + 2 borders at 3 depths; depth 0 on a circle may round outside
        assert!((10..=12).contains(&n), "{n} witnesses");
    }
}
