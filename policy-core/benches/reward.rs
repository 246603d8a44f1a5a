//! What the trainer pays per evaluated position: the smoothed reward with its region, and the
//! dual target's collision witnesses, on the paper's circles and on stitched q-norm walls.
//!
//! Run: `cargo bench -p policy-core --bench reward`. Criterion prints the time per position;
//! positions are spread uniformly over the map, as the trainer's states are.

use criterion::{criterion_group, criterion_main, Criterion};
use policy_core::reward::{smooth, RewardParams};
use policy_core::scene::{Disk, Obstacle, Point, QRect, Scene, MAX_PIECES};
use policy_core::witness::for_each_witness;
use std::hint::black_box;

/// A stitched obstacle of half-extent-1, q = 8 pieces at `centres`.
fn wall(centres: &[(f32, f32)]) -> Obstacle {
    let mut pieces = heapless::Vec::<QRect, MAX_PIECES>::new();
    for &(x, y) in centres {
        let piece = QRect::new(Point::new(x, y), 1.0, 8).expect("valid piece");
        pieces.push(piece).expect("at most MAX_PIECES pieces");
    }
    Obstacle::Stitched(pieces)
}

fn circle(x: f32, y: f32, radius: f32) -> Obstacle {
    Obstacle::Circle(Disk {
        center: Point::new(x, y),
        radius,
    })
}

/// `fixtures/scenes/stitched.json`: a three-piece wall and a circle.
fn stitched() -> Scene<2> {
    let mut scene = Scene::paper_default();
    scene.obstacles[0] = wall(&[(-4.5, 0.0), (-2.5, 0.0), (-2.5, 2.0)]);
    scene
}

/// Four obstacles: two stitched walls (three and four pieces) and two circles.
fn stitched_four() -> Scene<4> {
    let base = Scene::paper_default();
    let scene = Scene {
        bounds: base.bounds,
        goal: base.goal,
        obstacles: [
            wall(&[(-4.5, 0.0), (-2.5, 0.0), (-2.5, 2.0)]),
            wall(&[(0.0, -7.0), (2.0, -7.0), (4.0, -7.0), (6.0, -7.0)]),
            circle(3.5, 0.0, 2.0),
            circle(-6.0, 7.0, 1.5),
        ],
    };
    scene.validate(0.5).expect("valid scene");
    scene
}

fn positions(n: usize) -> Vec<Point> {
    let mut seed = 7u64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32) * 20.0 - 10.0
    };
    (0..n).map(|_| Point::new(next(), next())).collect()
}

fn reward_and_region<const M: usize>(
    c: &mut Criterion,
    name: &str,
    scene: &Scene<M>,
    points: &[Point],
) {
    let params = RewardParams::authors();
    let mut k = 0usize;
    c.bench_function(&format!("smooth + classify, {name} (per position)"), |b| {
        b.iter(|| {
            k = (k + 1) % points.len();
            let p = black_box(&points[k]);
            black_box((smooth(scene, &params, p), scene.classify(p)))
        })
    });
}

fn witnesses<const M: usize>(c: &mut Criterion, name: &str, scene: &Scene<M>, points: &[Point]) {
    // The trainer's default witness depths: 0, 1 and 2 times the reward's delta.
    let depths = [0.0, 0.1, 0.2];
    let mut k = 0usize;
    c.bench_function(
        &format!("witnesses at 3 depths, {name} (per position)"),
        |b| {
            b.iter(|| {
                k = (k + 1) % points.len();
                let mut sum = Point::zeros();
                for_each_witness(scene, black_box(&points[k]), &depths, |z| sum += z);
                black_box(sum)
            })
        },
    );
}

fn bench(c: &mut Criterion) {
    let points = positions(4096);
    let circles = Scene::<2>::paper_default();
    let walls = stitched();
    let four = stitched_four();
    reward_and_region(c, "circles (paper scene)", &circles, &points);
    reward_and_region(c, "stitched.json", &walls, &points);
    reward_and_region(c, "four obstacles, two stitched", &four, &points);
    witnesses(c, "circles (paper scene)", &circles, &points);
    witnesses(c, "stitched.json", &walls, &points);
    witnesses(c, "four obstacles, two stitched", &four, &points);
}

criterion_group!(benches, bench);
criterion_main!(benches);
