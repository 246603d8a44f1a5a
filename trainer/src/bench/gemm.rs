//! `wdrq bench`'s GEMM figures: the machine's single-thread sgemm rate through the trainer's
//! one GEMM wrapper, on a large square product and on each product a training step makes, so
//! that the training figures can be stated as a fraction of a measured ceiling.

use std::time::Instant;

use serde::Serialize;

use crate::nn::{gemm, DEFAULT_SIZES};

/// Rate of one product shape.
#[derive(Debug, Serialize)]
pub struct GemmFigure {
    /// What the trainer uses it for, e.g. `forward 32 x 150 -> 150`.
    pub what: String,
    /// `(m, k, n)` of `C (m x n) = A (m x k) B (k x n)`.
    pub mkn: (usize, usize, usize),
    /// Best of five timed runs, in GFLOP/s (2 m k n flops a product).
    pub gflops: f64,
}

/// The GEMM section of the report.
#[derive(Debug, Serialize)]
pub struct GemmReport {
    /// The square product's rate: the ceiling the training figures are compared with.
    pub peak_gflops: f64,
    /// The square product's size.
    pub peak_size: usize,
    /// The trainer's own products.
    pub shapes: Vec<GemmFigure>,
}

/// FLOPs of one forward row of the paper network (`2 * sum in * out`).
pub fn forward_row_flops() -> f64 {
    2.0 * DEFAULT_SIZES
        .windows(2)
        .map(|w| (w[0] * w[1]) as f64)
        .sum::<f64>()
}

/// FLOPs of one DQN gradient step of `batch` rows with Double DQN: online, target and
/// double-Q forward passes, then the weight gradients of every layer and the input
/// gradients of all but the first (the one action's forward pass is left out: a single row).
pub fn dqn_step_flops(batch: usize) -> f64 {
    let layers: Vec<(usize, usize)> = DEFAULT_SIZES.windows(2).map(|w| (w[0], w[1])).collect();
    let rows = batch as f64;
    let weights = layers.iter().map(|&(i, o)| (i * o) as f64).sum::<f64>();
    let back_inputs = layers[1..]
        .iter()
        .map(|&(i, o)| (i * o) as f64)
        .sum::<f64>();
    3.0 * rows * forward_row_flops() + 2.0 * rows * weights + 2.0 * rows * back_inputs
}

/// Deterministic values in [-0.5, 0.5).
fn filled(len: usize, seed: u32) -> Vec<f32> {
    let mut x = seed;
    (0..len)
        .map(|_| {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (x >> 8) as f32 / 16_777_216.0 - 0.5
        })
        .collect()
}

/// Strides of one product: `(rsa, csa, rsb, csb, beta)`, C row-major.
type Layout = (usize, usize, usize, usize, f32);

/// Best GFLOP/s of five runs of about `budget` seconds each.
fn rate((m, k, n): (usize, usize, usize), layout: Layout, budget: f64) -> f64 {
    let (rsa, csa, rsb, csb, beta) = layout;
    let a = filled(m * k, 1);
    let b = filled(k * n, 2);
    let mut c = vec![0.0f32; m * n];
    let flops = 2.0 * (m * k * n) as f64;
    let mut product = || {
        gemm(
            (m, k, n),
            1.0,
            (&a, rsa, csa),
            (&b, rsb, csb),
            beta,
            (&mut c, n, 1),
        )
    };
    product();
    let mut best = 0.0f64;
    for _ in 0..5 {
        let mut reps = 1usize;
        loop {
            let started = Instant::now();
            for _ in 0..reps {
                product();
            }
            let seconds = started.elapsed().as_secs_f64();
            if seconds >= budget || reps >= 1 << 24 {
                best = best.max(flops * reps as f64 / seconds.max(1e-9) / 1e9);
                break;
            }
            reps *= 2;
        }
    }
    best
}

/// Measures the square product and the trainer's layer products (forward `X W^T`, weight
/// gradient `D^T X`, input gradient `D W`) at the batch sizes it uses, on this thread.
pub fn measure(scale: f64) -> GemmReport {
    measure_with(1024, &[32, 2048], 10_000, (0.05 * scale).clamp(0.005, 5.0))
}

/// [`measure`] with the square size, the batch sizes, the DR-target rows and the time budget
/// of a timed run given.
fn measure_with(size: usize, batches: &[usize], dr_rows: usize, budget: f64) -> GemmReport {
    let peak = rate((size, size, size), (size, 1, size, 1, 0.0), budget);
    let mut shapes = Vec::new();
    for &rows in batches {
        for w in DEFAULT_SIZES.windows(2) {
            let (ni, no) = (w[0], w[1]);
            let calls: [(&str, (usize, usize, usize), Layout); 3] = [
                ("forward", (rows, ni, no), (ni, 1, 1, ni, 0.0)),
                ("weight gradient", (no, rows, ni), (1, no, ni, 1, 1.0)),
                ("input gradient", (rows, no, ni), (no, 1, ni, 1, 0.0)),
            ];
            for (what, mkn, layout) in calls {
                shapes.push(GemmFigure {
                    what: format!("{what}, {rows} rows, {ni} -> {no}"),
                    mkn,
                    gflops: rate(mkn, layout, budget),
                });
            }
        }
    }
    for w in DEFAULT_SIZES.windows(2) {
        let mkn = (dr_rows, w[0], w[1]);
        shapes.push(GemmFigure {
            what: format!("DR target forward, {dr_rows} rows, {} -> {}", w[0], w[1]),
            mkn,
            gflops: rate(mkn, (w[0], 1, 1, w[0], 0.0), budget),
        });
    }
    GemmReport {
        peak_gflops: peak,
        peak_size: size,
        shapes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flop_counts_of_the_paper_network() {
        assert_eq!(forward_row_flops(), 50_100.0);
        // 3 x 32 forward rows, 32 rows of weight gradients, input gradients of two layers.
        let want = 96.0 * 50_100.0 + 64.0 * 25_050.0 + 64.0 * (22_500.0 + 1_350.0);
        assert_eq!(dqn_step_flops(32), want);
    }

    #[test]
    fn every_trainer_product_is_measured_with_a_positive_rate() {
        let report = measure_with(48, &[4, 7], 16, 0.0);
        assert!(report.peak_gflops > 0.0);
        assert_eq!(report.shapes.len(), 2 * 3 * 3 + 3);
        assert_eq!(report.shapes[4].mkn, (150, 4, 150)); // weight gradient of 150 -> 150
        assert!(report
            .shapes
            .iter()
            .all(|s| s.gflops > 0.0 && s.gflops.is_finite()));
    }
}
