//! The node lattice of the oracle and its terminal-aware bilinear interpolation.
//!
//! Nodes sit at `lo + (i h, j h)` from the map's lower corner up to the first node at or
//! beyond `hi`, plus one **padding ring** of nodes outside the map. Padding nodes are
//! outside the bounds, hence terminal, and they guarantee that every free position has all
//! four corners of its cell inside the array, so the hot loop needs no special edge cases.
//!
//! # Interpolation near terminal cells
//!
//! Each node stores `(V, free)` with `V = 0, free = 0` for terminal nodes. The value at a
//! free position is the bilinear average over the **free corners only**, with their
//! weights renormalised: `sum_c w_c V_c / sum_c w_c free_c`. A terminal corner's stored 0
//! therefore never leaks into the value of a free position next to the goal (where it
//! would pull the value down) or next to an obstacle (where it would pull it up). Whether
//! the *successor* itself is terminal is decided exactly, by `Scene::classify` at the
//! continuous successor, not by interpolation. If all four corners are terminal (only
//! possible in slivers between two terminal sets, since a cell with four corners inside
//! one convex set lies inside it) the value is 0.

use super::OracleError;
use policy_core::actions::MOVE_ACTIONS;
use policy_core::scene::{Bounds, Point};

/// Bytes of solver memory the grid may use (about 5 million nodes at 64 samples).
pub const MAX_GRID_BYTES: u64 = 512 << 20;

/// A regular lattice over the map with a padding ring of terminal nodes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Grid {
    /// Position of node `(0, 0)`: one spacing below and left of the map's lower corner.
    pub origin: Point,
    /// Spacing `h`.
    pub spacing: f32,
    /// Nodes along x, padding included.
    pub nx: usize,
    /// Nodes along y, padding included.
    pub ny: usize,
}

/// Nodes covering `[lo, hi]` with spacing `h`, plus the two padding nodes; `None` if huge.
fn axis_nodes(lo: f32, hi: f32, h: f32) -> Option<usize> {
    // The small slack keeps an exact multiple (20 / 0.1 = 200.000003 in f32) from getting
    // an extra column beyond `hi`.
    let cells = ((f64::from(hi) - f64::from(lo)) / f64::from(h) - 1e-3).ceil();
    (cells.is_finite() && cells < 1e7).then(|| cells.max(0.0) as usize + 1 + 2)
}

impl Grid {
    /// The lattice for `bounds` at spacing `h`; errors if `h` is not positive or the grid
    /// is absurdly large (the memory cap itself is checked by [`Grid::check_memory`]).
    pub fn new(bounds: &Bounds, h: f32) -> Result<Self, OracleError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(OracleError::InvalidConfig {
                name: "grid",
                reason: format!("spacing {h} must be > 0"),
            });
        }
        let too_large = |nodes| OracleError::GridTooLarge {
            nodes,
            bytes: u64::MAX,
            limit: MAX_GRID_BYTES,
        };
        let nx = axis_nodes(bounds.lo.x, bounds.hi.x, h).ok_or(too_large(usize::MAX))?;
        let ny = axis_nodes(bounds.lo.y, bounds.hi.y, h).ok_or(too_large(usize::MAX))?;
        Ok(Self {
            origin: Point::new(bounds.lo.x - h, bounds.lo.y - h),
            spacing: h,
            nx,
            ny,
        })
    }

    /// Total number of nodes, padding included.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Whether the grid has no nodes (never true for a grid from [`Grid::new`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Array index of node `(i, j)` (row-major, rows along y).
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }

    /// Position of node `(i, j)`, computed in f64 so that far nodes do not drift.
    pub fn node(&self, i: usize, j: usize) -> Point {
        let h = f64::from(self.spacing);
        Point::new(
            (f64::from(self.origin.x) + i as f64 * h) as f32,
            (f64::from(self.origin.y) + j as f64 * h) as f32,
        )
    }

    /// Continuous grid coordinates of `p` (node `(i, j)` is at `(i, j)`).
    pub fn coords(&self, p: &Point) -> [f32; 2] {
        [
            (p.x - self.origin.x) / self.spacing,
            (p.y - self.origin.y) / self.spacing,
        ]
    }

    /// The node nearest to `p`, or `None` if `p` is not over the grid.
    pub fn nearest(&self, p: &Point) -> Option<(usize, usize)> {
        let [gx, gy] = self.coords(p);
        let (i, j) = ((gx + 0.5).floor(), (gy + 0.5).floor());
        let inside = |v: f32, n: usize| v >= 0.0 && v < n as f32;
        (inside(i, self.nx) && inside(j, self.ny)).then_some((i as usize, j as usize))
    }

    /// Lower-left corner `(i, j)` of the cell holding grid coordinates `(gx, gy)` and the
    /// fractions inside it, clamped into the array.
    pub fn cell(&self, gx: f32, gy: f32) -> (usize, usize, f32, f32) {
        // `as usize` saturates negatives and NaN to 0; the padding ring makes truncation
        // equal floor for every free position.
        let i = (gx as usize).min(self.nx.saturating_sub(2));
        let j = (gy as usize).min(self.ny.saturating_sub(2));
        let tx = (gx - i as f32).clamp(0.0, 1.0);
        let ty = (gy - j as f32).clamp(0.0, 1.0);
        (i, j, tx, ty)
    }

    /// Solver bytes for `samples` noise samples: node values, per-action expected rewards,
    /// per-action successor bit masks and the argmax table.
    pub fn solver_bytes(&self, samples: usize) -> u64 {
        let words = samples.div_ceil(64) as u64;
        let per_node = 2 * 8 + MOVE_ACTIONS as u64 * (4 + 8 * words) + 1;
        (self.len() as u64).saturating_mul(per_node)
    }

    /// Errors with [`OracleError::GridTooLarge`] above [`MAX_GRID_BYTES`].
    pub fn check_memory(&self, samples: usize) -> Result<(), OracleError> {
        let bytes = self.solver_bytes(samples);
        if bytes > MAX_GRID_BYTES {
            return Err(OracleError::GridTooLarge {
                nodes: self.len(),
                bytes,
                limit: MAX_GRID_BYTES,
            });
        }
        Ok(())
    }

    /// Terminal-aware bilinear interpolation of `cells[n] = (V, free)` at grid
    /// coordinates `(gx, gy)` (see the module docs).
    #[inline]
    pub fn interpolate(&self, cells: &[[f32; 2]], gx: f32, gy: f32) -> f32 {
        let (i, j, tx, ty) = self.cell(gx, gy);
        let b = self.index(i, j);
        let (Some(c00), Some(c10), Some(c01), Some(c11)) = (
            cells.get(b),
            cells.get(b + 1),
            cells.get(b + self.nx),
            cells.get(b + self.nx + 1),
        ) else {
            return 0.0;
        };
        let (sx, sy) = (1.0 - tx, 1.0 - ty);
        let w = [sx * sy, tx * sy, sx * ty, tx * ty];
        let num = w[0] * c00[0] + w[1] * c10[0] + w[2] * c01[0] + w[3] * c11[0];
        let den = w[0] * c00[1] + w[1] * c10[1] + w[2] * c01[1] + w[3] * c11[1];
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }
}
