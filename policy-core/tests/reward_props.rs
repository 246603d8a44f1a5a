//! Property tests: the smoothed reward respects its Lipschitz bound, and the hull-based
//! diameter equals the brute-force diameter.

use core::f32::consts::TAU;
use policy_core::hull::{diameter, hull_scratch_len};
use policy_core::reward::{lipschitz, smooth, RewardParams, StitchRule};
use policy_core::scene::{Bounds, Disk, Obstacle, Point, QRect, Scene};
use proptest::prelude::*;

/// Absolute slack for f32 evaluation error of the reward (terms are O(1), errors ~1e-7).
const EVAL_TOL: f64 = 4e-6;

fn circle(x: f32, y: f32, r: f32) -> Obstacle {
    Obstacle::Circle(Disk {
        center: Point::new(x, y),
        radius: r,
    })
}

fn stitched(pieces: &[(f32, f32, f32, u8)]) -> Obstacle {
    let mut v = heapless::Vec::new();
    for &(x, y, h, q) in pieces {
        let piece = QRect {
            center: Point::new(x, y),
            half_extent: h,
            q,
        };
        assert!(v.push(piece).is_ok());
    }
    Obstacle::Stitched(v)
}

/// Fixed scenes covering the interesting geometry, including ones that violate the
/// paper's "terms do not interfere" argument.
fn fixed_scene(i: usize) -> Scene<2> {
    let mut s = Scene::paper_default();
    match i {
        // Goal tangent to the right border from inside.
        1 => s.goal.center = Point::new(8.0, 0.0),
        // Obstacle straddling a corner and a goal touching the top border.
        2 => {
            s.obstacles[0] = circle(-10.0, -10.0, 2.0);
            s.goal.center = Point::new(0.0, 9.0);
        }
        // Stitched L-shaped obstacle crossing the border, next to a circle.
        3 => {
            s.obstacles[0] = stitched(&[
                (-9.0, 0.0, 1.5, 8),
                (-7.0, -1.5, 1.0, 4),
                (-8.0, 2.0, 0.5, 2),
            ]);
            s.obstacles[1] = circle(2.0, -6.0, 1.0);
        }
        // Two overlapping circles.
        4 => {
            s.obstacles[0] = circle(0.0, -3.0, 2.0);
            s.obstacles[1] = circle(0.5, -2.5, 1.8);
        }
        _ => {}
    }
    s
}

fn params(i: usize) -> RewardParams {
    match i {
        0 => RewardParams::paper(),
        1 => RewardParams::authors(),
        2 => RewardParams {
            stitch: StitchRule::PaperSum,
            ..RewardParams::paper()
        },
        _ => RewardParams {
            delta: 0.35,
            r_goal: 2.0,
            scale: -0.5,
            goal_center_frac: 0.8,
            ..RewardParams::paper()
        },
    }
}

/// An authors-style random scene: radius-2 circles 7 apart, goal >= 4 from both centres.
fn authors_scene() -> impl Strategy<Value = Scene<2>> {
    (-8.0f32..1.0, -8.0f32..8.0, -10.0f32..10.0, -10.0f32..10.0)
        .prop_filter("goal too close to an obstacle", |&(ox, oy, gx, gy)| {
            libm::hypotf(gx - ox, gy - oy) > 4.0 && libm::hypotf(gx - ox - 7.0, gy - oy) > 4.0
        })
        .prop_map(|(ox, oy, gx, gy)| Scene {
            bounds: Bounds::default(),
            goal: Disk {
                center: Point::new(gx, gy),
                radius: 2.0,
            },
            obstacles: [circle(ox, oy, 2.0), circle(ox + 7.0, oy, 2.0)],
        })
}

fn scene_strategy() -> impl Strategy<Value = Scene<2>> {
    prop_oneof![(0usize..5).prop_map(fixed_scene), authors_scene()]
}

/// A point near one of the scene's transition sets (or anywhere), inside or outside.
fn point_near(s: &Scene<2>, kind: u8, t: f32, a: f32, u: f32) -> Point {
    let on_circle = |c: Point, r: f32| c + Point::new(libm::cosf(a), libm::sinf(a)) * (r + t);
    match kind {
        0 => on_circle(s.goal.center, s.goal.radius),
        1 => on_circle(s.goal.center, 0.95 * s.goal.radius),
        2 | 3 => match &s.obstacles[usize::from(kind - 2)] {
            Obstacle::Circle(d) => on_circle(d.center, d.radius),
            o @ Obstacle::Stitched(_) => o.center() + Point::new(u, t) * 1.5,
        },
        // Border edges.
        4 => Point::new(if u > 0.0 { 10.0 } else { -10.0 } + t, 9.0 * a / TAU),
        5 => Point::new(9.0 * a / TAU, if u > 0.0 { 10.0 } else { -10.0 } + t),
        // Corners.
        6 => {
            let sx = if u > 0.0 { 10.0 } else { -10.0 };
            let sy = if a > 3.0 { 10.0 } else { -10.0 };
            Point::new(sx + t, sy + 0.5 * u)
        }
        _ => Point::new(12.0 * u, 12.0 * (a / TAU * 2.0 - 1.0)),
    }
}

fn point_strategy() -> impl Strategy<Value = (u8, f32, f32, f32)> {
    (0u8..8, -0.5f32..0.5, 0.0f32..TAU, -1.0f32..1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn smooth_reward_is_lipschitz(
        scene in scene_strategy(),
        pi in 0usize..4,
        pa in point_strategy(),
        step in prop_oneof![
            (1e-4f32..1e-2, 0.0f32..TAU),
            (1e-2f32..2.0, 0.0f32..TAU),
        ],
        far in point_strategy(),
        use_far in any::<bool>(),
    ) {
        let rp = params(pi);
        let l = lipschitz(&scene, &rp);
        prop_assert!(l.is_finite() && l > 0.0);
        let p = point_near(&scene, pa.0, pa.1, pa.2, pa.3);
        let q = if use_far {
            point_near(&scene, far.0, far.1, far.2, far.3)
        } else {
            p + Point::new(libm::cosf(step.1), libm::sinf(step.1)) * step.0
        };
        let dr = (f64::from(smooth(&scene, &rp, &p)) - f64::from(smooth(&scene, &rp, &q))).abs();
        let dist = libm::hypot(f64::from(p.x) - f64::from(q.x), f64::from(p.y) - f64::from(q.y));
        let bound = f64::from(l) * dist + EVAL_TOL;
        prop_assert!(dr <= bound, "|dr| = {dr} > {bound} (L = {l}) at p = {p:?}, q = {q:?}");
    }

    #[test]
    fn hull_diameter_matches_brute_force(
        pts in prop_oneof![
            prop::collection::vec((-100.0f32..100.0, -100.0f32..100.0), 0..120),
            prop::collection::vec((-3i8..4, -3i8..4).prop_map(|(x, y)| (f32::from(x), f32::from(y))), 0..60),
            prop::collection::vec((-1e3f32..1e3).prop_map(|t| (t, 0.5 * t - 2.0)), 0..40),
            prop::collection::vec((0.0f32..TAU).prop_map(|t| (5.0 * libm::cosf(t), 5.0 * libm::sinf(t))), 0..80),
        ]
    ) {
        let pts: Vec<[f32; 2]> = pts.into_iter().map(|(x, y)| [x, y]).collect();
        let mut scratch = vec![[0.0f32; 2]; hull_scratch_len(pts.len())];
        let got = diameter(&pts, &mut scratch);
        let mut best = 0.0f64;
        for a in &pts {
            for b in &pts {
                let dx = f64::from(a[0]) - f64::from(b[0]);
                let dy = f64::from(a[1]) - f64::from(b[1]);
                best = best.max(dx * dx + dy * dy);
            }
        }
        let want = libm::sqrt(best) as f32;
        prop_assert!(got.is_ok());
        let got = got.unwrap_or(f32::NAN);
        prop_assert!((got - want).abs() <= 1e-6 * want.max(1.0), "hull {got} vs brute {want}");
    }
}
