//! Array-based sum and min segment trees over a fixed number of slots.
//!
//! Leaves are padded to a power of two and stored at `nodes[leaves + i]`; node `j` has
//! children `2j` and `2j + 1`. Every update recomputes each ancestor as the sum (or min)
//! of its two children instead of adding a delta, so no rounding drift accumulates over
//! millions of updates; sums are kept in f64 for precise prefix-sum sampling.

use super::ReplayError;

/// Sum tree: O(log n) point updates, O(1) total, O(log n) prefix-sum search.
#[derive(Clone, Debug)]
pub struct SumTree {
    capacity: usize,
    leaves: usize,
    nodes: Vec<f64>,
}

impl SumTree {
    /// A tree of `capacity` slots, all zero.
    pub fn new(capacity: usize) -> Result<Self, ReplayError> {
        if capacity == 0 {
            return Err(ReplayError::Config("sum tree capacity must be > 0".into()));
        }
        let leaves = capacity.next_power_of_two();
        Ok(SumTree {
            capacity,
            leaves,
            nodes: vec![0.0; 2 * leaves],
        })
    }

    /// Number of slots.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sum of all slot values.
    pub fn total(&self) -> f64 {
        self.nodes[1]
    }

    /// Value of slot `i` (0 for out-of-range slots).
    pub fn get(&self, i: usize) -> f64 {
        if i < self.capacity {
            self.nodes[self.leaves + i]
        } else {
            0.0
        }
    }

    /// Sets slot `i` to `value` (finite, >= 0) and updates its ancestors.
    pub fn set(&mut self, i: usize, value: f64) -> Result<(), ReplayError> {
        if i >= self.capacity {
            return Err(ReplayError::Index(i));
        }
        if !(value.is_finite() && value >= 0.0) {
            return Err(ReplayError::Priority(value));
        }
        let mut j = self.leaves + i;
        self.nodes[j] = value;
        while j > 1 {
            j /= 2;
            self.nodes[j] = self.nodes[2 * j] + self.nodes[2 * j + 1];
        }
        Ok(())
    }

    /// The slot `i` whose cumulative range `[prefix(i), prefix(i) + v_i)` contains `u`.
    ///
    /// `u` is clamped into `[0, total)`; zero-valued slots are never returned. Returns
    /// `None` only when the total is zero.
    pub fn find_prefix(&self, u: f64) -> Option<usize> {
        if self.total() <= 0.0 {
            return None;
        }
        let mut u = u.max(0.0);
        let mut j = 1;
        while j < self.leaves {
            let (left, right) = (self.nodes[2 * j], self.nodes[2 * j + 1]);
            // Going left when the right subtree is empty also absorbs u >= total from
            // rounding, so the search never ends on a zero-priority leaf.
            if u < left || right <= 0.0 {
                j *= 2;
            } else {
                u -= left;
                j = 2 * j + 1;
            }
        }
        Some(j - self.leaves)
    }

    /// Recomputes all internal nodes from the leaves.
    pub fn rebuild(&mut self) {
        for j in (1..self.leaves).rev() {
            self.nodes[j] = self.nodes[2 * j] + self.nodes[2 * j + 1];
        }
    }

    /// Largest absolute difference between any internal node and the sum of its children.
    pub fn max_invariant_error(&self) -> f64 {
        (1..self.leaves)
            .map(|j| (self.nodes[j] - self.nodes[2 * j] - self.nodes[2 * j + 1]).abs())
            .fold(0.0, f64::max)
    }
}

/// Min tree: O(log n) point updates and O(1) minimum over all slots (empty = +inf).
#[derive(Clone, Debug)]
pub struct MinTree {
    capacity: usize,
    leaves: usize,
    nodes: Vec<f64>,
}

impl MinTree {
    /// A tree of `capacity` slots, all empty (+inf).
    pub fn new(capacity: usize) -> Result<Self, ReplayError> {
        if capacity == 0 {
            return Err(ReplayError::Config("min tree capacity must be > 0".into()));
        }
        let leaves = capacity.next_power_of_two();
        Ok(MinTree {
            capacity,
            leaves,
            nodes: vec![f64::INFINITY; 2 * leaves],
        })
    }

    /// Minimum over all slots (+inf if none is set).
    pub fn min(&self) -> f64 {
        self.nodes[1]
    }

    /// Sets slot `i` to `value` and updates its ancestors.
    pub fn set(&mut self, i: usize, value: f64) -> Result<(), ReplayError> {
        if i >= self.capacity {
            return Err(ReplayError::Index(i));
        }
        if value.is_nan() {
            return Err(ReplayError::Priority(value));
        }
        let mut j = self.leaves + i;
        self.nodes[j] = value;
        while j > 1 {
            j /= 2;
            self.nodes[j] = self.nodes[2 * j].min(self.nodes[2 * j + 1]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_search_maps_ranges_to_slots() {
        let mut t = SumTree::new(5).unwrap();
        for (i, v) in [1.0, 0.0, 2.0, 3.0, 4.0].iter().enumerate() {
            t.set(i, *v).unwrap();
        }
        assert_eq!(t.total(), 10.0);
        let cases = [
            (0.0, 0),
            (0.99, 0),
            (1.0, 2),
            (2.9, 2),
            (3.0, 3),
            (5.99, 3),
            (6.0, 4),
        ];
        for (u, want) in cases {
            assert_eq!(t.find_prefix(u), Some(want), "u = {u}");
        }
        // Past the end clamps to the last non-zero slot, never to padding.
        assert_eq!(t.find_prefix(1e9), Some(4));
        assert_eq!(t.find_prefix(-1.0), Some(0));
        assert_eq!(t.set(5, 1.0), Err(ReplayError::Index(5)));
        assert_eq!(t.set(0, -1.0), Err(ReplayError::Priority(-1.0)));
        assert!(matches!(t.set(0, f64::NAN), Err(ReplayError::Priority(p)) if p.is_nan()));
        let empty = SumTree::new(3).unwrap();
        assert_eq!(empty.find_prefix(0.5), None);
        assert!(matches!(
            SumTree::new(0),
            Err(ReplayError::Config(m)) if m.contains("capacity must be > 0")
        ));
    }

    #[test]
    fn min_tree_tracks_minimum() {
        let mut m = MinTree::new(6).unwrap();
        assert_eq!(m.min(), f64::INFINITY);
        m.set(3, 2.0).unwrap();
        m.set(5, 0.5).unwrap();
        assert_eq!(m.min(), 0.5);
        m.set(5, 7.0).unwrap();
        assert_eq!(m.min(), 2.0);
    }

    #[test]
    fn capacity_one_works() {
        let mut t = SumTree::new(1).unwrap();
        t.set(0, 2.5).unwrap();
        assert_eq!((t.total(), t.find_prefix(1.0)), (2.5, Some(0)));
        let mut m = MinTree::new(1).unwrap();
        m.set(0, 2.5).unwrap();
        assert_eq!(m.min(), 2.5);
    }
}
