//! Explicit AVX2 + FMA kernels for the float network (x86-64, chosen at run time by `cpu`).
//!
//! A layer is computed from the *active* inputs only (ReLU zeroes about half of each hidden
//! layer): [`active`] compacts their indices without branches, then [`dense`] walks the active
//! rows of the input-major weights, `axpy` style. The outputs are split into 8-lane chunks (the
//! last one overlapping its predecessor so that no load leaves a row) and the chunks into passes
//! of at most [`MAX_PASS`] accumulators, which stay in registers for the whole input loop. Each
//! weight is loaded straight from the borrowed bytes exactly once per inference.
//!
//! Hidden layers keep the portable kernel's order of summation (bias first, then the inputs in
//! index order), only fused. A layer with at most three chunks (the 9 Q-values) would be bound by
//! the latency of one dependent FMA chain per output, so there the inputs are dealt round-robin to
//! four partial sums, added as `(s0 + s1) + (s2 + s3)` at the end: a different rounding of the
//! same sum, like the fusing itself.

use core::arch::x86_64::*;

/// Accumulator registers per pass (16 `ymm` registers: accumulators, one broadcast, spare).
const MAX_PASS: usize = 10;
/// Partial sums of a narrow layer.
const SPLIT: usize = 4;

/// For each 8-bit mask, the positions of its set bits in increasing order, one per byte.
static SET_BITS: [u64; 256] = set_bits();

const fn set_bits() -> [u64; 256] {
    let mut table = [0u64; 256];
    let mut m = 0;
    while m < 256 {
        let (mut bit, mut k, mut entry) = (0, 0, 0u64);
        while bit < 8 {
            if m >> bit & 1 != 0 {
                entry |= (bit as u64) << (8 * k);
                k += 1;
            }
            bit += 1;
        }
        table[m] = entry;
        m += 1;
    }
    table
}

/// The active (non-zero) inputs of a layer: their row offsets `i * stride` into the weights and
/// their values, in increasing `i`.
pub(crate) struct Active<'a> {
    /// `i * stride` for each active input `i`.
    pub rows: &'a [u32],
    /// `x[i]` for each active input `i`.
    pub vals: &'a [f32],
}

/// Compacts the inputs with `x[i] != 0.0` (NaN counts as non-zero, as in the portable code),
/// without branches, into `rows` (as `i * stride`) and `vals`. Needs both buffers at least
/// `x.len()` long and `x.len() * stride <= u32::MAX`; otherwise it keeps as many as fit.
#[target_feature(enable = "avx2,fma,popcnt")]
pub(crate) fn active<'a>(
    x: &[f32],
    stride: usize,
    rows: &'a mut [u32],
    vals: &'a mut [f32],
) -> Active<'a> {
    let cap = rows.len().min(vals.len());
    let fits = x
        .len()
        .checked_mul(stride)
        .is_some_and(|n| n <= u32::MAX as usize);
    let mut n = 0;
    if cap < x.len() || !fits {
        for (i, &v) in x.iter().enumerate() {
            if v != 0.0 && n < cap {
                rows[n] = (i * stride) as u32;
                vals[n] = v;
                n += 1;
            }
        }
    } else {
        let groups = x.len() / 8;
        let step = _mm256_set1_epi32(stride as i32);
        for g in 0..groups {
            // SAFETY: 8 * g + 8 <= x.len(); unaligned load.
            let v = unsafe { _mm256_loadu_ps(x.as_ptr().add(8 * g)) };
            let mask =
                _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>(v, _mm256_setzero_ps())) as usize;
            let lanes = _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(SET_BITS[mask] as i64));
            let packed = _mm256_permutevar8x32_ps(v, lanes);
            let index = _mm256_add_epi32(lanes, _mm256_set1_epi32(8 * g as i32));
            // x.len() * stride fits in u32, so the 32-bit product is exact.
            let offset = _mm256_mullo_epi32(index, step);
            // SAFETY: n <= 8 * g (at most 8 per earlier group), so [n, n + 8) lies within
            // [0, 8 * g + 8) and both buffers hold at least x.len() >= 8 * g + 8 elements. Lanes
            // past the count are overwritten by the next group or ignored.
            unsafe {
                _mm256_storeu_si256(rows.as_mut_ptr().add(n).cast(), offset);
                _mm256_storeu_ps(vals.as_mut_ptr().add(n), packed);
            }
            n += mask.count_ones() as usize;
        }
        for (i, &v) in x.iter().enumerate().skip(8 * groups) {
            rows[n] = (i * stride) as u32;
            vals[n] = v;
            n += usize::from(v != 0.0);
        }
    }
    Active {
        rows: &rows[..n],
        vals: &vals[..n],
    }
}

/// `out[j] = bias[j] + sum_k vals[k] * w[rows[k] + j]` with fused multiply-adds, clamped at zero
/// when `relu`: the layer for the active inputs from [`active`] (with `stride = out.len()`) over
/// input-major weights `w`.
///
/// Inconsistent lengths or a row past the end of `w` make it fall back to a checked scalar loop
/// that skips what does not exist (validated models never get there).
#[target_feature(enable = "avx2,fma,popcnt")]
pub(crate) fn dense(w: &[[u8; 4]], bias: &[[u8; 4]], x: Active<'_>, out: &mut [f32], relu: bool) {
    let n_out = out.len();
    let last_row = w.len().checked_sub(n_out);
    let consistent = bias.len() == n_out
        && x.rows.len() == x.vals.len()
        && last_row.is_some_and(|last| x.rows.iter().all(|&r| r as usize <= last));
    let nch = n_out.div_ceil(8);
    if !consistent || n_out < 8 {
        return dense_scalar(w, bias, x, out, relu);
    }
    let k = Layer {
        w: w.as_ptr().cast(),
        bias: bias.as_ptr().cast(),
        x,
        n_out,
        out: out.as_mut_ptr(),
        relu,
    };
    if nch <= 3 {
        // SAFETY: lengths and indices were checked above; chunk starts 0.. are < nch.
        unsafe {
            match nch {
                1 => k.pass::<1, SPLIT>(0),
                2 => k.pass::<2, SPLIT>(0),
                _ => k.pass::<3, SPLIT>(0),
            }
        }
        return;
    }
    let passes = nch.div_ceil(MAX_PASS);
    let mut first = 0;
    for p in 0..passes {
        let len = nch / passes + usize::from(p < nch % passes);
        // SAFETY: lengths and indices were checked above; chunks first..first + len < nch.
        unsafe {
            match len {
                2 => k.pass::<2, 1>(first),
                3 => k.pass::<3, 1>(first),
                4 => k.pass::<4, 1>(first),
                5 => k.pass::<5, 1>(first),
                6 => k.pass::<6, 1>(first),
                7 => k.pass::<7, 1>(first),
                8 => k.pass::<8, 1>(first),
                9 => k.pass::<9, 1>(first),
                _ => k.pass::<10, 1>(first),
            }
        }
        first += len;
    }
}

/// The checked fallback of [`dense`]: same order of summation as its order-preserving passes.
#[target_feature(enable = "avx2,fma,popcnt")]
fn dense_scalar(w: &[[u8; 4]], bias: &[[u8; 4]], x: Active<'_>, out: &mut [f32], relu: bool) {
    let n_out = out.len();
    let bias = bias.iter().chain(core::iter::repeat(&[0; 4]));
    for (o, b) in out.iter_mut().zip(bias) {
        *o = f32::from_le_bytes(*b);
    }
    for (&r, &xi) in x.rows.iter().zip(x.vals) {
        let Some(row) = w.get(r as usize..r as usize + n_out) else {
            continue;
        };
        for (o, wj) in out.iter_mut().zip(row) {
            *o = fused(xi, f32::from_le_bytes(*wj), *o);
        }
    }
    if relu {
        for o in out.iter_mut() {
            *o = o.max(0.0);
        }
    }
}

/// `a * b + c` rounded once, by the instruction the vector passes use (`f32::mul_add` needs
/// `std`).
#[target_feature(enable = "fma")]
fn fused(a: f32, b: f32, c: f32) -> f32 {
    _mm_cvtss_f32(_mm_fmadd_ss(_mm_set_ss(a), _mm_set_ss(b), _mm_set_ss(c)))
}

/// A checked layer: `bias` and `out` have `n_out >= 8` floats, `x.rows` and `x.vals` are equally
/// long, and `w` has at least `r + n_out` floats for every `r` in `x.rows`.
struct Layer<'a> {
    w: *const f32,
    bias: *const f32,
    x: Active<'a>,
    n_out: usize,
    out: *mut f32,
    relu: bool,
}

impl Layer<'_> {
    /// First output of chunk `c`: chunks are 8 apart, the last one ends at `n_out`.
    #[inline(always)]
    fn chunk_at(&self, c: usize) -> usize {
        (8 * c).min(self.n_out - 8)
    }

    /// Computes and stores chunks `first..first + P`, dealing the inputs to `S` partial sums.
    ///
    /// # Safety
    /// `self` satisfies the invariant of [`Layer`] and `first + P <= n_out.div_ceil(8)`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn pass<const P: usize, const S: usize>(&self, first: usize) {
        let at: [usize; P] = core::array::from_fn(|c| self.chunk_at(first + c));
        let zero = _mm256_setzero_ps();
        let mut acc = [[zero; P]; S];
        for (a, &j) in acc[0].iter_mut().zip(&at) {
            // SAFETY: j + 8 <= n_out = bias length (invariant); unaligned load.
            *a = unsafe { _mm256_loadu_ps(self.bias.add(j)) };
        }
        let step = |sum: &mut [__m256; P], r: u32, xi: &f32| {
            // SAFETY: `w` has n_out floats from r on (invariant) and j + 8 <= n_out keeps each
            // load inside them.
            unsafe {
                let xi = _mm256_broadcast_ss(xi);
                let row = self.w.add(r as usize);
                for (a, &j) in sum.iter_mut().zip(&at) {
                    *a = _mm256_fmadd_ps(xi, _mm256_loadu_ps(row.add(j)), *a);
                }
            }
        };
        let mut rows = self.x.rows.chunks_exact(S);
        let mut vals = self.x.vals.chunks_exact(S);
        for (r, v) in (&mut rows).zip(&mut vals) {
            for (sum, (&r, xi)) in acc.iter_mut().zip(r.iter().zip(v)) {
                step(sum, r, xi);
            }
        }
        for (sum, (&r, xi)) in acc
            .iter_mut()
            .zip(rows.remainder().iter().zip(vals.remainder()))
        {
            step(sum, r, xi);
        }
        let mut total = acc[0];
        if S == SPLIT {
            for c in 0..P {
                total[c] = _mm256_add_ps(
                    _mm256_add_ps(acc[0][c], acc[1][c]),
                    _mm256_add_ps(acc[2][c], acc[3][c]),
                );
            }
        }
        for (t, &j) in total.iter().zip(&at) {
            let v = if self.relu {
                _mm256_max_ps(*t, zero)
            } else {
                *t
            };
            // SAFETY: j + 8 <= n_out = length of `out` (invariant); unaligned store.
            unsafe { _mm256_storeu_ps(self.out.add(j), v) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;
    use std::vec::Vec;

    fn have() -> bool {
        crate::x86::cpu::has(crate::x86::cpu::FLOAT_KERNEL)
    }

    struct Rng(u64);
    impl Rng {
        fn f(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    /// Plain f64 reference of the layer (sums of at most a few hundred terms of size ~1).
    fn reference(w: &[f32], b: &[f32], x: &[f32], relu: bool) -> Vec<f64> {
        let n_out = b.len();
        (0..n_out)
            .map(|j| {
                let s = b[j] as f64
                    + (0..x.len())
                        .map(|i| x[i] as f64 * w[i * n_out + j] as f64)
                        .sum::<f64>();
                if relu {
                    s.max(0.0)
                } else {
                    s
                }
            })
            .collect()
    }

    #[test]
    fn active_matches_filter_for_every_length() {
        if !have() {
            return;
        }
        let mut rng = Rng(1);
        for n in 0..70 {
            let mut x: Vec<f32> = (0..n).map(|_| rng.f().max(0.0)).collect();
            if n > 3 {
                x[1] = -0.0;
                x[2] = f32::NAN;
            }
            let want: Vec<usize> = (0..n).filter(|&i| x[i] != 0.0).collect();
            for stride in [1usize, 9, 150] {
                let (mut rows, mut vals) = (vec![u32::MAX; n], vec![0.5f32; n]);
                // SAFETY: the CPU features were checked at the top of the test.
                let a = unsafe { active(&x, stride, &mut rows, &mut vals) };
                let got: Vec<usize> = a.rows.iter().map(|&r| r as usize / stride).collect();
                assert_eq!(got, want, "n {n}");
                assert!(a.rows.iter().all(|&r| (r as usize).is_multiple_of(stride)));
                for (&i, v) in want.iter().zip(a.vals) {
                    assert_eq!(v.to_bits(), x[i].to_bits());
                }
                // Too-short buffers keep the first ones.
                let (mut rows, mut vals) = (vec![0u32; n / 2], vec![0f32; n]);
                // SAFETY: as above.
                let a = unsafe { active(&x, stride, &mut rows, &mut vals) };
                let got: Vec<usize> = a.rows.iter().map(|&r| r as usize / stride).collect();
                assert_eq!(got, want[..got.len()]);
                assert_eq!(got.len(), want.len().min(n / 2));
            }
        }
        // Offsets that would not fit in u32 take the checked path (and are truncated there, but
        // `dense` then rejects rows past the weights).
        let x = [1.0f32; 9];
        let (mut rows, mut vals) = ([0u32; 9], [0f32; 9]);
        // SAFETY: as above.
        let a = unsafe { active(&x, 1 << 29, &mut rows, &mut vals) };
        assert_eq!(a.vals.len(), 9);
    }

    fn layer(w: &[f32], b: &[f32], x: &[f32], relu: bool) -> (Vec<f32>, Vec<f32>) {
        let n_out = b.len();
        let wb: Vec<[u8; 4]> = w.iter().map(|v| v.to_le_bytes()).collect();
        let bb: Vec<[u8; 4]> = b.iter().map(|v| v.to_le_bytes()).collect();
        let (mut rows, mut vals) = (vec![0u32; x.len()], vec![0f32; x.len()]);
        let mut out = vec![f32::NAN; n_out];
        let mut fallback = vec![f32::NAN; n_out];
        // SAFETY: callers check the CPU features first.
        unsafe {
            let a = active(x, n_out, &mut rows, &mut vals);
            dense_scalar(
                &wb,
                &bb,
                Active {
                    rows: a.rows,
                    vals: a.vals,
                },
                &mut fallback,
                relu,
            );
            dense(&wb, &bb, a, &mut out, relu);
        }
        (out, fallback)
    }

    #[test]
    fn fused_rounds_once_like_mul_add() {
        if !have() {
            return;
        }
        let mut rng = Rng(3);
        // 1 + 2^-12 squared is 1 + 2^-11 + 2^-24: the separate product loses the 2^-24.
        let e = 1.0 + f32::EPSILON * 2048.0;
        let mut cases = vec![(e, e, -1.0), (f32::MAX, 2.0, -f32::MAX), (0.0, -1.0, 0.0)];
        cases.extend((0..1000).map(|_| (rng.f(), rng.f(), rng.f())));
        for (a, b, c) in cases {
            // SAFETY: the CPU features were checked at the top of the test.
            let got = unsafe { fused(a, b, c) };
            assert_eq!(got.to_bits(), a.mul_add(b, c).to_bits(), "{a} * {b} + {c}");
        }
        assert_ne!((e * e - 1.0).to_bits(), e.mul_add(e, -1.0).to_bits());
    }

    #[test]
    fn dense_matches_reference_for_edge_shapes() {
        if !have() {
            return;
        }
        let mut rng = Rng(2);
        for n_in in [1usize, 2, 5, 8, 9, 33, 150] {
            for n_out in [
                1usize, 7, 8, 9, 15, 16, 17, 23, 24, 25, 31, 79, 80, 81, 150, 161,
            ] {
                let w: Vec<f32> = (0..n_in * n_out).map(|_| rng.f()).collect();
                let b: Vec<f32> = (0..n_out).map(|_| rng.f()).collect();
                let x: Vec<f32> = (0..n_in)
                    .map(|i| if i % 3 == 1 { 0.0 } else { rng.f() })
                    .collect();
                for relu in [false, true] {
                    let (out, fallback) = layer(&w, &b, &x, relu);
                    for (j, (r, (&o, &f))) in reference(&w, &b, &x, relu)
                        .iter()
                        .zip(out.iter().zip(&fallback))
                        .enumerate()
                    {
                        assert!(
                            (o as f64 - r).abs() < 1e-4,
                            "in {n_in} out {n_out} j {j}: {o} vs {r}"
                        );
                        // Order-preserving passes equal the scalar fallback bit for bit.
                        if n_out > 24 {
                            assert_eq!(o.to_bits(), f.to_bits(), "in {n_in} out {n_out} j {j}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn dense_tolerates_bad_rows_and_lengths() {
        if !have() {
            return;
        }
        let w = vec![[0u8; 4]; 16 * 3];
        let b = vec![1.0f32.to_le_bytes(); 16];
        let mut out = [0.0f32; 16];
        let vals = [1.0f32; 3];
        // Row 33 would read past the weights: the scalar fallback skips it.
        // SAFETY: the CPU features were checked at the top of the test.
        unsafe {
            dense(
                &w,
                &b,
                Active {
                    rows: &[0, 33, 32],
                    vals: &vals,
                },
                &mut out,
                false,
            )
        };
        assert_eq!(out, [1.0; 16]);
        // SAFETY: as above.
        unsafe {
            dense(
                &w,
                &b,
                Active {
                    rows: &[0, 16],
                    vals: &vals,
                },
                &mut out,
                true,
            )
        };
        assert_eq!(out, [1.0; 16]);
        let mut short = [0.0f32; 15];
        // SAFETY: as above.
        unsafe {
            dense(
                &w,
                &b,
                Active {
                    rows: &[0],
                    vals: &vals[..1],
                },
                &mut short,
                false,
            )
        };
        assert_eq!(short, [1.0; 15]);
    }
}
