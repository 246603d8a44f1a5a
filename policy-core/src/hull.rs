//! Allocation-free 2-D convex hull (Andrew's monotone chain) and exact point-set diameter
//! (rotating calipers), used for the Wasserstein radius of Lemma 1.
//!
//! Both work in caller-provided scratch of [`hull_scratch_len`]`(N)` = `2N + 1` points:
//! `N` for a sorted copy of the input and `N + 1` for the hull stack, whose upper pass can
//! briefly hold one point more than the final hull. Orientation tests and distances are
//! evaluated in f64, where products of f32 differences are exact or nearly so, which keeps
//! the collinearity decisions stable. Cost: `O(N log N)` time, no heap.

/// Errors from the hull and diameter computations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum HullError {
    /// The point at this index has a NaN or infinite coordinate.
    NonFinite {
        /// Index into the input slice.
        index: usize,
    },
    /// The scratch buffer is shorter than [`hull_scratch_len`] of the input length.
    ScratchTooSmall {
        /// Required scratch length.
        required: usize,
        /// Provided scratch length.
        provided: usize,
    },
}

impl core::fmt::Display for HullError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { index } => write!(f, "point {index} is not finite"),
            Self::ScratchTooSmall { required, provided } => {
                write!(f, "hull scratch needs {required} points, got {provided}")
            }
        }
    }
}

impl core::error::Error for HullError {}

/// Scratch points needed for `n` input points: `2n + 1`, or 0 for an empty input.
pub const fn hull_scratch_len(n: usize) -> usize {
    if n == 0 {
        0
    } else {
        n.saturating_mul(2).saturating_add(1)
    }
}

/// Twice the signed area of `(o, a, b)`: positive for a counter-clockwise turn.
fn cross(o: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f64 {
    let (ox, oy) = (f64::from(o[0]), f64::from(o[1]));
    (f64::from(a[0]) - ox) * (f64::from(b[1]) - oy)
        - (f64::from(a[1]) - oy) * (f64::from(b[0]) - ox)
}

fn dist2(a: [f32; 2], b: [f32; 2]) -> f64 {
    let dx = f64::from(a[0]) - f64::from(b[0]);
    let dy = f64::from(a[1]) - f64::from(b[1]);
    dx * dx + dy * dy
}

/// Pushes `p` on the hull stack, reporting (instead of panicking) if the stack is full.
fn push(out: &mut [[f32; 2]], k: &mut usize, p: [f32; 2]) -> Result<(), HullError> {
    let provided = out.len();
    let slot = out.get_mut(*k).ok_or(HullError::ScratchTooSmall {
        required: provided + 1,
        provided,
    })?;
    *slot = p;
    *k += 1;
    Ok(())
}

/// Pops while the top two stack points and `p` fail to make a strict left turn.
fn pop_non_left(out: &[[f32; 2]], k: &mut usize, floor: usize, p: [f32; 2]) {
    while *k >= floor.max(2) {
        match (out.get(*k - 2), out.get(*k - 1)) {
            (Some(&a), Some(&b)) if cross(a, b, p) <= 0.0 => *k -= 1,
            _ => break,
        }
    }
}

/// Convex hull of `points`, written into `scratch` and returned as a sub-slice of it.
///
/// The hull is in counter-clockwise order starting at the lexicographically smallest
/// point, without repeated or collinear vertices: 0 points for an empty input, 1 if all
/// points coincide, 2 if they are collinear. `-0.0` is treated as `0.0`.
pub fn convex_hull<'s>(
    points: &[[f32; 2]],
    scratch: &'s mut [[f32; 2]],
) -> Result<&'s [[f32; 2]], HullError> {
    if let Some(index) = points
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(HullError::NonFinite { index });
    }
    let n = points.len();
    let required = hull_scratch_len(n);
    let provided = scratch.len();
    if provided < required {
        return Err(HullError::ScratchTooSmall { required, provided });
    }
    let Some((sorted, out)) = scratch.split_at_mut_checked(n) else {
        return Err(HullError::ScratchTooSmall { required, provided });
    };
    for (dst, p) in sorted.iter_mut().zip(points) {
        // Adding +0.0 turns -0.0 into +0.0 so equal points sort next to each other.
        *dst = [p[0] + 0.0, p[1] + 0.0];
    }
    sorted.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));

    // Remove duplicates in place; `m <= r < n` keeps both indices in range.
    let mut m = 0usize;
    let mut r = 0usize;
    while r < n {
        let cur = sorted[r];
        if m == 0 || sorted[m - 1] != cur {
            sorted[m] = cur;
            m += 1;
        }
        r += 1;
    }
    let sorted = sorted.get(..m).unwrap_or(&[]);

    let mut k = 0usize;
    if m <= 2 {
        for &p in sorted {
            push(out, &mut k, p)?;
        }
        return Ok(out.get(..k).unwrap_or(&[]));
    }
    for &p in sorted {
        pop_non_left(out, &mut k, 0, p);
        push(out, &mut k, p)?;
    }
    let lower_top = k + 1;
    for (i, &p) in sorted.iter().enumerate().rev().skip(1) {
        pop_non_left(out, &mut k, lower_top, p);
        // The first point closes the polygon; it is already at the bottom of the stack.
        if i == 0 {
            break;
        }
        push(out, &mut k, p)?;
    }
    Ok(out.get(..k).unwrap_or(&[]))
}

/// Diameter of a strictly convex CCW polygon by rotating calipers, in f64.
fn calipers_diameter2(h: &[[f32; 2]]) -> f64 {
    let k = h.len();
    match h {
        [] | [_] => return 0.0,
        [a, b] => return dist2(*a, *b),
        _ => {}
    }
    let at = |i: usize| h[i % k];
    let mut best = 0.0_f64;
    let mut j = 1usize;
    for i in 0..k {
        let (a, b) = (at(i), at(i + 1));
        // Advance to the vertex farthest from edge (a, b); bounded so it always ends.
        for _ in 0..k {
            if libm::fabs(cross(a, b, at(j + 1))) > libm::fabs(cross(a, b, at(j))) {
                j = (j + 1) % k;
            } else {
                break;
            }
        }
        // Checking j + 1 too covers the tie when an edge is parallel to (a, b).
        for c in [at(j), at(j + 1)] {
            best = best.max(dist2(a, c)).max(dist2(b, c));
        }
    }
    best
}

/// Exact diameter `max_{i,j} ||p_i - p_j||` of `points`; 0 for fewer than two points.
///
/// `scratch` must hold at least [`hull_scratch_len`]`(points.len())` points. The result
/// is `+inf` if the true diameter exceeds `f32::MAX`.
pub fn diameter(points: &[[f32; 2]], scratch: &mut [[f32; 2]]) -> Result<f32, HullError> {
    let hull = convex_hull(points, scratch)?;
    Ok(libm::sqrt(calipers_diameter2(hull)) as f32)
}

/// [`diameter`] with heap-allocated scratch.
#[cfg(feature = "alloc")]
pub fn diameter_vec(points: &[[f32; 2]]) -> Result<f32, HullError> {
    let mut scratch = alloc::vec![[0.0_f32; 2]; hull_scratch_len(points.len())];
    diameter(points, &mut scratch)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(points: &[[f32; 2]]) -> f32 {
        let mut best = 0.0_f64;
        for &a in points {
            for &b in points {
                best = best.max(dist2(a, b));
            }
        }
        libm::sqrt(best) as f32
    }

    fn diam(points: &[[f32; 2]]) -> Result<f32, HullError> {
        let mut scratch = [[0.0_f32; 2]; 256];
        diameter(points, &mut scratch)
    }

    #[test]
    fn small_and_degenerate_inputs() {
        assert_eq!(diam(&[]), Ok(0.0));
        assert_eq!(diam(&[[1.0, 2.0]]), Ok(0.0));
        assert_eq!(diam(&[[0.0, 0.0], [3.0, 4.0]]), Ok(5.0));
        assert_eq!(diam(&[[1.0, 1.0]; 7]), Ok(0.0));
        assert_eq!(diam(&[[0.0, -0.0], [-0.0, 0.0]]), Ok(0.0));
        let line: [[f32; 2]; 5] = [[2.0, 2.0], [0.0, 0.0], [4.0, 4.0], [1.0, 1.0], [3.0, 3.0]];
        let d = diam(&line).unwrap_or(0.0);
        assert!((d - 4.0 * core::f32::consts::SQRT_2).abs() < 1e-6);
        let mut scratch = [[0.0_f32; 2]; 11];
        let hull = convex_hull(&line, &mut scratch);
        assert_eq!(hull, Ok(&[[0.0_f32, 0.0], [4.0, 4.0]][..]));
    }

    #[test]
    fn errors() {
        assert_eq!(
            diam(&[[0.0, 0.0], [f32::NAN, 1.0]]),
            Err(HullError::NonFinite { index: 1 })
        );
        let mut small = [[0.0_f32; 2]; 6];
        assert_eq!(
            diameter(&[[0.0, 0.0]; 3], &mut small),
            Err(HullError::ScratchTooSmall {
                required: 7,
                provided: 6
            })
        );
        assert_eq!(diameter(&[], &mut []), Ok(0.0));
    }

    #[test]
    fn square_hull_and_diameter() {
        let pts = [
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [0.5, 0.5],
            [0.5, 0.0],
        ];
        let mut scratch = [[0.0_f32; 2]; 13];
        let hull = convex_hull(&pts, &mut scratch);
        assert_eq!(
            hull,
            Ok(&[[0.0_f32, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]][..])
        );
        assert_eq!(diam(&pts), Ok(core::f32::consts::SQRT_2));
    }

    #[test]
    fn points_on_a_circle_are_all_hull_vertices() {
        let mut pts = [[0.0_f32; 2]; 100];
        for (i, p) in pts.iter_mut().enumerate() {
            let t = i as f32 * core::f32::consts::TAU / 100.0;
            *p = [3.0 * libm::cosf(t), 3.0 * libm::sinf(t)];
        }
        let mut scratch = [[0.0_f32; 2]; 201];
        let hull_len = convex_hull(&pts, &mut scratch).map(<[_]>::len);
        assert_eq!(hull_len, Ok(100));
        let mut scratch = [[0.0_f32; 2]; 201];
        assert_eq!(diameter(&pts, &mut scratch), Ok(brute(&pts)));
    }

    #[test]
    fn grid_with_parallel_edges_matches_brute_force() {
        let mut pts = [[0.0_f32; 2]; 35];
        for (i, p) in pts.iter_mut().enumerate() {
            *p = [(i % 7) as f32, (i / 7) as f32 * 0.5];
        }
        assert_eq!(diam(&pts), Ok(brute(&pts)));
    }
}
