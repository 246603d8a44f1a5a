//! The nominal next-state distribution as weighted noise atoms, and its k-means compression.
//!
//! # Why compressing keeps the robust bound valid
//! Let `P_hat` be the empirical law of the N samples and `Q` the law of K k-means centroids,
//! each weighted by its cluster's share. Moving every sample to its centroid is one coupling of
//! `P_hat` and `Q`, so `W1(P_hat, Q) <= c := (1/N) sum_i ||w_i - centroid(i)||`. For any law `P`
//! with `W1(P, P_hat) <= eps` the triangle inequality gives `W1(P, Q) <= eps + c`. Hence the
//! ball of radius `eps + c` around `Q` contains the ball of radius `eps` around `P_hat`, and the
//! Lipschitz lower bound computed around `Q` with radius `eps + c`,
//! `E_Q[h] - (eps + c) L_h`, is still a lower bound of the robust value around `P_hat`: the
//! target can only get more conservative, never less.

use rand::RngExt;

use crate::env::SimRng;

/// Weighted noise atoms: the support of the nominal next-state distribution's noise part.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseAtoms {
    /// Atom positions.
    pub points: Vec<[f32; 2]>,
    /// Probabilities, summing to 1.
    pub weights: Vec<f32>,
    /// Upper bound on `W1` between these atoms and the samples they stand for.
    pub transport: f32,
}

impl NoiseAtoms {
    /// Every sample as an atom of weight `1/N` (the paper's empirical distribution).
    pub fn uniform(samples: &[[f32; 2]]) -> Self {
        let w = 1.0 / samples.len().max(1) as f32;
        Self {
            points: samples.to_vec(),
            weights: vec![w; samples.len()],
            transport: 0.0,
        }
    }

    /// K-means (k-means++ seeding, Lloyd iterations) into at most `k` weighted atoms.
    pub fn kmeans(samples: &[[f32; 2]], k: usize, rng: &mut SimRng) -> Self {
        let n = samples.len();
        if k >= n || n == 0 {
            return Self::uniform(samples);
        }
        let dist2 = |a: &[f32; 2], b: &[f32; 2]| {
            let (dx, dy) = ((a[0] - b[0]) as f64, (a[1] - b[1]) as f64);
            dx * dx + dy * dy
        };
        // k-means++ seeding.
        let mut centers: Vec<[f32; 2]> = vec![samples[rng.random_range(0..n)]];
        let mut best: Vec<f64> = samples.iter().map(|s| dist2(s, &centers[0])).collect();
        while centers.len() < k {
            let total: f64 = best.iter().sum();
            let next = if total > 0.0 {
                let mut r = rng.random::<f64>() * total;
                let mut pick = n - 1;
                for (i, d) in best.iter().enumerate() {
                    r -= d;
                    if r <= 0.0 {
                        pick = i;
                        break;
                    }
                }
                pick
            } else {
                rng.random_range(0..n)
            };
            centers.push(samples[next]);
            let c = centers[centers.len() - 1];
            for (b, s) in best.iter_mut().zip(samples) {
                *b = b.min(dist2(s, &c));
            }
        }
        let mut assign = vec![0usize; n];
        for _ in 0..50 {
            let mut changed = false;
            for (a, s) in assign.iter_mut().zip(samples) {
                let (mut bi, mut bd) = (0, f64::INFINITY);
                for (ci, c) in centers.iter().enumerate() {
                    let d = dist2(s, c);
                    if d < bd {
                        bd = d;
                        bi = ci;
                    }
                }
                changed |= *a != bi;
                *a = bi;
            }
            let mut sums = vec![[0.0f64; 3]; k];
            for (a, s) in assign.iter().zip(samples) {
                sums[*a][0] += s[0] as f64;
                sums[*a][1] += s[1] as f64;
                sums[*a][2] += 1.0;
            }
            for (c, s) in centers.iter_mut().zip(&sums) {
                if s[2] > 0.0 {
                    *c = [(s[0] / s[2]) as f32, (s[1] / s[2]) as f32];
                }
            }
            if !changed {
                break;
            }
        }
        let mut counts = vec![0usize; k];
        let mut cost = 0.0f64;
        for (a, s) in assign.iter().zip(samples) {
            counts[*a] += 1;
            cost += dist2(s, &centers[*a]).sqrt();
        }
        let mut points = Vec::with_capacity(k);
        let mut weights = Vec::with_capacity(k);
        for (c, &m) in centers.iter().zip(&counts) {
            if m > 0 {
                points.push(*c);
                weights.push(m as f32 / n as f32);
            }
        }
        Self {
            points,
            weights,
            // Rounded up a hair so f32 rounding cannot make the bound smaller than the truth.
            transport: (cost / n as f64 * (1.0 + 1e-6)) as f32,
        }
    }

    /// An unbiased Monte Carlo subsample of `k` atoms (with replacement, equal weights).
    pub fn subsample_into(&self, k: usize, rng: &mut SimRng, out: &mut NoiseAtoms) {
        out.points.clear();
        out.weights.clear();
        let k = k.max(1);
        for _ in 0..k {
            // Weighted pick so that subsampling compressed atoms stays unbiased too.
            let mut r = rng.random::<f32>();
            let mut pick = self.points.len() - 1;
            for (i, w) in self.weights.iter().enumerate() {
                r -= w;
                if r <= 0.0 {
                    pick = i;
                    break;
                }
            }
            out.points.push(self.points[pick]);
            out.weights.push(1.0 / k as f32);
        }
        out.transport = self.transport;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn kmeans_weights_sum_to_one_and_transport_bounds_w1() {
        let mut rng = SimRng::seed_from_u64(3);
        let samples: Vec<[f32; 2]> = (0..2000)
            .map(|_| [rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5])
            .collect();
        let atoms = NoiseAtoms::kmeans(&samples, 16, &mut rng);
        assert!(atoms.points.len() <= 16);
        let total: f32 = atoms.weights.iter().sum();
        assert!((total - 1.0).abs() < 1e-4);
        // 16 cells of a unit square: mean distance to the centroid is about 0.1.
        assert!(
            atoms.transport > 0.02 && atoms.transport < 0.2,
            "{}",
            atoms.transport
        );
        // The atoms' mean equals the samples' mean (each centroid is its cluster's mean).
        let mean = |pts: &[[f32; 2]], w: &[f32]| {
            pts.iter().zip(w).fold([0.0f64; 2], |m, (p, &w)| {
                [m[0] + (p[0] * w) as f64, m[1] + (p[1] * w) as f64]
            })
        };
        let m1 = mean(&samples, &vec![1.0 / 2000.0; 2000]);
        let m2 = mean(&atoms.points, &atoms.weights);
        assert!((m1[0] - m2[0]).abs() < 1e-4 && (m1[1] - m2[1]).abs() < 1e-4);
    }

    #[test]
    fn more_atoms_than_samples_keeps_the_samples() {
        let mut rng = SimRng::seed_from_u64(1);
        let samples = vec![[0.0, 0.0], [1.0, 1.0]];
        let atoms = NoiseAtoms::kmeans(&samples, 5, &mut rng);
        assert_eq!(atoms.points, samples);
        assert_eq!(atoms.transport, 0.0);
    }
}
