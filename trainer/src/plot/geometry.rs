//! Shapes of a scene as drawable pieces, found by sampling `contains` and `signed_distance`
//! on a grid: the same code draws circles, stitched q-norm rectangles and any future shape.

use policy_core::scene::{Bounds, Point, Scene};

/// An axis-aligned rectangle in map coordinates: `(lower-left, upper-right)`.
pub type Rect = ((f64, f64), (f64, f64));

/// A line segment in map coordinates.
pub type Segment = [(f64, f64); 2];

/// The filled cells and boundary segments of the scene's obstacles and goal.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneShapes {
    /// Rectangles covering the obstacles.
    pub obstacle_fill: Vec<Rect>,
    /// Boundary of the union of the obstacles.
    pub obstacle_edge: Vec<Segment>,
    /// Rectangles covering the goal disk.
    pub goal_fill: Vec<Rect>,
    /// Boundary of the goal disk.
    pub goal_edge: Vec<Segment>,
}

impl SceneShapes {
    /// Samples `scene` on a `resolution` x `resolution` grid over its bounds.
    pub fn new(scene: &Scene<2>, resolution: usize) -> Self {
        let obstacles = |p: &Point| {
            scene
                .obstacles
                .iter()
                .map(|o| o.signed_distance(p))
                .fold(f32::NEG_INFINITY, f32::max)
        };
        let goal = |p: &Point| scene.goal.signed_distance(p);
        Self {
            obstacle_fill: region_runs(&scene.bounds, resolution, |p| {
                scene.obstacles.iter().any(|o| o.contains(p))
            }),
            obstacle_edge: contour(&scene.bounds, resolution, obstacles),
            goal_fill: region_runs(&scene.bounds, resolution, |p| scene.goal.contains(p)),
            goal_edge: contour(&scene.bounds, resolution, goal),
        }
    }
}

/// Centres of an `n` x `n` grid of cells over `bounds`, row by row from the bottom.
pub fn cell_centres(bounds: &Bounds, n: usize) -> Vec<Point> {
    let (w, h) = cell_size(bounds, n);
    (0..n)
        .flat_map(|j| {
            (0..n).map(move |i| {
                Point::new(
                    bounds.lo.x + (i as f32 + 0.5) * w,
                    bounds.lo.y + (j as f32 + 0.5) * h,
                )
            })
        })
        .collect()
}

/// Width and height of one cell of an `n` x `n` grid over `bounds`.
pub fn cell_size(bounds: &Bounds, n: usize) -> (f32, f32) {
    let n = n.max(1) as f32;
    (
        (bounds.hi.x - bounds.lo.x) / n,
        (bounds.hi.y - bounds.lo.y) / n,
    )
}

/// Runs of horizontally adjacent cells whose centre is inside, merged into one rectangle
/// each, so an SVG holds a few hundred rectangles instead of one per cell.
pub fn region_runs(bounds: &Bounds, n: usize, inside: impl Fn(&Point) -> bool) -> Vec<Rect> {
    let (w, h) = cell_size(bounds, n);
    let (w, h) = (f64::from(w), f64::from(h));
    let (x0, y0) = (f64::from(bounds.lo.x), f64::from(bounds.lo.y));
    let mut out = Vec::new();
    for j in 0..n {
        let y = y0 + j as f64 * h;
        let mut run_start = None;
        for i in 0..=n {
            let hit = i < n && {
                let p = Point::new((x0 + (i as f64 + 0.5) * w) as f32, (y + 0.5 * h) as f32);
                inside(&p)
            };
            match (hit, run_start) {
                (true, None) => run_start = Some(i),
                (false, Some(s)) => {
                    out.push(((x0 + s as f64 * w, y), (x0 + i as f64 * w, y + h)));
                    run_start = None;
                }
                _ => {}
            }
        }
    }
    out
}

/// Marching-squares boundary of `{p : f(p) >= 0}` on an `n` x `n` grid of cells.
///
/// Non-finite values count as outside, so an empty shape (`-inf` everywhere) gives nothing.
pub fn contour(bounds: &Bounds, n: usize, f: impl Fn(&Point) -> f32) -> Vec<Segment> {
    if n == 0 {
        return Vec::new();
    }
    let (w, h) = cell_size(bounds, n);
    let (w, h) = (f64::from(w), f64::from(h));
    let (x0, y0) = (f64::from(bounds.lo.x), f64::from(bounds.lo.y));
    let node = |i: usize, j: usize| (x0 + i as f64 * w, y0 + j as f64 * h);
    let values: Vec<f64> = (0..=n)
        .flat_map(|j| (0..=n).map(move |i| (i, j)))
        .map(|(i, j)| {
            let (x, y) = node(i, j);
            let v = f64::from(f(&Point::new(x as f32, y as f32)));
            if v.is_finite() {
                v
            } else if v == f64::INFINITY {
                1.0
            } else {
                -1.0
            }
        })
        .collect();
    let at = |i: usize, j: usize| values[j * (n + 1) + i];
    let mut out = Vec::new();
    for j in 0..n {
        for i in 0..n {
            // Corners counter-clockwise from the lower left; edge k joins corner k and k+1.
            let corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v = corners.map(|(a, b)| at(a, b));
            let mut crossings = Vec::with_capacity(4);
            for k in 0..4 {
                let (va, vb) = (v[k], v[(k + 1) % 4]);
                if (va >= 0.0) != (vb >= 0.0) {
                    let t = (va / (va - vb)).clamp(0.0, 1.0);
                    let (pa, pb) = (
                        node(corners[k].0, corners[k].1),
                        node(corners[(k + 1) % 4].0, corners[(k + 1) % 4].1),
                    );
                    crossings.push((pa.0 + t * (pb.0 - pa.0), pa.1 + t * (pb.1 - pa.1)));
                }
            }
            match crossings.len() {
                2 => out.push([crossings[0], crossings[1]]),
                4 => {
                    // A saddle: the cell centre decides which corners are connected.
                    let centre = v.iter().sum::<f64>() / 4.0;
                    if (centre >= 0.0) == (v[0] >= 0.0) {
                        out.push([crossings[0], crossings[1]]);
                        out.push([crossings[2], crossings[3]]);
                    } else {
                        out.push([crossings[0], crossings[3]]);
                        out.push([crossings[1], crossings[2]]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}
