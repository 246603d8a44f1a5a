//! Unit tests of the shapes' fast paths: the q-norm floor, and the union distance and
//! containment that use it, checked bit for bit against evaluating every piece.

use super::*;
use proptest::prelude::*;
use std::vec::Vec;

/// Every even exponent validation accepts.
fn valid_exponents() -> impl Iterator<Item = u8> {
    (2..=254_u8).step_by(2)
}

/// The union as it was computed before the fast path: every piece, folded with `f32::max`.
fn every_piece(pieces: &[QRect], p: &Point) -> f32 {
    pieces
        .iter()
        .map(|r| r.signed_distance(p))
        .fold(f32::NEG_INFINITY, f32::max)
}

fn piece(x: f32, y: f32, half_extent: f32, q: u8) -> QRect {
    QRect {
        center: Point::new(x, y),
        half_extent,
        q,
    }
}

/// The stitched wall of `fixtures/scenes/stitched.json`.
fn stitched_wall() -> HVec<QRect, MAX_PIECES> {
    let mut pieces = HVec::new();
    for (x, y) in [(-4.5, 0.0), (-2.5, 0.0), (-2.5, 2.0)] {
        assert!(pieces.push(piece(x, y, 1.0, 8)).is_ok());
    }
    pieces
}

#[test]
fn powf_of_a_q_norm_sum_stays_above_the_floor_for_every_exponent() {
    // `s` in `q_norm` is in [1, 2]: the first 4096 floats above 1 (where the exact power is
    // nearest 1) and 4096 spread over the rest.
    let one = 1.0_f32.to_bits();
    let two = 2.0_f32.to_bits();
    let samples = (0..4096).chain((0..4096).map(|k| k * ((two - one) / 4096)));
    let samples: Vec<f32> = samples.map(|k| f32::from_bits(one + k)).collect();
    for q in valid_exponents() {
        let y = 1.0 / f32::from(q);
        for &s in &samples {
            let r = libm::powf(s, y);
            assert!(r >= 1.0 - f32::EPSILON, "powf({s}, 1/{q}) = {r}");
        }
    }
}

#[test]
fn q_norm_floor_never_exceeds_q_norm() {
    let tiny = f32::from_bits(1); // the smallest subnormal
    let magnitudes = [
        0.0,
        tiny,
        3.0 * tiny,
        f32::MIN_POSITIVE,
        1e-30,
        1e-3,
        0.5,
        1.0,
        1.0 + f32::EPSILON,
        2.0,
        3.7,
        1e20,
        f32::MAX,
        f32::INFINITY,
    ];
    for q in valid_exponents() {
        for &a in &magnitudes {
            for &b in &magnitudes {
                for (dx, dy) in [(a, b), (-a, b), (a, -b), (-b, -a)] {
                    let floor = q_norm_floor(dx, dy);
                    let exact = q_norm(dx, dy, q);
                    assert!(floor <= exact, "q {q} at ({dx}, {dy}): {floor} > {exact}");
                }
            }
        }
    }
}

#[test]
fn a_far_point_evaluates_one_piece_of_the_wall_and_a_seam_point_two() {
    let wall = stitched_wall();
    let count_at = |p: Point| {
        let mut evaluated = 0;
        let values = piece_distances_with(&wall, &p, |r| {
            evaluated += 1;
            r.signed_distance(&p)
        });
        let d = values.into_iter().fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(d.to_bits(), every_piece(&wall, &p).to_bits(), "at {p:?}");
        evaluated
    };
    // One piece is nearest by more than the q-norm's excess over the max-norm: only it is
    // powered.
    assert_eq!(count_at(Point::new(8.0, -9.0)), 1);
    assert_eq!(count_at(Point::new(-8.0, -3.0)), 1);
    // Above the seam of the two lower pieces both can be the maximum.
    assert_eq!(count_at(Point::new(-3.5, -1.5)), 2);
}

#[test]
fn empty_and_non_finite_cases_keep_their_values() {
    assert_eq!(
        union_distance(&HVec::new(), &Point::zeros()),
        f32::NEG_INFINITY
    );
    let obstacle = Obstacle::Stitched(stitched_wall());
    assert!(obstacle
        .signed_distance(&Point::new(f32::NAN, 0.0))
        .is_nan());
    assert!(!obstacle.contains(&Point::new(f32::NAN, 0.0)));
    // The q-norm overflows here; the ceiling stays above it.
    let far = Point::new(f32::MAX, -f32::MAX);
    assert_eq!(obstacle.signed_distance(&far), f32::NEG_INFINITY);
    let ceiling = obstacle.signed_distance_ceiling(&far);
    assert!(ceiling.is_some_and(|c| c >= f32::NEG_INFINITY));
    let circle = Obstacle::Circle(Disk {
        center: Point::zeros(),
        radius: 1.0,
    });
    assert_eq!(circle.signed_distance_ceiling(&far), None);
}

/// Up to [`MAX_PIECES`] pieces near the origin, overlapping or apart, any valid exponent.
fn pieces() -> impl Strategy<Value = Vec<QRect>> {
    let one = (-4.0_f32..4.0, -4.0_f32..4.0, 0.05_f32..3.0, 1_u8..=127)
        .prop_map(|(x, y, h, half_q)| piece(x, y, h, 2 * half_q));
    proptest::collection::vec(one, 1..=MAX_PIECES)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn union_distance_and_containment_are_every_piece_bit_for_bit(
        pieces in pieces(),
        points in proptest::collection::vec((-12.0_f32..12.0, -12.0_f32..12.0), 64),
    ) {
        let mut stitched = HVec::<QRect, MAX_PIECES>::new();
        for r in &pieces {
            prop_assert!(stitched.push(*r).is_ok());
        }
        let obstacle = Obstacle::Stitched(stitched);
        for (x, y) in points {
            let p = Point::new(x, y);
            let want = every_piece(&pieces, &p);
            prop_assert_eq!(obstacle.signed_distance(&p).to_bits(), want.to_bits());
            prop_assert_eq!(obstacle.contains(&p), want >= 0.0);
            let ceiling = obstacle.signed_distance_ceiling(&p);
            prop_assert!(ceiling.is_some_and(|c| c >= want), "{:?} < {}", ceiling, want);
        }
    }

    #[test]
    fn points_on_a_piece_surface_classify_as_before(
        pieces in pieces(),
        angles in proptest::collection::vec(0.0_f32..core::f32::consts::TAU, 32),
    ) {
        // Surface points are where `contains` is decided by the last bits of the q-norm.
        let mut stitched = HVec::<QRect, MAX_PIECES>::new();
        for r in &pieces {
            prop_assert!(stitched.push(*r).is_ok());
        }
        let obstacle = Obstacle::Stitched(stitched);
        for (r, t) in pieces.iter().zip(angles.chunks(8)) {
            for &a in t {
                let (s, c) = libm::sincosf(a);
                let n = q_norm(c, s, r.q);
                let p = r.center + Point::new(c, s) * (r.half_extent / n);
                let want = every_piece(&pieces, &p);
                prop_assert_eq!(obstacle.signed_distance(&p).to_bits(), want.to_bits());
                prop_assert_eq!(obstacle.contains(&p), want >= 0.0);
            }
        }
    }
}
