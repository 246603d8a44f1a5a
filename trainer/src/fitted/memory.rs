//! The target memory: the last few batches of computed targets, replayed for extra updates.
//!
//! Targets are the costly part of a fitted step (eight moves times the atoms of next states
//! per row, and the dual); a gradient update on rows that already have targets costs a
//! small fraction of that. The target network moves by `tau` a step, so a row's targets
//! stay close to what they would be now for a few steps, and more updates per computed
//! target fit the network closer to its targets.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::env::SimRng;
use policy_core::actions::MOVE_ACTIONS;

/// A ring of rows: training features and the eight moves' targets.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TargetMemory {
    width: usize,
    capacity: usize,
    features: Vec<f32>,
    targets: Vec<f32>,
    next: usize,
}

impl TargetMemory {
    /// An empty memory of `capacity` rows of `width` features.
    pub fn new(width: usize, capacity: usize) -> Self {
        Self {
            width,
            capacity,
            features: Vec::with_capacity(width * capacity),
            targets: Vec::with_capacity(MOVE_ACTIONS * capacity),
            next: 0,
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.targets.len() / MOVE_ACTIONS
    }

    /// Whether no row is held.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// Adds rows (`features` is `n x width`, `targets` `n x 8`), overwriting the oldest.
    pub fn push(&mut self, features: &[f32], targets: &[f32]) {
        if self.width == 0 || self.capacity == 0 {
            return;
        }
        let rows = features
            .chunks_exact(self.width)
            .zip(targets.chunks_exact(MOVE_ACTIONS));
        for (f, t) in rows {
            if self.len() < self.capacity {
                self.features.extend_from_slice(f);
                self.targets.extend_from_slice(t);
            } else {
                let i = self.next;
                self.features[i * self.width..(i + 1) * self.width].copy_from_slice(f);
                self.targets[i * MOVE_ACTIONS..(i + 1) * MOVE_ACTIONS].copy_from_slice(t);
            }
            self.next = (self.next + 1) % self.capacity;
        }
    }

    /// `count` rows drawn uniformly with replacement into `features` and `targets`
    /// (cleared first); nothing when the memory is empty.
    pub fn sample(
        &self,
        rng: &mut SimRng,
        count: usize,
        features: &mut Vec<f32>,
        targets: &mut Vec<f32>,
    ) {
        features.clear();
        targets.clear();
        let n = self.len();
        if n == 0 {
            return;
        }
        for _ in 0..count {
            let i = rng.random_range(0..n);
            features.extend_from_slice(&self.features[i * self.width..(i + 1) * self.width]);
            targets.extend_from_slice(&self.targets[i * MOVE_ACTIONS..(i + 1) * MOVE_ACTIONS]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::episode_rng;

    #[test]
    fn the_ring_keeps_the_newest_rows_and_samples_only_held_ones() {
        let mut m = TargetMemory::new(2, 3);
        let row = |k: f32| ([k, -k], [k; MOVE_ACTIONS]);
        for k in 0..5 {
            let (f, t) = row(k as f32);
            m.push(&f, &t);
        }
        assert_eq!(m.len(), 3);
        let mut rng = episode_rng(1, 0);
        let (mut f, mut t) = (Vec::new(), Vec::new());
        m.sample(&mut rng, 200, &mut f, &mut t);
        assert_eq!(f.len(), 400);
        let mut seen = [false; 5];
        for (fr, tr) in f.chunks_exact(2).zip(t.chunks_exact(MOVE_ACTIONS)) {
            assert_eq!(fr[1], -fr[0]);
            assert!(tr.iter().all(|&v| v == fr[0]));
            seen[fr[0] as usize] = true;
        }
        // Rows 0 and 1 were overwritten; 2, 3 and 4 are all drawn.
        assert_eq!(seen, [false, false, true, true, true]);
        let empty = TargetMemory::new(2, 3);
        empty.sample(&mut rng, 10, &mut f, &mut t);
        assert!(f.is_empty() && t.is_empty());
    }
}
