//! int16-weight kernels (`vpmaddwd` with `i32` runs widened to `i64`).

#[allow(unused_imports)]
use super::*;

/// `out[j] = bias_j + sum_i w[j * n + i] * x[i]` in wrapping `i64` for output-major int16 weights
/// (`i64` LE biases): the portable result, bit for bit. Falls back to the scalar definition for
/// wrong lengths, `n < 16` other than 8, `n > MAX_I16_INPUTS`, or an activation of `-32768`.
#[target_feature(enable = "avx2")]
pub(crate) fn dense_i16(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i64]) {
    let n_in = x.len();
    if !fits(weights, 2, bias, 8, n_in, out.len())
        || !(n_in == 8 || (16..=MAX_I16_INPUTS).contains(&n_in))
        || x.contains(&i16::MIN)
    {
        return dense_i16_scalar(weights, bias, x, out);
    }
    if n_in == 8 {
        return dense_i16_in8(weights, bias, x, out);
    }
    let nch = n_in.div_ceil(16);
    let last_at = n_in - 16;
    // SAFETY: x[last_at..n_in] exists.
    let last = unsafe { _mm256_loadu_si256(x.as_ptr().add(last_at).cast()) };
    let last = _mm256_and_si256(last, skip_mask_i16(16 * nch - n_in));
    let k = I16Kernel {
        weights: weights.as_ptr(),
        x,
        nch,
        last_at,
        last,
        plan: 0,
    };
    // Flush plan: keep `i32` run sums while sum |a| per lane pair stays within the limit.
    let ones = _mm256_set1_epi16(1);
    let limit = _mm256_set1_epi32(I16_RUN_LIMIT);
    let mut plan = 0u64;
    let mut run = _mm256_setzero_si256();
    for c in 0..nch {
        // |a| <= 32767 (no -32768), so pair sums are at most 65534.
        let pairs = _mm256_madd_epi16(_mm256_abs_epi16(k.chunk(c).0), ones);
        let grown = _mm256_add_epi32(run, pairs);
        if c > 0 && _mm256_movemask_epi8(_mm256_cmpgt_epi32(grown, limit)) != 0 {
            plan |= 1 << (c - 1);
            run = pairs;
        } else {
            run = grown;
        }
    }
    let k = I16Kernel {
        plan: plan | 1 << (nch - 1),
        ..k
    };
    let blocks = RowBlocks::new(out.len());
    for j0 in blocks.starts() {
        {
            // SAFETY: j0 + 8 <= out.len() (`RowBlocks`), so rows j0..j0 + 8 exist (`fits`).
            let acc = unsafe { k.rows::<ROWS>(j0) };
            // SAFETY: rows j0..j0 + 8 <= out.len() have biases (`fits`).
            unsafe {
                store4_i64(out, bias, j0, [acc[0], acc[1], acc[2], acc[3]]);
                store4_i64(out, bias, j0 + 4, [acc[4], acc[5], acc[6], acc[7]]);
            }
        }
    }
    for j in blocks.singles {
        // SAFETY: j < out.len(), so row j exists.
        let acc = unsafe { k.rows::<1>(j) };
        out[j] = read_i64(bias, 8 * j).wrapping_add(hsum_i64(acc[0]));
    }
}

/// Writes `bias + sum of the four i64 lanes of v[r]` for rows `j..j + 4`.
///
/// # Safety
/// `j + 4 <= out.len()` and `bias.len() >= 8 * (j + 4)`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn store4_i64(out: &mut [i64], bias: &[u8], j: usize, v: [__m256i; 4]) {
    // [r0 lanes 0+1, r1 lanes 0+1 | r0 lanes 2+3, r1 lanes 2+3], likewise for r2 and r3.
    let t0 = _mm256_add_epi64(
        _mm256_unpacklo_epi64(v[0], v[1]),
        _mm256_unpackhi_epi64(v[0], v[1]),
    );
    let t1 = _mm256_add_epi64(
        _mm256_unpacklo_epi64(v[2], v[3]),
        _mm256_unpackhi_epi64(v[2], v[3]),
    );
    let s01 = _mm_add_epi64(
        _mm256_castsi256_si128(t0),
        _mm256_extracti128_si256::<1>(t0),
    );
    let s23 = _mm_add_epi64(
        _mm256_castsi256_si128(t1),
        _mm256_extracti128_si256::<1>(t1),
    );
    // SAFETY: rows j..j + 4 exist in `out` and `bias` (caller's contract); unaligned accesses.
    unsafe {
        let b = bias.as_ptr().add(8 * j);
        let o = out.as_mut_ptr().add(j);
        _mm_storeu_si128(o.cast(), _mm_add_epi64(s01, _mm_loadu_si128(b.cast())));
        _mm_storeu_si128(
            o.add(2).cast(),
            _mm_add_epi64(s23, _mm_loadu_si128(b.add(16).cast())),
        );
    }
}

/// Eight-input int16 layers (`x.len() == 8`, no `-32768`, `fits(..)` holds): one 32-byte load
/// holds two rows; their `vpmaddwd` pair sums are exact and are widened to `i64` right away.
#[target_feature(enable = "avx2")]
pub(super) fn dense_i16_in8(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i64]) {
    // SAFETY: x has 8 i16 = 16 bytes.
    let xx = _mm256_broadcastsi128_si256(unsafe { _mm_loadu_si128(x.as_ptr().cast()) });
    let w = weights.as_ptr();
    let blocks = RowBlocks::new(out.len());
    for j0 in blocks.starts() {
        let mut acc = [_mm256_setzero_si256(); ROWS];
        for (k, pair) in acc.chunks_exact_mut(2).enumerate() {
            // SAFETY: rows j0 + 2k and j0 + 2k + 1 (< j0 + 8 <= out.len(), `RowBlocks`) are the
            // 32 bytes at 16 * (j0 + 2k).
            let w16 = unsafe { _mm256_loadu_si256(w.add(16 * (j0 + 2 * k)).cast()) };
            let p = _mm256_madd_epi16(w16, xx);
            pair[0] = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(p));
            pair[1] = _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(p));
        }
        // SAFETY: rows j0..j0 + 8 <= out.len() have biases (`fits`).
        unsafe {
            store4_i64(out, bias, j0, [acc[0], acc[1], acc[2], acc[3]]);
            store4_i64(out, bias, j0 + 4, [acc[4], acc[5], acc[6], acc[7]]);
        }
    }
    for j in blocks.singles {
        let row = weights.get(16 * j..16 * j + 16).unwrap_or(&[]);
        let dot = row.chunks_exact(2).zip(x).fold(0i64, |s, (w, &a)| {
            s.wrapping_add(i16::from_le_bytes([w[0], w[1]]) as i64 * a as i64)
        });
        if let Some(o) = out.get_mut(j) {
            *o = read_i64(bias, 8 * j).wrapping_add(dot);
        }
    }
}

/// The int16 kernel for one layer (see [`dense_i16`] for its preconditions).
#[derive(Clone, Copy)]
pub(super) struct I16Kernel<'a> {
    weights: *const u8,
    x: &'a [i16],
    nch: usize,
    last_at: usize,
    last: __m256i,
    plan: u64,
}

impl I16Kernel<'_> {
    /// Activations of chunk `c` and the input index it starts at.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) fn chunk(&self, c: usize) -> (__m256i, usize) {
        if c + 1 < self.nch {
            // SAFETY: chunk c < nch - 1 ends at 16 * (c + 1) < x.len().
            let a = unsafe { _mm256_loadu_si256(self.x.as_ptr().add(16 * c).cast()) };
            (a, 16 * c)
        } else {
            (self.last, self.last_at)
        }
    }

    /// `i64x4` partial sums for rows `j0..j0 + R`.
    ///
    /// # Safety
    /// Rows `j0..j0 + R` exist in the weight matrix `self.weights` points to.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn rows<const R: usize>(&self, j0: usize) -> [__m256i; R] {
        let n_in = self.x.len();
        let zero = _mm256_setzero_si256();
        let mut wide = [zero; R];
        let mut narrow = [zero; R];
        // SAFETY: row j0 exists (contract), so its first byte is in the allocation.
        let base = unsafe { self.weights.add(2 * j0 * n_in) };
        for c in 0..self.nch {
            let (a, at) = self.chunk(c);
            for (r, n) in narrow.iter_mut().enumerate() {
                // SAFETY: `at + 16 <= n_in`: 32 bytes inside row j0 + r, which exists.
                let w = unsafe { _mm256_loadu_si256(base.add(2 * (r * n_in + at)).cast()) };
                *n = _mm256_add_epi32(*n, _mm256_madd_epi16(w, a));
            }
            if self.plan >> c & 1 != 0 {
                for (s, n) in wide.iter_mut().zip(narrow.iter_mut()) {
                    let lo = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(*n));
                    let hi = _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(*n));
                    *s = _mm256_add_epi64(*s, _mm256_add_epi64(lo, hi));
                    *n = zero;
                }
            }
        }
        wide
    }
}
