//! Requantization of hidden-layer accumulators, eight rows at a time.

#[allow(unused_imports)]
use super::*;

/// Hidden-layer requantization of eight accumulators at a time:
/// `out[j] = clamp(R(max(acc_j, 0); m_j, s), 0, act_max)` with `R` the rule of
/// [`requantize_i64`], the value `FixedMlp`'s portable code computes.
///
/// Requires (as `FixedMlp::new` validates) multipliers `> 0` and the layer's shift `s` in
/// `1..=62`; then for inputs in `[0, 2^32)` (an `i32` after the ReLU, or an int16 accumulator
/// checked by the caller) the product `v * m` is below 2^63 and non-negative, so unsigned 64-bit
/// lanes and logical shifts give the arithmetic result, and nothing overflows. `act_max` must be
/// in `0..=32767`.
#[derive(Clone, Copy)]
pub(super) struct Requant {
    /// `s - 1` as a shift count: `((p >> (s - 1)) + 1) >> 1` is `(p + 2^(s-1)) >> s`.
    count_m1: __m128i,
    /// `s - 33` when `s >= 33`: then only the high halves of the products matter.
    count_hi: Option<__m128i>,
    max32: __m256i,
}

impl Requant {
    /// The requantizer of a layer with shift `shift` (in `1..=62`).
    #[target_feature(enable = "avx2")]
    pub(super) fn new(act_max: i16, shift: u8) -> Self {
        let shift = i64::from(shift.clamp(1, 62));
        Self {
            count_m1: _mm_set_epi64x(0, shift - 1),
            count_hi: (shift >= 33).then(|| _mm_set_epi64x(0, shift - 33)),
            max32: _mm256_set1_epi32(act_max as i32),
        }
    }

    /// Requantizes rows `j0..j0 + 8` from `acc` into `out[j0..j0 + 8]`, returning how many of the
    /// rows flagged in `fresh` clamped. Not a `#[target_feature]` function so that it can be
    /// forced inline into the kernels.
    ///
    /// # Safety
    /// The CPU supports AVX2, `j0 + 8 <= out.len()` and `requant.len() >= 2 * (j0 + 8)`.
    #[inline(always)]
    pub(super) unsafe fn eight<const RELU: bool>(
        &self,
        requant: &[u8],
        j0: usize,
        acc: __m256i,
        fresh: i32,
        out: &mut [i16],
    ) -> u32 {
        // SAFETY: AVX2 is available (contract) for every intrinsic below; the memory accesses
        // are justified where they happen.
        unsafe { self.eight_avx2::<RELU>(requant, j0, acc, fresh, out) }
    }

    /// The body of [`Requant::eight`] (same contract).
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn eight_avx2<const RELU: bool>(
        &self,
        requant: &[u8],
        j0: usize,
        acc: __m256i,
        fresh: i32,
        out: &mut [i16],
    ) -> u32 {
        let one64 = _mm256_set1_epi64x(1);
        let zero = _mm256_setzero_si256();
        // SAFETY: the eight `i16` multipliers occupy bytes 2 * j0 .. 2 * j0 + 16 <=
        // requant.len() (contract); unaligned load. Validated multipliers are positive, so
        // zero extension equals sign extension.
        let m = _mm256_cvtepu16_epi32(unsafe {
            _mm_loadu_si128(requant.as_ptr().add(REQUANT_MULTIPLIER_BYTES * j0).cast())
        });
        // With RELU the lanes are i32 accumulators; without, unsigned values below 2^32 whose ReLU
        // was applied by the caller. Either way `vpmuludq` sees factors below 2^32 and 2^16.
        let v = if RELU {
            _mm256_max_epi32(acc, zero)
        } else {
            acc
        };
        let pe = _mm256_mul_epu32(v, m);
        let po = _mm256_mul_epu32(_mm256_srli_epi64::<32>(v), _mm256_srli_epi64::<32>(m));
        if let Some(count_hi) = self.count_hi {
            // The shift is at least 33: p >> (s - 1) == (p >> 32) >> (s - 33), and p >> 32
            // (below 2^16) is the high half of each product, so one 32-bit shift does all eight.
            let hi = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(pe), po);
            let q = _mm256_srl_epi32(hi, count_hi);
            let r = _mm256_srli_epi32::<1>(_mm256_add_epi32(q, _mm256_set1_epi32(1)));
            let c = _mm256_min_epi32(r, self.max32);
            let kept = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(c, r)));
            let packed =
                _mm_packs_epi32(_mm256_castsi256_si128(c), _mm256_extracti128_si256::<1>(c));
            // SAFETY: out[j0..j0 + 8] exists (contract); unaligned store.
            unsafe { _mm_storeu_si128(out.as_mut_ptr().add(j0).cast(), packed) };
            let over = !kept & fresh & 0xff;
            return if over == 0 { 0 } else { over.count_ones() };
        }
        let re = _mm256_srl_epi64(pe, self.count_m1);
        let ro = _mm256_srl_epi64(po, self.count_m1);
        let re = _mm256_srli_epi64::<1>(_mm256_add_epi64(re, one64));
        let ro = _mm256_srli_epi64::<1>(_mm256_add_epi64(ro, one64));
        // Results in row order: low and high 32-bit halves (values are below 2^62).
        let lo = _mm256_blend_epi32::<0b1010_1010>(re, _mm256_slli_epi64::<32>(ro));
        let hi = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(re), ro);
        // A non-zero high half saturates the low half, then an unsigned min clamps.
        let lo = _mm256_or_si256(
            lo,
            _mm256_xor_si256(_mm256_cmpeq_epi32(hi, zero), _mm256_set1_epi32(-1)),
        );
        let r = _mm256_min_epu32(lo, self.max32);
        let kept = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(r, lo)));
        let packed = _mm_packs_epi32(_mm256_castsi256_si128(r), _mm256_extracti128_si256::<1>(r));
        // SAFETY: out[j0..j0 + 8] exists (contract); unaligned store.
        unsafe { _mm_storeu_si128(out.as_mut_ptr().add(j0).cast(), packed) };
        // Clamps are rare: keep the bit count (no POPCNT assumed) off the common path.
        let over = !kept & fresh & 0xff;
        if over == 0 {
            0
        } else {
            over.count_ones()
        }
    }
}

/// [`Requant`] over whole slices (blocks of eight, an overlapping last block, scalar below
/// eight), returning the number of clamps: the kernel tests' view of the fused requantization.
#[cfg(test)]
#[target_feature(enable = "avx2")]
pub(super) fn requant_hidden_i8(acc: &[i32], requant: &[u8], act_max: i16, out: &mut [i16]) -> u32 {
    let n = out.len().min(acc.len());
    let blocks = RowBlocks::new(n);
    let mut clamps = 0;
    let Some(shift) = blob_shift(requant, n).filter(|_| n >= ROWS) else {
        for (j, &a) in acc[..n].iter().enumerate() {
            clamps += requant1(requant, j, a, act_max, out);
        }
        return clamps;
    };
    let k = Requant::new(act_max, shift);
    for j0 in blocks.starts() {
        // SAFETY: j0 + 8 <= n (`RowBlocks`), which bounds `acc`, `out` and the records.
        unsafe {
            let v = _mm256_loadu_si256(acc.as_ptr().add(j0).cast());
            clamps += k.eight::<true>(requant, j0, v, blocks.fresh(j0), out);
        }
    }
    for j in blocks.singles.clone() {
        clamps += requant1(requant, j, acc[j], act_max, out);
    }
    clamps
}

/// Hidden-layer requantization of int16 accumulators: `out[j] = clamp(R(max(acc[j], 0); m_j,
/// s_j), 0, act_max)` with the rule of `requantize_i128`, returning the number of clamps. Blocks
/// of eight whose values (after the ReLU) are below 2^32 go through [`Requant`] (exact there: the
/// products stay below 2^63); other rows use the scalar 128-bit rule. Same record requirements as
/// [`Requant`].
#[target_feature(enable = "avx2")]
pub(crate) fn requant_hidden_i16(
    acc: &[i64],
    requant: &[u8],
    act_max: i16,
    out: &mut [i16],
) -> u32 {
    let n = out.len().min(acc.len());
    let mut clamps = 0u32;
    let scalar = |j: usize, out: &mut [i16], clamps: &mut u32| {
        if let (Some(o), Some((m, shift))) = (out.get_mut(j), record(requant, j)) {
            *o = requant_hidden_wide(acc[j].max(0), m, shift, act_max as i64, clamps) as i16;
        }
    };
    let Some(shift) = blob_shift(requant, n).filter(|_| n >= ROWS) else {
        for j in 0..n {
            scalar(j, out, &mut clamps);
        }
        return clamps;
    };
    let k = Requant::new(act_max, shift);
    let blocks = RowBlocks::new(n);
    let zero = _mm256_setzero_si256();
    for j0 in blocks.starts() {
        // SAFETY: j0 + 8 <= n <= acc.len() (`RowBlocks`); unaligned loads.
        let (a, b) = unsafe {
            let p = acc.as_ptr().add(j0);
            (
                _mm256_loadu_si256(p.cast()),
                _mm256_loadu_si256(p.add(4).cast()),
            )
        };
        // ReLU in i64 (no vpmaxsq in AVX2): clear negative lanes.
        let a = _mm256_andnot_si256(_mm256_cmpgt_epi64(zero, a), a);
        let b = _mm256_andnot_si256(_mm256_cmpgt_epi64(zero, b), b);
        let fresh = blocks.fresh(j0);
        let high = _mm256_srli_epi64::<32>(_mm256_or_si256(a, b));
        if _mm256_testz_si256(high, high) == 0 {
            for r in 0..ROWS {
                if fresh >> r & 1 != 0 {
                    scalar(j0 + r, out, &mut clamps);
                }
            }
            continue;
        }
        // All eight are in [0, 2^32): their low halves, in row order, as u32x8.
        let a = _mm256_permute4x64_epi64::<0b00_00_10_00>(_mm256_shuffle_epi32::<0b10_00_10_00>(a));
        let b = _mm256_permute4x64_epi64::<0b10_00_00_00>(_mm256_shuffle_epi32::<0b10_00_10_00>(b));
        let v = _mm256_blend_epi32::<0b1111_0000>(a, b);
        // SAFETY: AVX2 code; j0 + 8 <= n <= out.len() and the records of all n rows exist.
        clamps += unsafe { k.eight::<false>(requant, j0, v, fresh, out) };
    }
    for j in blocks.singles.clone() {
        scalar(j, out, &mut clamps);
    }
    clamps
}
