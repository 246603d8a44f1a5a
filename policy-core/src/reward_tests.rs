//! Unit tests of the rewards and their Lipschitz constants: values, slopes measured against
//! the bounds, and the cases where the paper's constant fails.

use super::*;
use crate::scene::Bounds;

fn close(a: f32, b: f64, tol: f64) -> bool {
    (f64::from(a) - b).abs() <= tol
}

#[test]
fn params_validation() {
    assert_eq!(RewardParams::paper().validate(), Ok(()));
    assert_eq!(RewardParams::authors().validate(), Ok(()));
    let p = RewardParams {
        delta: 0.0,
        ..RewardParams::paper()
    };
    assert_eq!(p.validate(), Err(RewardError::InvalidDelta { delta: 0.0 }));
    let p = RewardParams {
        r_obs: f32::NAN,
        ..RewardParams::paper()
    };
    assert_eq!(p.validate(), Err(RewardError::NonFinite { field: "r_obs" }));
    let p = RewardParams {
        goal_center_frac: 1.5,
        ..RewardParams::paper()
    };
    assert!(matches!(
        p.validate(),
        Err(RewardError::InvalidGoalCenterFrac { .. })
    ));
    let p = RewardParams {
        scale: 0.0,
        ..RewardParams::paper()
    };
    assert!(matches!(
        p.validate(),
        Err(RewardError::InvalidScale { .. })
    ));
    assert_eq!(lipschitz(&Scene::paper_default(), &p), f32::INFINITY);
}

#[test]
fn finite_but_absurd_constants_are_refused_and_the_limits_keep_everything_finite() {
    for (field, value) in [("r_goal", 3e38), ("r_obs", -1e7), ("r_travel", 2e6)] {
        let mut p = RewardParams::paper();
        match field {
            "r_goal" => p.r_goal = value,
            "r_obs" => p.r_obs = value,
            _ => p.r_travel = value,
        }
        let e = p.validate().unwrap_err();
        assert!(
            matches!(e, RewardError::TooLarge { field: f, .. } if f == field),
            "{e:?}"
        );
        assert!(std::string::ToString::to_string(&e).contains("exceeds 1e6"));
        assert_eq!(lipschitz(&Scene::paper_default(), &p), f32::INFINITY);
    }
    for bad in [
        RewardParams {
            delta: 1e-30,
            ..RewardParams::paper()
        },
        RewardParams {
            scale: 3e38,
            ..RewardParams::paper()
        },
    ] {
        assert!(matches!(
            bad.validate(),
            Err(RewardError::InvalidDelta { .. } | RewardError::InvalidScale { .. })
        ));
    }
    // Every constant at its limit, the slope at its smallest, paper's sum rule: still finite.
    let s = Scene::paper_default();
    for stitch in [StitchRule::Union, StitchRule::PaperSum] {
        let p = RewardParams {
            r_travel: -MAX_REWARD_MAGNITUDE,
            r_goal: MAX_REWARD_MAGNITUDE,
            r_obs: -MAX_REWARD_MAGNITUDE,
            delta: MIN_DELTA,
            scale: -MAX_REWARD_MAGNITUDE,
            goal_center_frac: 1.0,
            stitch,
        };
        assert_eq!(p.validate(), Ok(()));
        let l = lipschitz(&s, &p);
        assert!(l.is_finite() && l > 0.0, "{l}");
        assert!(lipschitz_paper(&s, &p).is_finite());
        for pt in [
            Point::new(0.0, 0.0),
            Point::new(10.0, 10.0),
            Point::new(-1e7, 3e7),
            s.goal.center,
        ] {
            for r in [smooth(&s, &p, &pt), discontinuous(&s, &p, &pt)] {
                assert!(r.is_finite(), "{pt:?}: {r}");
            }
        }
    }
}

#[test]
fn hand_computed_values() {
    let s = Scene::paper_default();
    let rp = RewardParams::paper();
    // Goal centre: goal tanh(20) = 1 so +1; every other term is saturated at 0.
    assert!(close(smooth(&s, &rp, &Point::new(6.0, 5.0)), 0.999, 1e-6));
    // On an obstacle boundary: tanh(0) pays r_obs / 2.
    assert!(close(smooth(&s, &rp, &Point::new(5.5, 0.0)), -0.501, 1e-6));
    // On the goal boundary: r_goal / 2.
    assert!(close(smooth(&s, &rp, &Point::new(6.0, 7.0)), 0.499, 1e-6));
    // On a border (away from corners): r_obs / 2; far outside: r_obs.
    assert!(close(
        smooth(&s, &rp, &Point::new(0.0, -10.0)),
        -0.501,
        1e-6
    ));
    assert!(close(
        smooth(&s, &rp, &Point::new(0.0, -12.0)),
        -1.001,
        1e-6
    ));
    // Far outside a corner both axes are saturated: 2 r_obs.
    assert!(close(
        smooth(&s, &rp, &Point::new(-12.0, 12.0)),
        -2.001,
        1e-6
    ));
    // Free space: just the travel penalty.
    assert!(close(smooth(&s, &rp, &Point::new(-6.0, 6.0)), -0.001, 1e-7));
    // Authors' variant: scale 0.1 and goal tanh at 1.9.
    let ra = RewardParams::authors();
    assert!(close(smooth(&s, &ra, &Point::new(6.0, 6.9)), 0.0499, 1e-7));
    assert!(close(
        smooth(&s, &ra, &Point::new(f32::NAN, 0.0)),
        -0.1001,
        1e-7
    ));
}

#[test]
fn discontinuous_values() {
    let s = Scene::paper_default();
    let rp = RewardParams::paper();
    assert_eq!(discontinuous(&s, &rp, &Point::new(6.0, 5.0)), 0.999);
    assert_eq!(discontinuous(&s, &rp, &Point::new(3.5, 0.0)), -1.001);
    assert_eq!(discontinuous(&s, &rp, &Point::new(0.0, 11.0)), -1.001);
    assert_eq!(discontinuous(&s, &rp, &Point::new(0.0, 9.0)), -0.001);
}

/// Straightforward f64 evaluation of eqn. cont_reward for the paper scene.
fn reference(p: (f64, f64)) -> f64 {
    let t = |z: f64| libm::tanh(z / 0.1);
    let goal = 0.5 * (1.0 + t(2.0 - libm::hypot(p.0 - 6.0, p.1 - 5.0)));
    let border =
        -0.5 * ((2.0 + t(-10.0 - p.0) + t(p.0 - 10.0)) + (2.0 + t(-10.0 - p.1) + t(p.1 - 10.0)));
    let obs = -0.5 * (1.0 + t(2.0 - libm::hypot(p.0 + 3.5, p.1)))
        - 0.5 * (1.0 + t(2.0 - libm::hypot(p.0 - 3.5, p.1)));
    -0.001 + goal + border + obs
}

#[test]
fn matches_f64_reference() {
    let s = Scene::paper_default();
    let rp = RewardParams::paper();
    let mut worst = 0.0_f64;
    for i in 0..=240 {
        for j in 0..=240 {
            let x = -12.0 + 0.1 * f64::from(i);
            let y = -12.0 + 0.1 * f64::from(j);
            let got = smooth(&s, &rp, &Point::new(x as f32, y as f32));
            let want = reference((f64::from(x as f32), f64::from(y as f32)));
            worst = worst.max((f64::from(got) - want).abs());
        }
    }
    assert!(worst < 1e-6, "worst abs error {worst}");
}

/// Largest central-difference slope over a small grid around `c`.
fn max_slope(s: &Scene<2>, rp: &RewardParams, c: (f32, f32)) -> f32 {
    let h = 1e-3_f32;
    let mut best = 0.0_f32;
    for i in -20..=20 {
        for j in -20..=20 {
            let p = Point::new(c.0 + 0.01 * i as f32, c.1 + 0.01 * j as f32);
            let gx = (smooth(s, rp, &(p + Point::new(h, 0.0)))
                - smooth(s, rp, &(p - Point::new(h, 0.0))))
                / (2.0 * h);
            let gy = (smooth(s, rp, &(p + Point::new(0.0, h)))
                - smooth(s, rp, &(p - Point::new(0.0, h))))
                / (2.0 * h);
            best = best.max(libm::hypotf(gx, gy));
        }
    }
    best
}

#[test]
fn paper_constant_is_five_but_fails_at_corners() {
    let s = Scene::paper_default();
    let rp = RewardParams::paper();
    assert!((lipschitz_paper(&s, &rp) - 5.0).abs() < 1e-6);
    assert!((lipschitz_paper(&s, &RewardParams::authors()) - 0.5).abs() < 1e-7);
    let l = lipschitz(&s, &rp);
    assert!((l - 5.0 * SQRT_2).abs() < 1e-4, "L = {l}");
    // Border edge and obstacle boundary: the paper's 5 is attained, not exceeded.
    assert!((max_slope(&s, &rp, (0.0, 10.0)) - 5.0).abs() < 0.01);
    assert!((max_slope(&s, &rp, (5.5, 0.0)) - 5.0).abs() < 0.01);
    // Corner: sqrt(2) * 5.
    let corner = max_slope(&s, &rp, (10.0, 10.0));
    assert!(corner > 7.0 && corner <= l * 1.001, "corner slope {corner}");
}

#[test]
fn touching_terms_raise_the_bound() {
    // Goal tangent to the right border from inside: gradients align at (10, 0).
    let mut s = Scene::paper_default();
    s.goal.center = Point::new(8.0, 0.0);
    s.obstacles[1] = Obstacle::Circle(Disk {
        center: Point::new(0.0, 6.0),
        radius: 2.0,
    });
    let rp = RewardParams::paper();
    let slope = max_slope(&s, &rp, (10.0, 0.0));
    assert!(slope > 9.9, "slope {slope}");
    let l = lipschitz(&s, &rp);
    assert!(slope <= l * 1.001 && l <= 12.1, "L = {l}");
}

#[test]
fn stitched_rules() {
    let mut pieces = heapless::Vec::new();
    for x in [-4.0_f32, -3.0] {
        let r = QRect {
            center: Point::new(x, 0.0),
            half_extent: 1.0,
            q: 8,
        };
        assert!(pieces.push(r).is_ok());
    }
    let obs = Obstacle::Stitched(pieces);
    let s = Scene {
        bounds: Bounds::default(),
        goal: Disk {
            center: Point::new(5.0, 5.0),
            radius: 1.0,
        },
        obstacles: [obs.clone()],
    };
    let p = Point::new(-3.0, 0.0);
    assert!((obstacle_distance(&obs, StitchRule::Union, &p) - 1.0).abs() < 1e-6);
    // Sum: 1 + (1 - 1) = 1.
    assert!((obstacle_distance(&obs, StitchRule::PaperSum, &p) - 1.0).abs() < 1e-6);
    // The far edge of piece 2 is on the union boundary, but the sum is -1 there.
    let edge = Point::new(-2.0, 0.0);
    assert!(obstacle_distance(&obs, StitchRule::Union, &edge).abs() < 1e-6);
    assert!((obstacle_distance(&obs, StitchRule::PaperSum, &edge) + 1.0).abs() < 1e-5);
    let union = RewardParams::paper();
    let sum = RewardParams {
        stitch: StitchRule::PaperSum,
        ..union
    };
    let lu = lipschitz(&s, &union);
    let ls = lipschitz(&s, &sum);
    assert!((5.0 * SQRT_2..7.1).contains(&lu), "union L = {lu}");
    // PaperSum has no usable geometry, so every other term is assumed to touch it.
    assert!((ls - (15.0 + 5.0 * SQRT_2)).abs() < 1e-3, "sum L = {ls}");
}

/// The stitched wall of `fixtures/scenes/stitched.json` and its circle.
fn stitched_scene() -> Scene<2> {
    let mut pieces = heapless::Vec::new();
    for (x, y) in [(-4.5_f32, 0.0_f32), (-2.5, 0.0), (-2.5, 2.0)] {
        let r = QRect {
            center: Point::new(x, y),
            half_extent: 1.0,
            q: 8,
        };
        assert!(pieces.push(r).is_ok());
    }
    let mut s = Scene::paper_default();
    s.obstacles[0] = Obstacle::Stitched(pieces);
    s
}

#[test]
fn obstacle_terms_are_every_piece_bit_for_bit_at_any_delta() {
    let s = stitched_scene();
    let [wall @ Obstacle::Stitched(pieces), circle] = &s.obstacles else {
        panic!("the first obstacle is the wall");
    };
    let mut saturated = 0;
    for delta in [0.01_f32, 0.1, 0.37, 1.0, 4.0] {
        let inv_delta = 1.0 / delta;
        for i in -150..=150 {
            for j in -150..=150 {
                let p = Point::new(0.1 * i as f32, 0.1 * j as f32 + 0.013);
                let d = pieces
                    .iter()
                    .map(|r| r.signed_distance(&p))
                    .fold(f32::NEG_INFINITY, f32::max);
                let want = one_plus_tanh(d * inv_delta);
                let got = obstacle_term(wall, StitchRule::Union, &p, inv_delta);
                assert_eq!(got.to_bits(), want.to_bits(), "delta {delta} at {p:?}");
                if delta == 0.1 && got == 0.0 {
                    saturated += 1;
                }
                let want = one_plus_tanh(circle.signed_distance(&p) * inv_delta);
                let got = obstacle_term(circle, StitchRule::Union, &p, inv_delta);
                assert_eq!(got.to_bits(), want.to_bits(), "circle at {p:?}");
            }
        }
    }
    // At the paper's delta the tanh saturates more than 4.45 m from the wall: most of the
    // 30 m square sampled here.
    assert!(
        saturated > 301 * 301 * 7 / 10,
        "{saturated} saturated terms"
    );
}

#[test]
fn stitched_smooth_reward_keeps_its_documented_slope() {
    let s = stitched_scene();
    let rp = RewardParams::paper();
    let l = lipschitz(&s, &rp);
    // The union is 1-Lipschitz, so the wall's term keeps |r_obs| / (2 delta) = 5: on its
    // faces and corners, at a seam and where it meets nothing else.
    for c in [
        (-5.5, 0.0),
        (-2.5, 3.0),
        (-1.5, 1.0),
        (-3.5, -1.0),
        (-5.45, 0.95),
    ] {
        let slope = max_slope(&s, &rp, c);
        assert!(
            slope > 4.0 && slope <= 5.0 * 1.002,
            "slope {slope} near {c:?}"
        );
        assert!(slope <= l * 1.001, "slope {slope} above L = {l}");
    }
}
