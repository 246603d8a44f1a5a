//! LipSDP-Layer (Fazlyab et al. 2019, Theorem 2) for ReLU nets with two hidden layers,
//! solved in closed form up to a 2-D convex search, in pure Rust.
//!
//! # The LMI
//! For `f(x) = c^T relu(W2 relu(W1 x + b1) + b2)` (c = row a of the last layer) and ReLU
//! slope bounds `alpha = 0, beta = 1`, every difference pair satisfies the quadratic
//! constraints `2 dv^T T dphi - 2 dphi^T T dphi >= 0` with `T = diag(t1 I, t2 I)`.
//! With `z = (dx0, dx1, dx2)` Theorem 2 reads `M(rho, t1, t2) <= 0` where
//!
//! ```text
//!     [ -rho I     t1 W1^T      0            ]
//! M = [  t1 W1    -2 t1 I       t2 W2^T      ]
//!     [  0         t2 W2       -2 t2 I + cc^T ]
//! ```
//!
//! and then `L_a = sqrt(rho)`. The LMI is linear in `(rho, t1, t2)`, so the smallest
//! feasible `rho*(t1, t2)` is a convex function of `(t1, t2)`.
//!
//! # Closed form for fixed multipliers
//! Schur complement on the `-rho I` block: with `N` the lower-right 2x2 block,
//! `M <= 0` iff `-N > 0` and `rho >= lambda_max(G^T (-N)^-1 G)`, `G = [t1 W1; 0]`.
//! Eliminating the middle block of `-N` gives
//!
//! ```text
//! rho*(t) = lambda_max( t1/2 W1^T W1 + t2^2/4 U^T S^-1 U ),  U = W2 W1,
//! S = 2 t2 I - cc^T - t2^2/(2 t1) W2 W2^T   (must be > 0).
//! ```
//!
//! With the eigen-decomposition `W2 W2^T = Q diag(lambda) Q^T` (done once per network),
//! `S = Q (D - c~ c~^T) Q^T` with `D = diag(2 t2 - t2^2 lambda_i / (2 t1))`, `c~ = Q^T c`,
//! which Sherman-Morrison inverts in O(n): `S > 0` iff `D > 0` and `s = c~^T D^-1 c~ < 1`,
//! and `U^T S^-1 U = U~^T D^-1 U~ + g g^T / (1 - s)` with `U~ = Q^T U`, `g = U~^T D^-1 c~`.
//! So each evaluation costs O(n2 * n0^2) with n0 the number of selected input columns.
//!
//! # Search and verification
//! Writing `t2 = 4 t1 tau / lambda_max` (tau in (0,1) makes `D > 0`), feasibility is
//! `phi(tau) = sum_i c~_i^2 / (tau (1 - tau lambda_i/lambda_max)) < 8 t1 / lambda_max`,
//! with `phi` convex, so `t1 > t1_min = lambda_max min(phi) / 8` and the feasible taus form
//! an interval found by bisection. The minimisation is a nested golden-section search
//! (outer over `log(t1/t1_min - 1)`, inner over tau), exact for convex objectives.
//! The point that reproduces the naive spectral-norm product is always a candidate, so
//! the result never exceeds the naive bound. Finally the full LMI is assembled and its
//! largest eigenvalue `mu` computed; since ReLU is 1-Lipschitz, `M <= mu I` implies
//! `L^2 <= rho + max(mu, 0) (1 + s1^2 + s1^2 s2^2)` (s_l = ||W_l||), which is reported,
//! so rounding in the search can never make the bound invalid.

use super::naive::spectral_norm;
use super::{first_layer_cols, validate, LayerWeights, LipschitzError};
use nalgebra::DMatrix;
use rayon::prelude::*;

/// LipSDP-Layer result for every output.
#[derive(Clone, Debug, PartialEq)]
pub struct LipSdpSolution {
    /// Verified upper bound `K_a` per output.
    pub per_action: Vec<f64>,
    /// The multipliers `(t1, t2)` used per output (`(0, 0)` where the bound is trivially 0).
    pub multipliers: Vec<(f64, f64)>,
    /// Largest eigenvalue of the assembled LMI at the solution, per output (<= ~0).
    pub lmi_max_eig: Vec<f64>,
    /// Outputs where verification was worse than the naive bound, which was used instead.
    pub fallback_actions: Vec<usize>,
}

/// Per-network quantities shared by all outputs.
struct Shared {
    n0: usize,
    w1: DMatrix<f64>,
    w2: DMatrix<f64>,
    /// Eigenvectors of `W2 W2^T` (columns).
    q: DMatrix<f64>,
    g0: Vec<f64>,
    /// Eigenvalues of `W2 W2^T` divided by the largest one.
    mu: Vec<f64>,
    lmax: f64,
    /// `Q^T W2 W1`, row-major `n2 x n0`.
    ut: Vec<f64>,
    s1: f64,
    s2: f64,
}

/// One output's problem: `c~ = Q^T c` plus the shared data.
struct Problem<'a> {
    sh: &'a Shared,
    ct: Vec<f64>,
}

/// Largest eigenvalue of a small symmetric row-major matrix.
fn sym_lmax(m: &[f64], n: usize) -> f64 {
    match n {
        1 => m[0],
        2 => {
            let (mid, half) = ((m[0] + m[3]) / 2.0, (m[0] - m[3]) / 2.0);
            mid + half.hypot(m[1])
        }
        _ => DMatrix::from_row_slice(n, n, m)
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Golden-section minimisation of a unimodal `f` on `[a, b]`; returns the best point seen.
fn golden_min(mut f: impl FnMut(f64) -> f64, mut a: f64, mut b: f64, iters: usize) -> (f64, f64) {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = b - r * (b - a);
    let mut x2 = a + r * (b - a);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..iters {
        if f1 <= f2 {
            b = x2;
            (x2, f2) = (x1, f1);
            x1 = b - r * (b - a);
            f1 = f(x1);
        } else {
            a = x1;
            (x1, f1) = (x2, f2);
            x2 = a + r * (b - a);
            f2 = f(x2);
        }
    }
    if f1 <= f2 {
        (x1, f1)
    } else {
        (x2, f2)
    }
}

impl Problem<'_> {
    /// `rho*(t1, t2)`, or +inf where the multipliers are infeasible.
    fn rho(&self, t1: f64, t2: f64) -> f64 {
        let sh = self.sh;
        let n0 = sh.n0;
        if !(t1 > 0.0 && t2 > 0.0) {
            return f64::INFINITY;
        }
        let mut h = vec![0.0; n0 * n0];
        let mut g = vec![0.0; n0];
        let mut s = 0.0;
        let k = t2 * t2 * sh.lmax / (2.0 * t1);
        for (i, (&mu, &c)) in sh.mu.iter().zip(&self.ct).enumerate() {
            let d = 2.0 * t2 - k * mu;
            if d <= 0.0 {
                return f64::INFINITY;
            }
            let inv = 1.0 / d;
            s += c * c * inv;
            let row = &sh.ut[i * n0..(i + 1) * n0];
            for p in 0..n0 {
                let rp = inv * row[p];
                g[p] += rp * c;
                for q in 0..=p {
                    h[p * n0 + q] += rp * row[q];
                }
            }
        }
        if s >= 1.0 {
            return f64::INFINITY;
        }
        let (a, b) = (t1 / 2.0, t2 * t2 / 4.0);
        let inv1s = 1.0 / (1.0 - s);
        for p in 0..n0 {
            for q in 0..=p {
                let v = a * sh.g0[p * n0 + q] + b * (h[p * n0 + q] + g[p] * g[q] * inv1s);
                h[p * n0 + q] = v;
                h[q * n0 + p] = v;
            }
        }
        sym_lmax(&h, n0).max(0.0)
    }

    /// `phi(tau)`; feasibility of `(t1, tau)` is `phi(tau) < 8 t1 / lambda_max`.
    fn phi(&self, tau: f64) -> f64 {
        if !(tau > 0.0 && tau < 1.0) {
            return f64::INFINITY;
        }
        self.sh
            .mu
            .iter()
            .zip(&self.ct)
            .map(|(&mu, &c)| c * c / (tau * (1.0 - tau * mu)))
            .sum()
    }

    /// Minimises `rho*` over the multipliers; returns `(rho, t1, t2)`.
    fn solve(&self) -> (f64, f64, f64) {
        let lmax = self.sh.lmax;
        let (tau_star, phi_min) = golden_min(|t| self.phi(t), 0.0, 1.0, 80);
        let t1_min = lmax * phi_min / 8.0;
        // For fixed t1: the feasible tau interval around tau_star, then golden on tau.
        let inner = |t1: f64| -> (f64, f64) {
            let theta = 8.0 * t1 / lmax;
            let feasible = |tau: f64| self.phi(tau) < theta;
            let bisect = |mut bad: f64, mut good: f64| {
                for _ in 0..48 {
                    let mid = 0.5 * (bad + good);
                    if feasible(mid) {
                        good = mid;
                    } else {
                        bad = mid;
                    }
                }
                good
            };
            if !feasible(tau_star) {
                return (f64::INFINITY, tau_star);
            }
            let (lo, hi) = (bisect(0.0, tau_star), bisect(1.0, tau_star));
            let (tau, rho) = golden_min(|tau| self.rho(t1, 4.0 * t1 * tau / lmax), lo, hi, 45);
            (rho, tau)
        };
        let t1_of = |v: f64| t1_min * (1.0 + v.exp());
        let (v, _) = golden_min(|v| inner(t1_of(v)).0, -25.0, 25.0, 40);
        let t1 = t1_of(v);
        let (rho, tau) = inner(t1);
        let best = (rho, t1, 4.0 * t1 * tau / lmax);
        // The naive-product point t1 = |c|^2 ||W2||^2, t2 = |c|^2 (see module docs).
        let c2: f64 = self.ct.iter().map(|c| c * c).sum();
        let (nt1, nt2) = (c2 * lmax, c2);
        let naive = self.rho(nt1, nt2);
        if naive < best.0 {
            (naive, nt1, nt2)
        } else {
            best
        }
    }

    /// Largest eigenvalue of the full LMI matrix `M(rho, t1, t2)` for output row `c`.
    fn lmi_max_eig(&self, c: &[f64], rho: f64, t1: f64, t2: f64) -> (f64, f64) {
        let sh = self.sh;
        let (n0, n1, n2) = (sh.n0, sh.w1.nrows(), sh.w2.nrows());
        let n = n0 + n1 + n2;
        let mut m = DMatrix::<f64>::zeros(n, n);
        for i in 0..n0 {
            m[(i, i)] = -rho;
        }
        for i in 0..n1 {
            m[(n0 + i, n0 + i)] = -2.0 * t1;
            for j in 0..n0 {
                let v = t1 * sh.w1[(i, j)];
                m[(n0 + i, j)] = v;
                m[(j, n0 + i)] = v;
            }
        }
        let o = n0 + n1;
        for i in 0..n2 {
            for j in 0..n1 {
                let v = t2 * sh.w2[(i, j)];
                m[(o + i, n0 + j)] = v;
                m[(n0 + j, o + i)] = v;
            }
            for j in 0..n2 {
                m[(o + i, o + j)] = c[i] * c[j] - if i == j { 2.0 * t2 } else { 0.0 };
            }
        }
        let lmax = m
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        // Backward-stable eigen-solvers are accurate to ~n eps ||M||; widen by 4x that.
        (lmax, 4.0 * n as f64 * f64::EPSILON * m.norm())
    }
}

/// LipSDP-Layer bounds for every output w.r.t. input columns `cols` (must be valid).
///
/// Supports 0, 1 or 2 hidden layers (a 1-hidden-layer net is treated as 2 hidden layers
/// with an identity second layer, exact because `relu(relu(z)) = relu(z)`).
pub fn lipsdp_layer(
    layers: &[LayerWeights<'_>],
    cols: &[usize],
) -> Result<LipSdpSolution, LipschitzError> {
    validate(layers)?;
    let cols = super::resolve_cols(cols, layers[0].cols)?;
    let last = &layers[layers.len() - 1];
    if layers.len() == 1 {
        let exact = super::naive::per_action(layers, &cols);
        let k = exact.len();
        return Ok(LipSdpSolution {
            per_action: exact,
            multipliers: vec![(0.0, 0.0); k],
            lmi_max_eig: vec![0.0; k],
            fallback_actions: vec![],
        });
    }
    if layers.len() > 3 {
        return Err(LipschitzError::Unsupported(format!(
            "LipSDP-Layer is implemented for <= 2 hidden layers, got {}",
            layers.len() - 1
        )));
    }
    let w1 = first_layer_cols(&layers[0], &cols);
    let w2 = if layers.len() == 3 {
        layers[1].to_matrix()
    } else {
        DMatrix::identity(w1.nrows(), w1.nrows())
    };
    let sh = shared(w1, w2);
    let cmat = last.to_matrix();
    let results: Vec<(f64, (f64, f64), f64, bool)> = (0..last.rows)
        .into_par_iter()
        .map(|a| solve_action(&sh, cmat.row(a).iter().copied().collect()))
        .collect();
    Ok(LipSdpSolution {
        per_action: results.iter().map(|r| r.0).collect(),
        multipliers: results.iter().map(|r| r.1).collect(),
        lmi_max_eig: results.iter().map(|r| r.2).collect(),
        fallback_actions: (0..results.len()).filter(|&a| results[a].3).collect(),
    })
}

fn shared(w1: DMatrix<f64>, w2: DMatrix<f64>) -> Shared {
    let n0 = w1.ncols();
    let g0m = w1.transpose() * &w1;
    let eig = (&w2 * w2.transpose()).symmetric_eigen();
    let lmax = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
    let mu = eig
        .eigenvalues
        .iter()
        .map(|&l| {
            if lmax > 0.0 {
                (l / lmax).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect();
    let utm = eig.eigenvectors.transpose() * (&w2 * &w1);
    let ut = (0..utm.nrows() * n0)
        .map(|k| utm[(k / n0, k % n0)])
        .collect();
    let g0 = (0..n0 * n0).map(|k| g0m[(k / n0, k % n0)]).collect();
    let (s1, s2) = (spectral_norm(&w1), spectral_norm(&w2));
    Shared {
        n0,
        w1,
        w2,
        q: eig.eigenvectors,
        g0,
        mu,
        lmax,
        ut,
        s1,
        s2,
    }
}

/// Solves and verifies one output; returns `(bound, (t1, t2), lmi eig, fell back)`.
fn solve_action(sh: &Shared, c: Vec<f64>) -> (f64, (f64, f64), f64, bool) {
    let c2: f64 = c.iter().map(|x| x * x).sum();
    let naive = c2.sqrt() * sh.s1 * sh.s2;
    // A zero last row, second layer or (restricted) first layer makes the output constant
    // in the selected inputs: the bound 0 is exact and the LMI search would degenerate.
    if c2 == 0.0 || sh.lmax == 0.0 || sh.g0.iter().all(|&g| g == 0.0) {
        return (0.0, (0.0, 0.0), 0.0, false);
    }
    let ct = (sh.q.transpose() * nalgebra::DVector::from_column_slice(&c))
        .iter()
        .copied()
        .collect();
    let prob = Problem { sh, ct };
    let (rho, t1, t2) = prob.solve();
    if !rho.is_finite() {
        return (naive, (t1, t2), f64::NAN, true);
    }
    // A hair above the optimum keeps the LMI strictly feasible for the check.
    let rho = rho * (1.0 + 1e-9);
    let (eig, err) = prob.lmi_max_eig(&c, rho, t1, t2);
    let slack = eig.max(0.0) + err;
    let s1 = sh.s1 * sh.s1;
    let bound = (rho + slack * (1.0 + s1 + s1 * sh.s2 * sh.s2)).sqrt();
    if bound.is_finite() && bound <= naive {
        (bound, (t1, t2), eig, false)
    } else {
        (naive, (t1, t2), eig, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem_for(n0: usize, n1: usize, n2: usize, seed: u64) -> (Shared, Vec<f64>) {
        // Deterministic pseudo-random weights (LCG) so the test needs no RNG crate setup.
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64) - 1.0
        };
        let w1 = DMatrix::from_fn(n1, n0, |_, _| next());
        let w2 = DMatrix::from_fn(n2, n1, |_, _| next());
        let c = (0..n2).map(|_| next()).collect();
        (shared(w1, w2), c)
    }

    #[test]
    fn closed_form_rho_is_the_lmi_boundary() {
        let (sh, c) = problem_for(3, 7, 6, 1);
        let ct = (sh.q.transpose() * nalgebra::DVector::from_column_slice(&c))
            .iter()
            .copied()
            .collect();
        let p = Problem { sh: &sh, ct };
        let (_, t1, t2) = p.solve();
        for (a, b) in [(t1, t2), (1.3 * t1, t2), (t1, 0.9 * t2)] {
            let rho = p.rho(a, b);
            assert!(rho.is_finite());
            // Feasible just above rho*(t), infeasible just below: rho* is exactly the
            // smallest feasible rho of the full LMI for these multipliers.
            let (above, tol) = p.lmi_max_eig(&c, rho * (1.0 + 1e-7), a, b);
            let (below, _) = p.lmi_max_eig(&c, rho * (1.0 - 1e-3), a, b);
            assert!(above <= tol, "{above} > {tol}");
            assert!(below > tol, "{below}");
        }
    }

    #[test]
    fn search_beats_a_dense_grid() {
        for seed in 0..4 {
            let (sh, c) = problem_for(2, 9, 8, seed);
            let ct = (sh.q.transpose() * nalgebra::DVector::from_column_slice(&c))
                .iter()
                .copied()
                .collect();
            let p = Problem { sh: &sh, ct };
            let (rho, _, _) = p.solve();
            let mut grid = f64::INFINITY;
            for i in 0..300 {
                for j in 0..300 {
                    let t1 = 10f64.powf(-3.0 + 6.0 * i as f64 / 299.0);
                    let t2 = 10f64.powf(-3.0 + 6.0 * j as f64 / 299.0);
                    grid = grid.min(p.rho(t1, t2));
                }
            }
            assert!(grid.is_finite());
            assert!(
                rho <= grid * (1.0 + 1e-6),
                "seed {seed}: search {rho} vs grid {grid}"
            );
        }
    }
}
