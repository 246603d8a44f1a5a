//! The naive bound: product of layer spectral norms (ReLU is 1-Lipschitz).
//!
//! For output a, `K_a <= ||W_L[a,:]||_2 * prod_{l<L} ||W_l||_2` with the first layer
//! restricted to the chosen input columns. Spectral norms are computed exactly (not by
//! power iteration, which would under-estimate): `sigma_max(W)^2` is the largest
//! eigenvalue of the smaller Gram matrix `W^T W` or `W W^T`, via nalgebra's symmetric
//! eigen-solver in f64.

use super::{first_layer_cols, LayerWeights};
use nalgebra::DMatrix;

/// Relative inflation covering the f64 rounding of the Gram product and eigen-solver
/// (both ~n * 1e-16 relative for these sizes), so the result stays an upper bound.
const SAFETY: f64 = 1e-9;

/// Largest singular value of `w` (slightly inflated to stay an upper bound).
pub fn spectral_norm(w: &DMatrix<f64>) -> f64 {
    if w.is_empty() {
        return 0.0;
    }
    let gram = if w.nrows() >= w.ncols() {
        w.transpose() * w
    } else {
        w * w.transpose()
    };
    let lmax = gram
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0, f64::max);
    (lmax * (1.0 + SAFETY)).sqrt()
}

/// Spectral norms of the first layer restricted to `cols` and of every later layer
/// except the last (whose rows are handled per action).
pub(crate) fn hidden_norms(layers: &[LayerWeights<'_>], cols: &[usize]) -> Vec<f64> {
    let n = layers.len();
    let mut out = Vec::with_capacity(n.saturating_sub(1));
    for (i, l) in layers.iter().enumerate().take(n - 1) {
        let m = if i == 0 {
            first_layer_cols(l, cols)
        } else {
            l.to_matrix()
        };
        out.push(spectral_norm(&m));
    }
    out
}

/// Per-action naive bounds over input columns `cols` (layers already validated).
pub fn per_action(layers: &[LayerWeights<'_>], cols: &[usize]) -> Vec<f64> {
    let last = &layers[layers.len() - 1];
    if layers.len() == 1 {
        // A single linear layer: the gradient of output a is W[a, cols], so the row norm
        // over the selected columns is exact.
        return (0..last.rows)
            .map(|a| {
                let row = &last.w[a * last.cols..(a + 1) * last.cols];
                cols.iter()
                    .map(|&c| f64::from(row[c]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
    }
    let prod: f64 = hidden_norms(layers, cols).iter().product();
    (0..last.rows)
        .map(|a| {
            let row = &last.w[a * last.cols..(a + 1) * last.cols];
            row.iter()
                .map(|&x| f64::from(x).powi(2))
                .sum::<f64>()
                .sqrt()
                * prod
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_norm_of_known_matrices() {
        let d = DMatrix::from_row_slice(2, 3, &[3.0, 0.0, 0.0, 0.0, -4.0, 0.0]);
        assert!((spectral_norm(&d) - 4.0).abs() < 1e-8);
        // Rank one: sigma = |u| |v|.
        let r = DMatrix::from_fn(4, 5, |i, j| (i as f64 + 1.0) * (j as f64 - 2.0));
        let want = (1.0f64 + 4.0 + 9.0 + 16.0).sqrt() * (4.0f64 + 1.0 + 0.0 + 1.0 + 4.0).sqrt();
        let got = spectral_norm(&r);
        assert!(got >= want && got - want < 1e-7 * want);
    }
}
