//! Dense neural networks for training: MLP, losses, Adam, and the one GEMM wrapper.
//!
//! Every matrix product in this module goes through `gemm`, a thin checked wrapper
//! around `faer`'s matmul (runtime-dispatched AVX2/FMA and AVX-512 kernels, with small-matrix
//! kernels that matter for batch-32 steps and the 9-wide output layer), so no hand-written
//! matrix-multiply loops exist anywhere in the trainer. `faer` won a measurement against
//! `gemm` and `matrixmultiply` on the trainer's own calls (`bench/gemm-crates/`,
//! `docs/BENCHMARKS.md`).

/// Defines `$name`, which runs `$body` compiled for AVX-512F or AVX where the CPU has them and
/// for the base target (SSE2 on x86-64) otherwise. All are the same IEEE operations in the same
/// order (Rust never fuses a multiply and an add by itself, and square roots and divisions are
/// correctly rounded), so results are bit-identical; only the vector width differs. Used for
/// the elementwise loops of a training step that `perf` showed. The AVX-512 copy exists when
/// the compiler can enable the feature (Rust 1.89; `build.rs` sets `wdrq_avx512`).
///
/// The copies live in a module of the same name (`$name::portable`, `$name::avx`,
/// `$name::avx512`), so that tests can run each one the CPU has, not only the one dispatched.
macro_rules! avx_dispatched {
    ($(#[$doc:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;

            #[inline(always)]
            pub(super) fn portable($($arg: $ty),*) $(-> $ret)? $body

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx")]
            pub(super) fn avx($($arg: $ty),*) $(-> $ret)? {
                portable($($arg),*)
            }

            #[cfg(all(target_arch = "x86_64", wdrq_avx512))]
            #[target_feature(enable = "avx512f")]
            pub(super) fn avx512($($arg: $ty),*) $(-> $ret)? {
                portable($($arg),*)
            }
        }

        $(#[$doc])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(all(target_arch = "x86_64", wdrq_avx512))]
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above; that is the only
                // requirement of `avx512`, whose body is the safe `portable`.
                return unsafe { $name::avx512($($arg),*) };
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU supports AVX, checked just above; that is the only
                // requirement of `avx`, whose body is the safe `portable`.
                return unsafe { $name::avx($($arg),*) };
            }
            $name::portable($($arg),*)
        }
    };
}
pub(crate) use avx_dispatched;

/// Runs `$call` once for every copy of the `avx_dispatched!` function `$name` this CPU can run,
/// with `$f` bound to that copy, and returns the copies' names: tests check each instruction
/// set's copy, not only the one the dispatcher picks here.
#[cfg(test)]
macro_rules! each_copy {
    ($name:ident, $f:ident => $call:expr) => {{
        let mut ran = vec!["portable"];
        {
            let $f = $name::portable;
            $call;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            let $f = $name::avx;
            // SAFETY: the CPU supports AVX, checked just above: the copy's only requirement.
            unsafe { $call };
            ran.push("avx");
        }
        #[cfg(all(target_arch = "x86_64", wdrq_avx512))]
        if std::arch::is_x86_feature_detected!("avx512f") {
            let $f = $name::avx512;
            // SAFETY: the CPU supports AVX-512F, checked just above: the copy's only requirement.
            unsafe { $call };
            ran.push("avx512");
        }
        ran
    }};
}

pub mod adam;
mod backward;
pub mod loss;
pub mod mlp;

pub use adam::{Adam, AdamConfig, AdamStepInfo};
pub use loss::{elementwise_loss, q_loss, LossKind};
pub use mlp::{Head, Layer, Mlp, TileScratch, Workspace, DEFAULT_SIZES, TILE_ROWS};

use faer::linalg::matmul::matmul;
use faer::{MatMut, MatRef, Par};
use serde::{Deserialize, Serialize};
use std::fmt;

/// Errors from the neural-network code (bad shapes, bad configuration, divergence).
#[derive(Clone, Debug, PartialEq)]
pub enum NnError {
    /// A buffer had the wrong length.
    Shape {
        /// Which argument was wrong.
        what: &'static str,
        /// The length that was required.
        expected: usize,
        /// The length that was given.
        got: usize,
    },
    /// The network architecture is unusable (empty, zero widths, inconsistent layers).
    Architecture(String),
    /// An argument was out of its valid range.
    Invalid(String),
    /// A loss or gradient came out NaN or infinite (the update was not applied).
    NonFinite(&'static str),
}

impl fmt::Display for NnError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NnError::Shape {
                what,
                expected,
                got,
            } => write!(f, "{what}: expected length {expected}, got {got}"),
            NnError::Architecture(m) => write!(f, "invalid architecture: {m}"),
            NnError::Invalid(m) => write!(f, "invalid argument: {m}"),
            NnError::NonFinite(m) => write!(f, "non-finite value in {m}"),
        }
    }
}

impl std::error::Error for NnError {}

/// Returns `Err(NnError::Shape)` unless `got == expected`.
pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), NnError> {
    if expected == got {
        Ok(())
    } else {
        Err(NnError::Shape {
            what,
            expected,
            got,
        })
    }
}

/// Gradient of a loss w.r.t. one [`Layer`]'s parameters (same shapes as the layer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayerGrads {
    /// dL/dW, `outputs x inputs` row-major like [`Layer::w`].
    pub w: Vec<f32>,
    /// dL/db, one entry per output.
    pub b: Vec<f32>,
}

/// Gradients (or any per-parameter buffer, e.g. Adam moments) shaped like an [`Mlp`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grads {
    /// One entry per layer of the network, in order.
    pub layers: Vec<LayerGrads>,
}

impl Grads {
    /// All-zero buffers with the shapes of `net`'s parameters.
    pub fn zeros_like(net: &Mlp) -> Self {
        Grads {
            layers: net
                .layers
                .iter()
                .map(|l| LayerGrads {
                    w: vec![0.0; l.w.len()],
                    b: vec![0.0; l.b.len()],
                })
                .collect(),
        }
    }

    /// Sets every entry to zero (keeps the allocation).
    pub fn zero(&mut self) {
        for l in &mut self.layers {
            l.w.fill(0.0);
            l.b.fill(0.0);
        }
    }

    /// Euclidean norm over all entries, accumulated in f64.
    pub fn norm(&self) -> f64 {
        let mut total = 0.0;
        for l in &self.layers {
            total += sum_sq(&l.w) + sum_sq(&l.b);
        }
        total.sqrt()
    }

    /// Multiplies every entry by `factor`.
    pub fn scale(&mut self, factor: f32) {
        for l in &mut self.layers {
            l.w.iter_mut()
                .chain(l.b.iter_mut())
                .for_each(|x| *x *= factor);
        }
    }

    /// Iterates over all entries in layer order (weights then biases of each layer).
    pub fn iter(&self) -> impl Iterator<Item = f32> + '_ {
        self.layers
            .iter()
            .flat_map(|l| l.w.iter().chain(l.b.iter()).copied())
    }

    /// Whether the shapes match `net`'s parameters exactly.
    pub fn matches(&self, net: &Mlp) -> bool {
        self.layers.len() == net.layers.len()
            && self
                .layers
                .iter()
                .zip(&net.layers)
                .all(|(g, l)| g.w.len() == l.w.len() && g.b.len() == l.b.len())
    }
}

avx_dispatched! {
    /// Sum of squares in f64 with 8 independent accumulators: a single running sum is
    /// latency-bound (one dependent add per element), which made this the slowest part of
    /// an optimiser step.
    fn sum_sq(x: &[f32]) -> f64 {
        let mut acc = [0.0f64; 8];
        let chunks = x.chunks_exact(8);
        let tail = chunks.remainder();
        for c in chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += f64::from(v) * f64::from(v);
            }
        }
        let tail: f64 = tail.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        acc.iter().sum::<f64>() + tail
    }
}

/// Largest index touched by a `rows x cols` matrix with strides `(rs, cs)`, plus one.
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

avx_dispatched! {
    /// Adds each column of the row-major matrix `m` (rows of `into.len()`) to `into`, row by row
    /// in order: the bias gradient of a batch.
    pub(crate) fn add_column_sums(into: &mut [f32], m: &[f32]) {
        for row in m.chunks_exact(into.len().max(1)) {
            for (acc, &v) in into.iter_mut().zip(row) {
                *acc += v;
            }
        }
    }
}

/// `C[i * rs + j * cs] *= beta` for the `m x n` matrix `C`.
fn scale_in_place((c, rs, cs): (&mut [f32], usize, usize), (m, n): (usize, usize), beta: f32) {
    for i in 0..m {
        for j in 0..n {
            c[i * rs + j * cs] *= beta;
        }
    }
}

/// `C <- alpha * A * B + beta * C` for f32 matrices given as slices with element strides.
///
/// Dimensions are `(m, k, n)`; each matrix is `(slice, row stride, col stride)`.
/// `A` is `m x k` with strides `(rsa, csa)` (element `(i, j)` at `a[i * rsa + j * csa]`),
/// `B` is `k x n`, `C` is `m x n`. Panics (an internal invariant, not user input) if a
/// matrix does not fit in its slice or if `C`'s strides could make two elements alias.
pub(crate) fn gemm(
    (m, k, n): (usize, usize, usize),
    alpha: f32,
    (a, rsa, csa): (&[f32], usize, usize),
    (b, rsb, csb): (&[f32], usize, usize),
    beta: f32,
    (c, rsc, csc): (&mut [f32], usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    // These checks are O(1) and guard every pointer the kernel will form, so they stay in
    // release builds: a wrong stride here would otherwise be silent memory corruption.
    assert!(extent(m, k, rsa, csa) <= a.len(), "gemm: A out of bounds");
    assert!(extent(k, n, rsb, csb) <= b.len(), "gemm: B out of bounds");
    assert!(extent(m, n, rsc, csc) <= c.len(), "gemm: C out of bounds");
    // Sufficient condition for the (i, j) -> i*rsc + j*csc map to be injective: one stride
    // steps over a whole row/column of the other. faer requires non-aliasing C.
    assert!(
        (csc >= 1 && rsc >= n * csc)
            || (rsc >= 1 && csc >= m * rsc)
            || (m == 1 && csc >= 1)
            || (n == 1 && rsc >= 1),
        "gemm: C strides alias"
    );
    let max_stride = isize::MAX as usize;
    assert!(
        [rsa, csa, rsb, csb, rsc, csc]
            .iter()
            .all(|&s| s <= max_stride),
        "gemm: stride overflow"
    );
    let accum = if beta == 0.0 {
        faer::Accum::Replace
    } else {
        if beta != 1.0 {
            scale_in_place((c, rsc, csc), (m, n), beta);
        }
        faer::Accum::Add
    };
    // SAFETY: the asserts above prove that every element (i, j) the views can reach in A
    // (i < m, j < k), in B (i < k, j < n) and in C (i < m, j < n) lies inside the
    // corresponding slice, that all strides fit in isize, and that distinct C elements
    // never share an address. `c` is a unique `&mut` borrow, so it cannot overlap `a` or
    // `b`, and the views live only for this call.
    unsafe {
        let a = MatRef::<f32>::from_raw_parts(a.as_ptr(), m, k, rsa as isize, csa as isize);
        let b = MatRef::<f32>::from_raw_parts(b.as_ptr(), k, n, rsb as isize, csb as isize);
        let c = MatMut::<f32>::from_raw_parts_mut(c.as_mut_ptr(), m, n, rsc as isize, csc as isize);
        // Sequential: the trainer parallelises above this call (over states and batches),
        // and one thread per product keeps results independent of the thread count.
        matmul(c, accum, a, b, alpha, Par::Seq);
    }
}

/// `n` values of a sine wave with phase `s`: test inputs for the dispatched loops, of a length
/// that is not a multiple of any vector width when `n` is odd.
#[cfg(test)]
pub(crate) fn test_wave(n: usize, s: f32) -> Vec<f32> {
    (0..n).map(|i| ((i as f32 + s) * 0.731).sin()).collect()
}

#[cfg(test)]
mod tests {
    use super::{gemm, sum_sq, test_wave};

    #[test]
    fn every_copy_of_the_sum_of_squares_gives_the_same_bits() {
        let x = test_wave(1003, 1.0);
        let mut acc = [0.0f64; 8];
        let chunks = x.chunks_exact(8);
        let tail: f64 = chunks
            .remainder()
            .iter()
            .map(|&v| f64::from(v) * f64::from(v))
            .sum();
        for c in chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += f64::from(v) * f64::from(v);
            }
        }
        let expected = (acc.iter().sum::<f64>() + tail).to_bits();
        each_copy!(sum_sq, f => assert_eq!(f(&x).to_bits(), expected));
        assert_eq!(sum_sq(&x).to_bits(), expected);
    }

    fn naive(m: usize, k: usize, n: usize, a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_row_major_and_transposed() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
        let want = naive(m, k, n, &a, &b);
        let mut c = vec![1.0f32; m * n];
        gemm((m, k, n), 1.0, (&a, k, 1), (&b, n, 1), 0.0, (&mut c, n, 1));
        for (x, y) in c.iter().zip(&want) {
            assert!((x - y).abs() < 1e-5);
        }
        // B given transposed (n x k row-major) via strides; accumulate with beta = 1.
        let mut bt = vec![0.0f32; n * k];
        for p in 0..k {
            for j in 0..n {
                bt[j * k + p] = b[p * n + j];
            }
        }
        gemm((m, k, n), 2.0, (&a, k, 1), (&bt, 1, k), 1.0, (&mut c, n, 1));
        for (x, y) in c.iter().zip(&want) {
            assert!((x - 3.0 * y).abs() < 1e-4);
        }
        // Column-major C output.
        let mut cc = vec![0.0f32; m * n];
        gemm((m, k, n), 1.0, (&a, k, 1), (&b, n, 1), 0.0, (&mut cc, 1, m));
        for i in 0..m {
            for j in 0..n {
                assert!((cc[j * m + i] - want[i * n + j]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn gemm_on_the_trainers_shapes_matches_f64_and_is_repeatable() {
        // The layer calls of a batch: forward X W^T, dW += D^T X and dX = D W, on widths that
        // take faer's small-matrix and blocked paths alike.
        for (rows, ni, no) in [(1, 8, 150), (32, 150, 150), (37, 150, 9), (300, 150, 150)] {
            let x: Vec<f32> = (0..rows * ni).map(|i| (i as f32 * 0.37).sin()).collect();
            let w: Vec<f32> = (0..no * ni).map(|i| (i as f32 * 0.11).cos()).collect();
            let forward = |init: f32| {
                let mut out = vec![init; rows * no];
                gemm(
                    (rows, ni, no),
                    1.0,
                    (&x, ni, 1),
                    (&w, 1, ni),
                    0.0,
                    (&mut out, no, 1),
                );
                out
            };
            let out = forward(f32::NAN); // beta = 0 must not read C
            for r in 0..rows {
                for o in 0..no {
                    let want: f64 = (0..ni)
                        .map(|i| f64::from(x[r * ni + i]) * f64::from(w[o * ni + i]))
                        .sum();
                    let got = f64::from(out[r * no + o]);
                    assert!(
                        (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
                        "{rows}x{ni}x{no}"
                    );
                }
            }
            let again = forward(0.0);
            assert_eq!(
                out.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                again.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            let mut dw = vec![0.5f32; no * ni];
            gemm(
                (no, rows, ni),
                1.0,
                (&out, 1, no),
                (&x, ni, 1),
                1.0,
                (&mut dw, ni, 1),
            );
            let (o, i) = (no - 1, ni / 2);
            let want: f64 = 0.5
                + (0..rows)
                    .map(|r| f64::from(out[r * no + o]) * f64::from(x[r * ni + i]))
                    .sum::<f64>();
            assert!((f64::from(dw[o * ni + i]) - want).abs() <= 1e-3 * (1.0 + want.abs()));
        }
    }

    #[test]
    fn the_dispatched_sum_of_squares_is_bit_identical_to_the_portable_order() {
        let x: Vec<f32> = (0..1003).map(|i| (i as f32 * 0.61).sin() * 3.0).collect();
        let mut acc = [0.0f64; 8];
        for c in x.chunks_exact(8) {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += f64::from(v) * f64::from(v);
            }
        }
        let tail: f64 = x[1000..].iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        let want = acc.iter().sum::<f64>() + tail;
        assert_eq!(super::sum_sq(&x).to_bits(), want.to_bits());
    }

    #[test]
    fn gemm_with_k_zero_or_a_general_beta_scales_c() {
        let mut c = vec![2.0f32; 6];
        gemm(
            (2, 0, 3),
            1.0,
            (&[], 1, 1),
            (&[], 3, 1),
            0.5,
            (&mut c, 3, 1),
        );
        assert_eq!(c, vec![1.0; 6]);
        let a = [1.0f32, 2.0];
        let b = [3.0f32, 4.0];
        let mut c = vec![10.0f32];
        gemm((1, 2, 1), 1.0, (&a, 2, 1), (&b, 1, 1), -1.0, (&mut c, 1, 1));
        assert_eq!(c, vec![1.0]);
    }

    #[test]
    #[should_panic(expected = "out of bounds")]
    fn gemm_rejects_short_buffer() {
        let a = [1.0f32; 5];
        let b = [1.0f32; 6];
        let mut c = [0.0f32; 4];
        gemm((2, 3, 2), 1.0, (&a, 3, 1), (&b, 2, 1), 0.0, (&mut c, 2, 1));
    }
}
