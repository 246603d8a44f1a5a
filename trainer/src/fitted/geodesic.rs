//! Shortest-path length from a point to the goal centre around inflated circular obstacles:
//! a visibility graph of tangent points, with arcs along the circles.
//!
//! A shortest path around disks consists of straight tangent segments and arcs along the
//! disks' boundaries, so it passes only through tangent points: those of the goal centre
//! and the bitangents between disks (per scene), and those of the query point (per query).
//! The scene part is solved once (Bellman-Ford over at most [`MAX_NODES`] nodes); a query
//! then costs a handful of tangents, segment tests and arc lengths. Overlapping inflated disks
//! are treated as separate (an arc may then cross the other disk), which only makes the
//! length a little short; circles are all this handles (stitched obstacles are ignored).

use core::f32::consts::{PI, TAU};

use policy_core::scene::{Obstacle, Point, Scene};

/// At most this many inflated circles are considered.
pub const MAX_CIRCLES: usize = 2;
/// Scene nodes: two goal tangents per circle and two endpoints of four bitangents per pair.
pub const MAX_NODES: usize = 2 * MAX_CIRCLES + 8 * (MAX_CIRCLES * (MAX_CIRCLES - 1) / 2);

#[derive(Debug, Clone, Copy, Default)]
struct Circle {
    c: Point,
    rho: f32,
}

#[derive(Debug, Clone, Copy, Default)]
struct Node {
    circle: usize,
    angle: f32,
    /// Shortest length from this node to the target.
    dist: f32,
}

/// Geodesic distances to one scene's goal centre.
#[derive(Debug, Clone)]
pub struct Geodesic {
    circles: [Circle; MAX_CIRCLES],
    count: usize,
    target: Point,
    nodes: [Node; MAX_NODES],
    node_count: usize,
}

fn on_circle(c: &Circle, angle: f32) -> Point {
    Point::new(c.c.x + c.rho * angle.cos(), c.c.y + c.rho * angle.sin())
}

fn angle_of(c: &Circle, p: &Point) -> f32 {
    (p.y - c.c.y).atan2(p.x - c.c.x)
}

/// Shorter way round between two angles.
fn arc_angle(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

/// Whether segment `a`-`b` passes through the inside of `c` (touching is allowed).
fn blocks(c: &Circle, a: &Point, b: &Point) -> bool {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((c.c - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let closest = a + ab * t;
    (closest - c.c).norm() < c.rho * (1.0 - 1e-4)
}

/// The two tangent angles on `c` seen from `p` (outside it).
fn tangents(c: &Circle, p: &Point) -> Option<[f32; 2]> {
    let d = (p - c.c).norm();
    if d <= c.rho || c.rho <= 0.0 {
        return None;
    }
    let base = angle_of(c, p);
    let off = (c.rho / d).acos();
    Some([base + off, base - off])
}

impl Geodesic {
    /// The distance field of `scene`'s goal centre around its circles grown by `margin`.
    ///
    /// A circle is grown less where the goal centre lies within the margin, so the target
    /// is always outside every circle.
    pub fn new(scene: &Scene<2>, margin: f32) -> Self {
        let target = scene.goal.center;
        let mut circles = [Circle::default(); MAX_CIRCLES];
        let mut count = 0;
        for o in scene.obstacles.iter() {
            if let (Obstacle::Circle(d), true) = (o, count < MAX_CIRCLES) {
                let room = (target - d.center).norm() * (1.0 - 1e-3);
                let rho = (d.radius + margin.max(0.0)).min(room);
                if rho > 0.0 {
                    circles[count] = Circle { c: d.center, rho };
                    count += 1;
                }
            }
        }
        let mut g = Self {
            circles,
            count,
            target,
            nodes: [Node::default(); MAX_NODES],
            node_count: 0,
        };
        g.build();
        g
    }

    fn push(&mut self, circle: usize, angle: f32) {
        if self.node_count < MAX_NODES {
            self.nodes[self.node_count] = Node {
                circle,
                angle,
                dist: f32::INFINITY,
            };
            self.node_count += 1;
        }
    }

    fn visible(&self, a: &Point, b: &Point, skip: [usize; 2]) -> bool {
        (0..self.count)
            .filter(|i| !skip.contains(i))
            .all(|i| !blocks(&self.circles[i], a, b))
    }

    fn build(&mut self) {
        // Goal tangents, with their straight distance when nothing else is in the way.
        for i in 0..self.count {
            if let Some(ts) = tangents(&self.circles[i], &self.target) {
                for t in ts {
                    self.push(i, t);
                }
            }
        }
        for k in 0..self.node_count {
            let n = self.nodes[k];
            let q = on_circle(&self.circles[n.circle], n.angle);
            if self.visible(&q, &self.target, [n.circle, usize::MAX]) {
                self.nodes[k].dist = (q - self.target).norm();
            }
        }
        // Bitangents: (node on i, node on j, length), both directions.
        let mut links: [(usize, usize, f32); 8 * (MAX_CIRCLES * (MAX_CIRCLES - 1) / 2)] =
            [(0, 0, 0.0); 8 * (MAX_CIRCLES * (MAX_CIRCLES - 1) / 2)];
        let mut link_count = 0;
        for i in 0..self.count {
            for j in i + 1..self.count {
                let (a, b) = (self.circles[i], self.circles[j]);
                let d = (b.c - a.c).norm();
                if d <= 0.0 {
                    continue;
                }
                let base = (b.c.y - a.c.y).atan2(b.c.x - a.c.x);
                // Outer tangents keep both circles on one side, inner ones cross between.
                for (cos_phi, inner) in [((a.rho - b.rho) / d, false), ((a.rho + b.rho) / d, true)]
                {
                    if cos_phi.abs() >= 1.0 {
                        continue;
                    }
                    let phi = cos_phi.acos();
                    for s in [1.0f32, -1.0] {
                        let na = base + s * phi;
                        let nb = if inner { na + PI } else { na };
                        let pa = on_circle(&a, na);
                        let pb = on_circle(&b, nb);
                        if !self.visible(&pa, &pb, [i, j]) {
                            continue;
                        }
                        let (ka, kb) = (self.node_count, self.node_count + 1);
                        self.push(i, na);
                        self.push(j, nb);
                        if self.node_count == kb + 1 && link_count < links.len() {
                            links[link_count] = (ka, kb, (pa - pb).norm());
                            link_count += 1;
                        }
                    }
                }
            }
        }
        // Bellman-Ford to the target over arcs and bitangents.
        for _ in 0..self.node_count {
            let mut changed = false;
            for k in 0..self.node_count {
                let n = self.nodes[k];
                let rho = self.circles[n.circle].rho;
                let mut best = n.dist;
                for m in 0..self.node_count {
                    let o = self.nodes[m];
                    if m != k && o.circle == n.circle {
                        best = best.min(rho * arc_angle(n.angle, o.angle) + o.dist);
                    }
                }
                for &(a, b, len) in &links[..link_count] {
                    if a == k {
                        best = best.min(len + self.nodes[b].dist);
                    } else if b == k {
                        best = best.min(len + self.nodes[a].dist);
                    }
                }
                if best < self.nodes[k].dist {
                    self.nodes[k].dist = best;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// Length of the shortest path from `p` on circle `i` at `angle` to the target.
    fn via_circle(&self, i: usize, angle: f32) -> f32 {
        let rho = self.circles[i].rho;
        let q = on_circle(&self.circles[i], angle);
        // Circle `i` itself may be in the way: only its tangent points see past it.
        let mut best = if self.visible(&q, &self.target, [usize::MAX, usize::MAX]) {
            (q - self.target).norm()
        } else {
            f32::INFINITY
        };
        for n in &self.nodes[..self.node_count] {
            if n.circle == i {
                best = best.min(rho * arc_angle(angle, n.angle) + n.dist);
            }
        }
        best
    }

    /// Shortest-path length from `p` to the goal centre around the inflated circles.
    ///
    /// A point inside an inflated circle first moves radially out to its boundary. The
    /// straight distance is the answer whenever the graph finds nothing shorter than
    /// infinity (a degenerate scene).
    pub fn distance(&self, p: &Point) -> f32 {
        let straight = (p - self.target).norm();
        for i in 0..self.count {
            let c = &self.circles[i];
            let r = (p - c.c).norm();
            if r < c.rho {
                let angle = angle_of(c, p);
                let d = (c.rho - r) + self.via_circle(i, angle);
                return if d.is_finite() { d } else { straight };
            }
        }
        if self.visible(p, &self.target, [usize::MAX, usize::MAX]) {
            return straight;
        }
        let mut best = f32::INFINITY;
        for i in 0..self.count {
            let Some(ts) = tangents(&self.circles[i], p) else {
                continue;
            };
            for t in ts {
                let q = on_circle(&self.circles[i], t);
                if self.visible(p, &q, [i, usize::MAX]) {
                    best = best.min((p - q).norm() + self.via_circle(i, t));
                }
            }
        }
        if best.is_finite() {
            best
        } else {
            straight
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy_core::scene::{Bounds, Disk};

    fn scene(obstacles: [Point; 2], goal: Point) -> Scene<2> {
        let disk = |c: Point| Disk {
            center: c,
            radius: 2.0,
        };
        Scene {
            bounds: Bounds::default(),
            goal: disk(goal),
            obstacles: [
                Obstacle::Circle(disk(obstacles[0])),
                Obstacle::Circle(disk(obstacles[1])),
            ],
        }
    }

    #[test]
    fn free_lines_are_straight_and_a_blocked_one_wraps_the_circle() {
        let s = scene(
            [Point::new(0.0, 0.0), Point::new(30.0, 30.0)],
            Point::new(6.0, 0.0),
        );
        let g = Geodesic::new(&s, 0.0);
        // Above the obstacle: straight.
        let p = Point::new(-6.0, 5.0);
        assert!((g.distance(&p) - (p - s.goal.center).norm()).abs() < 1e-4);
        // Straight through the circle's centre: tangent, arc, tangent.
        let p = Point::new(-6.0, 0.0);
        let tangent = (36.0f32 - 4.0).sqrt();
        let arc = 2.0 * (PI - 2.0 * (2.0f32 / 6.0).acos());
        let want = 2.0 * tangent + arc;
        assert!(
            (g.distance(&p) - want).abs() < 1e-3,
            "{} vs {want}",
            g.distance(&p)
        );
    }

    #[test]
    fn the_distance_is_at_least_straight_and_continuous_along_a_line() {
        let s = scene(
            [Point::new(-3.5, 0.0), Point::new(3.5, 0.0)],
            Point::new(0.0, 7.0),
        );
        let g = Geodesic::new(&s, 0.75);
        let mut last = g.distance(&Point::new(-9.0, -8.0));
        for k in 1..=360 {
            let p = Point::new(-9.0 + 18.0 * k as f32 / 360.0, -8.0);
            let d = g.distance(&p);
            assert!(d + 1e-4 >= (p - s.goal.center).norm());
            assert!((d - last).abs() < 0.2, "jump at {p:?}: {last} -> {d}");
            last = d;
        }
        // Between the two obstacles, straight up to the goal.
        let p = Point::new(0.0, -3.0);
        assert!((g.distance(&p) - 10.0).abs() < 1e-4);
    }
}
