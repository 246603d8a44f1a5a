//! int8-weight kernels: the byte kernel (`vpmaddubsw`), the `i16`-activation kernel and the
//! 8-input first layer.

#[allow(unused_imports)]
use super::*;

/// `out[j] = bias_j + sum_i w[j * n + i] * x[i]` in wrapping `i32` for an output-major int8
/// matrix (`n = x.len()`, `out.len()` rows, biases `i16` LE): the portable result, bit for bit.
///
/// `scratch` (at least `x.len()` bytes) receives the activations as bytes when the byte kernel
/// applies. Slices of the wrong length fall back to the scalar definition.
#[target_feature(enable = "avx2")]
pub(crate) fn dense_i8(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    scratch: &mut [u8],
    out: &mut [i32],
) {
    let n_out = out.len();
    dense_i8_rows(weights, bias, x, scratch, n_out, &mut ToI32(out));
}

/// A hidden int8 layer: [`dense_i8`] followed by the requantization of [`Requant`] (ReLU,
/// rounding rule, clamp to `0..=act_max`) into `out`, fused per block of rows so that the
/// requantization overlaps the multiply-adds. Returns the number of clamps. Needs validated
/// records (see [`Requant`]); records missing at the end leave those rows untouched.
#[target_feature(enable = "avx2")]
pub(crate) fn dense_i8_hidden(
    weights: &[u8],
    bias: &[u8],
    requant: &[u8],
    act_max: i16,
    x: &[i16],
    scratch: &mut [u8],
    out: &mut [i16],
) -> u32 {
    let n_out = out.len();
    let mut sink = Hidden {
        k: blob_shift(requant, n_out).map(|shift| Requant::new(act_max, shift)),
        out,
        requant,
        act_max,
        clamps: 0,
    };
    dense_i8_rows(weights, bias, x, scratch, n_out, &mut sink);
    sink.clamps
}

/// Runs the best applicable int8 kernel over `n_out` rows, handing the results to `sink`.
#[target_feature(enable = "avx2")]
pub(super) fn dense_i8_rows(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    scratch: &mut [u8],
    n_out: usize,
    sink: &mut impl Sink,
) {
    let n_in = x.len();
    // The int8 bias blob is n_out i16 mantissas plus the exponent byte.
    if !fits(weights, 1, bias, 2, n_in, n_out) || bias.len() <= 2 * n_out {
        return dense_i8_scalar_rows(weights, bias, x, 0..n_out, sink);
    }
    if let Some(act) = scratch.get_mut(..n_in) {
        if (32..=MAX_U8_INPUTS).contains(&n_in) && pack_u7(x, act) {
            return dense_u8(weights, bias, act, n_out, sink);
        }
    }
    if n_in >= 16 {
        dense_i8_wd(weights, bias, x, n_out, sink)
    } else if n_in == 8 {
        dense_i8_in8(weights, bias, x, n_out, sink)
    } else {
        dense_i8_scalar_rows(weights, bias, x, 0..n_out, sink)
    }
}

/// Packs `x` into bytes if every value is in `0..=127`; returns whether it was.
#[target_feature(enable = "avx2")]
pub(super) fn pack_u7(x: &[i16], act: &mut [u8]) -> bool {
    let mut any = 0i16;
    let xs = x.chunks_exact(16);
    let xt = xs.remainder();
    let mut acts = act.chunks_exact_mut(16);
    let mut or = _mm256_setzero_si256();
    for (src, dst) in xs.zip(&mut acts) {
        // SAFETY: `src` is 16 `i16` (32 bytes) and `dst` 16 bytes; unaligned accesses.
        unsafe {
            let v = _mm256_loadu_si256(src.as_ptr().cast());
            or = _mm256_or_si256(or, v);
            let lo = _mm256_castsi256_si128(v);
            let hi = _mm256_extracti128_si256::<1>(v);
            _mm_storeu_si128(dst.as_mut_ptr().cast(), _mm_packus_epi16(lo, hi));
        }
    }
    for (d, &v) in acts.into_remainder().iter_mut().zip(xt) {
        any |= v;
        *d = v as u8;
    }
    // Lanes in 0..=127 have no bit above bit 6 (negative ones have the sign bit).
    let high = _mm256_and_si256(or, _mm256_set1_epi16(!0x7f));
    let clear = _mm256_movemask_epi8(_mm256_cmpeq_epi16(high, _mm256_setzero_si256())) == -1;
    clear && any & !0x7f == 0
}

/// The flush plan of the byte kernel: bit `c` set means "widen the `i16` run sums after chunk
/// `c`". A run is extended while every lane's activation sum stays within [`U8_RUN_LIMIT`].
#[target_feature(enable = "avx2")]
pub(super) fn plan_u8(act: &[u8], nch: usize, last: __m256i) -> u64 {
    let ones = _mm256_set1_epi8(1);
    let limit = _mm256_set1_epi16(U8_RUN_LIMIT);
    let mut run = _mm256_setzero_si256();
    let mut plan = 0u64;
    for c in 0..nch {
        let a = if c + 1 < nch {
            // SAFETY: chunk c < nch - 1 ends at 32 * (c + 1) <= 32 * (nch - 1) < act.len().
            unsafe { _mm256_loadu_si256(act.as_ptr().add(32 * c).cast()) }
        } else {
            last
        };
        // Pairwise sums of activations (each at most 254): exactly the pairs vpmaddubsw forms.
        let pairs = _mm256_maddubs_epi16(a, ones);
        let grown = _mm256_add_epi16(run, pairs);
        if c > 0 && _mm256_movemask_epi8(_mm256_cmpgt_epi16(grown, limit)) != 0 {
            plan |= 1 << (c - 1);
            run = pairs;
        } else {
            run = grown;
        }
    }
    plan | 1 << (nch - 1)
}

/// Byte kernel: activations in `0..=127` as bytes, `32 <= act.len() <= MAX_U8_INPUTS`, and
/// `fits(weights, 1, bias, 2, act.len(), n_out)`.
#[target_feature(enable = "avx2")]
pub(super) fn dense_u8(
    weights: &[u8],
    bias: &[u8],
    act: &[u8],
    n_out: usize,
    sink: &mut impl Sink,
) {
    let n_in = act.len();
    let nch = n_in.div_ceil(32);
    let last_at = n_in - 32;
    // SAFETY: bytes last_at..n_in exist.
    let last = unsafe { _mm256_loadu_si256(act.as_ptr().add(last_at).cast()) };
    let last = _mm256_and_si256(last, skip_mask_u8(32 * nch - n_in));
    let plan = plan_u8(act, nch, last);
    let k = U8Kernel {
        weights: weights.as_ptr(),
        n_in,
        nch,
        last_at,
        last,
        act,
        plan,
    };
    let blocks = RowBlocks::new(n_out);
    for j0 in blocks.starts() {
        // SAFETY: j0 + 8 <= n_out (`RowBlocks`) and `fits` holds, so rows j0..j0 + 8 and
        // their biases exist.
        let acc = unsafe { with_bias8(bias, j0, k.eight(j0)) };
        // SAFETY: this is AVX2 code and j0 + 8 <= n_out (`RowBlocks`).
        unsafe { sink.eight(j0, acc, blocks.fresh(j0)) };
    }
    for j in blocks.singles.clone() {
        // SAFETY: j < n_out, so row j exists.
        let acc = unsafe { k.one(j) };
        sink.one(j, bias_i8(bias, j).wrapping_add(acc));
    }
}

pub(super) struct U8Kernel<'a> {
    weights: *const u8,
    n_in: usize,
    nch: usize,
    last_at: usize,
    last: __m256i,
    act: &'a [u8],
    plan: u64,
}

impl U8Kernel<'_> {
    /// Runs rows `j0..j0 + R` and hands each run's widened `i32x8` partial sums to `flush`
    /// (once per run of the plan; the sums of all runs add up to the rows' dot products).
    ///
    /// # Safety
    /// Rows `j0..j0 + R` exist in the weight matrix `self.weights` points to.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn rows<const R: usize>(
        &self,
        j0: usize,
        mut flush: impl FnMut(&[__m256i; R]),
    ) {
        let ones = _mm256_set1_epi16(1);
        let zero = _mm256_setzero_si256();
        let mut narrow = [zero; R];
        // SAFETY: row j0 exists (contract), so its first byte is in the allocation.
        let base = unsafe { self.weights.add(j0 * self.n_in) };
        let mut step = |c: usize, a: __m256i, at: usize| {
            for (r, n) in narrow.iter_mut().enumerate() {
                // SAFETY: `at + 32 <= n_in`, so the load stays inside row j0 + r, which exists.
                let w = unsafe { _mm256_loadu_si256(base.add(r * self.n_in + at).cast()) };
                *n = _mm256_add_epi16(*n, _mm256_maddubs_epi16(a, w));
            }
            if self.plan >> c & 1 != 0 {
                let mut wide = [zero; R];
                for (w, n) in wide.iter_mut().zip(narrow.iter_mut()) {
                    *w = _mm256_madd_epi16(*n, ones);
                    *n = zero;
                }
                flush(&wide);
            }
        };
        for c in 0..self.nch - 1 {
            // SAFETY: chunk c < nch - 1 lies inside `act` (see `plan_u8`).
            let a = unsafe { _mm256_loadu_si256(self.act.as_ptr().add(32 * c).cast()) };
            step(c, a, 32 * c);
        }
        step(self.nch - 1, self.last, self.last_at);
    }

    /// Dot products of rows `j0..j0 + 8`, in row order.
    ///
    /// # Safety
    /// Rows `j0..j0 + 8` exist.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn eight(&self, j0: usize) -> (__m128i, __m128i) {
        let mut total = (_mm_setzero_si128(), _mm_setzero_si128());
        // SAFETY: forwarded contract.
        unsafe {
            self.rows::<ROWS>(j0, |wide| {
                let (lo, hi) = hsum8_i32(wide);
                total = (_mm_add_epi32(total.0, lo), _mm_add_epi32(total.1, hi));
            })
        };
        total
    }

    /// Dot product of row `j`.
    ///
    /// # Safety
    /// Row `j` exists.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn one(&self, j: usize) -> i32 {
        let mut total = 0i32;
        // SAFETY: forwarded contract.
        unsafe { self.rows::<1>(j, |wide| total = total.wrapping_add(hsum_i32(wide[0]))) };
        total
    }
}

/// Sign-extending kernel for `i16` activations, `n_in >= 16`, `fits(..)` holds.
#[target_feature(enable = "avx2")]
pub(super) fn dense_i8_wd(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    n_out: usize,
    sink: &mut impl Sink,
) {
    let n_in = x.len();
    let nch = n_in.div_ceil(16);
    let last_at = n_in - 16;
    // SAFETY: x[last_at..n_in] exists.
    let last = unsafe { _mm256_loadu_si256(x.as_ptr().add(last_at).cast()) };
    let last = _mm256_and_si256(last, skip_mask_i16(16 * nch - n_in));
    let w = weights.as_ptr();
    // Callers pass `j0 + acc.len() <= n_out`, so rows j0..j0 + acc.len() exist.
    let rows = |j0: usize, acc: &mut [__m256i]| {
        for c in 0..nch {
            let (a, at) = if c + 1 < nch {
                // SAFETY: chunk c < nch - 1 ends at 16 * (c + 1) < n_in.
                (
                    unsafe { _mm256_loadu_si256(x.as_ptr().add(16 * c).cast()) },
                    16 * c,
                )
            } else {
                (last, last_at)
            };
            for (r, s) in acc.iter_mut().enumerate() {
                // SAFETY: `at + 16 <= n_in`: 16 bytes inside row j0 + r, which exists.
                let w16 = unsafe { _mm_loadu_si128(w.add((j0 + r) * n_in + at).cast()) };
                *s = _mm256_add_epi32(*s, _mm256_madd_epi16(_mm256_cvtepi8_epi16(w16), a));
            }
        }
    };
    let blocks = RowBlocks::new(n_out);
    for j0 in blocks.starts() {
        let mut acc = [_mm256_setzero_si256(); ROWS];
        rows(j0, &mut acc);
        // SAFETY: j0 + 8 <= n_out (`RowBlocks`) and `fits` holds.
        let acc = unsafe { with_bias8(bias, j0, hsum8_i32(&acc)) };
        // SAFETY: this is AVX2 code and j0 + 8 <= n_out (`RowBlocks`).
        unsafe { sink.eight(j0, acc, blocks.fresh(j0)) };
    }
    for j in blocks.singles.clone() {
        let mut acc = [_mm256_setzero_si256()];
        rows(j, &mut acc);
        sink.one(j, bias_i8(bias, j).wrapping_add(hsum_i32(acc[0])));
    }
}

/// Eight-input layers: each 16-byte load holds two rows; `x.len() == 8`, `fits(..)` holds.
#[target_feature(enable = "avx2")]
pub(super) fn dense_i8_in8(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    n_out: usize,
    sink: &mut impl Sink,
) {
    // SAFETY: x has 8 i16 = 16 bytes.
    let xx = _mm256_broadcastsi128_si256(unsafe { _mm_loadu_si128(x.as_ptr().cast()) });
    let order = _mm256_set_epi32(7, 3, 6, 2, 5, 1, 4, 0);
    let w = weights.as_ptr();
    let blocks = RowBlocks::new(n_out);
    for j0 in blocks.starts() {
        {
            let mut p = [_mm256_setzero_si256(); 4];
            for (k, pk) in p.iter_mut().enumerate() {
                // SAFETY: rows j0 + 2k and j0 + 2k + 1 (< j0 + 8 <= out.len(), `RowBlocks`) are the 16 bytes
                // at 8 * (j0 + 2k).
                let w16 = unsafe { _mm_loadu_si128(w.add(8 * (j0 + 2 * k)).cast()) };
                // Lanes 0-3: row j0 + 2k, lanes 4-7: row j0 + 2k + 1.
                *pk = _mm256_madd_epi16(_mm256_cvtepi8_epi16(w16), xx);
            }
            let h01 = _mm256_hadd_epi32(p[0], p[1]);
            let h23 = _mm256_hadd_epi32(p[2], p[3]);
            // [r0, r2, r4, r6 | r1, r3, r5, r7] -> row order.
            let s = _mm256_permutevar8x32_epi32(_mm256_hadd_epi32(h01, h23), order);
            // SAFETY: j0 + 8 <= n_out and `fits` holds.
            let acc = unsafe {
                with_bias8(
                    bias,
                    j0,
                    (_mm256_castsi256_si128(s), _mm256_extracti128_si256::<1>(s)),
                )
            };
            // SAFETY: this is AVX2 code and j0 + 8 <= n_out (`RowBlocks`).
            unsafe { sink.eight(j0, acc, blocks.fresh(j0)) };
        }
    }
    dense_i8_scalar_rows(weights, bias, x, blocks.singles.clone(), sink);
}

/// The portable definition for the rows in `rows` only, handed to `sink` one by one.
pub(super) fn dense_i8_scalar_rows(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    rows: core::ops::Range<usize>,
    sink: &mut impl Sink,
) {
    let n = x.len();
    for j in rows {
        let row = weights.get(j * n..(j + 1) * n).unwrap_or(&[]);
        let dot = row.iter().zip(x).fold(0i32, |s, (&w, &a)| {
            s.wrapping_add(w as i8 as i32 * a as i32)
        });
        sink.one(j, bias_i8(bias, j).wrapping_add(dot));
    }
}

/// One row of [`requant8`], in scalar code; returns 1 if it clamped. Rows past `out` or its
/// records are skipped.
pub(super) fn requant1(requant: &[u8], j: usize, acc: i32, act_max: i16, out: &mut [i16]) -> u32 {
    let (Some(o), Some((m, shift))) = (out.get_mut(j), record(requant, j)) else {
        return 0;
    };
    let v = requantize_i64((acc as i64).max(0), m, shift);
    if v > act_max as i64 {
        *o = act_max;
        1
    } else {
        *o = v.max(0) as i16;
        0
    }
}
