//! Explicit AVX2 kernels for host-side fixed-point inference (x86-64, chosen at run time by
//! `cpu`).
//!
//! Every kernel computes exactly what the portable code in [`crate::fixed`] computes; integer
//! arithmetic has no rounding, so the only things to get right are lane widths and wrap-around:
//!
//! - **int8 weights, activations in `0..=127`** (hidden layers of 8-bit models): activations are
//!   packed to bytes and multiplied with `vpmaddubsw` (32 multiply-adds per instruction into
//!   `i16` pair sums). Each pair sum is at most `128 * 254` in magnitude, so it never saturates.
//!   Pair sums of consecutive 32-input chunks are added in `i16` (wrapping) and widened to `i32`
//!   with `vpmaddwd` only when the exact sum could leave the `i16` range: a run of chunks is kept
//!   narrow while, in every lane, the activations feeding that lane add up to at most 256
//!   (`|sum| <= 128 * 256 = 32768`, and the positive side is `127 * 256 < 32767`). The plan is made
//!   once per layer from the activations alone, so it is exact for any weights.
//! - **int8 weights, `i16` activations**: weights are sign-extended and multiplied with
//!   `vpmaddwd`; sums wrap in `i32` exactly like the portable code.
//! - **int16 weights**: `vpmaddwd` pair sums (exact unless both operands are `-32768`, which no
//!   activation is; the kernel falls back otherwise) are added in `i32` over runs whose lanes
//!   cannot overflow (sum of `|activation|` at most 65535, times `|w| <= 32768`), then widened to
//!   `i64`.
//!
//! Rows are processed eight at a time so one activation load serves eight rows and the eight
//! horizontal sums are done together with `vphaddd`. A row's last chunk is loaded so that it ends
//! at the row's end (overlapping the previous chunk) with the already-counted activation lanes
//! zeroed, so no load ever reads past a row, let alone past the weight slice. A final partial
//! group of rows likewise overlaps the previous group (recomputing, and rewriting, identical
//! values; its clamps are counted only for the new rows). Weights are read in place: nothing is
//! copied or widened in memory; the only scratch is the byte copy of the activations.
//!
//! Hidden int8 layers requantize each block of eight rows as soon as its sums are ready
//! ([`Requant`], one variable 64-bit shift per lane via `((p >> (s - 1)) + 1) >> 1`), so the
//! requantization's shuffles and shifts overlap the next block's multiply-adds. int16 layers
//! requantize in scalar code (the products need up to 94 bits), with a 64-bit fast path.
//!
//! On the Zen-class host these were tuned on, `vpmaddubsw` and `vpmaddwd` issue on a single
//! pipe at one `ymm` per two cycles, which bounds the int8 network at about 1150 such
//! instructions, i.e. roughly 2300 cycles per inference.

use core::arch::x86_64::*;

use crate::fixed_scheme::{
    int8_bias_exponent, requant_bytes, requant_hidden_wide, requant_record, requantize_i64,
    FixedScheme, Int8, REQUANT_MULTIPLIER_BYTES,
};

/// Rows per register block.
pub(super) const ROWS: usize = 8;
/// The byte path plans its flushes in a `u64`, one bit per 32-input chunk.
pub(super) const MAX_U8_INPUTS: usize = 64 * 32;
/// The int16 path plans its flushes in a `u64`, one bit per 16-input chunk.
pub(super) const MAX_I16_INPUTS: usize = 64 * 16;
/// Largest per-lane activation sum for which an `i16` run sum of `vpmaddubsw` results is exact.
pub(super) const U8_RUN_LIMIT: i16 = 256;
/// Largest per-lane `|activation|` sum for which an `i32` run sum of int16 products is exact.
pub(super) const I16_RUN_LIMIT: i32 = 65535;

/// Row `j`'s int8 bias, [`Int8::bias`] truncated to the `i32` accumulator (0 unless the blob
/// holds the row's mantissa and the exponent byte).
#[inline(always)]
pub(super) fn bias_i8(bias: &[u8], j: usize) -> i32 {
    if bias.len() > 2 * j + 2 {
        Int8::bias(bias, j) as i32
    } else {
        0
    }
}

/// Row `j`'s multiplier and the layer's shift ([`requant_record`]), if the requant blob holds
/// them (validated blobs do).
#[inline(always)]
pub(super) fn record(requant: &[u8], j: usize) -> Option<(i32, u8)> {
    (requant.len() > REQUANT_MULTIPLIER_BYTES * (j + 1)).then(|| requant_record(requant, j))
}

/// The layer's shift, if the requant blob holds `n` multipliers and it.
#[inline(always)]
pub(super) fn blob_shift(requant: &[u8], n: usize) -> Option<u8> {
    (requant.len() >= requant_bytes(n)).then(|| requant[requant.len() - 1])
}

#[inline(always)]
pub(super) fn read_i64(bytes: &[u8], at: usize) -> i64 {
    let mut b = [0u8; 8];
    if let Some(src) = bytes.get(at..at + 8) {
        b.copy_from_slice(src);
    }
    i64::from_le_bytes(b)
}

/// True when `weights` holds `n_in * n_out` weights of `wbytes` and `bias` `n_out` biases.
pub(super) fn fits(
    weights: &[u8],
    wbytes: usize,
    bias: &[u8],
    bbytes: usize,
    n_in: usize,
    n_out: usize,
) -> bool {
    let w = n_in.checked_mul(n_out).and_then(|n| n.checked_mul(wbytes));
    let b = n_out.checked_mul(bbytes);
    w == Some(weights.len()) && b.is_some_and(|b| bias.len() >= b)
}

/// The portable definition: `out[j] = bias_j + sum_i w[j * n + i] * x[i]` with wrapping `i32`.
#[cfg(test)]
pub(super) fn dense_i8_scalar(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i32]) {
    let n = x.len();
    for (j, o) in out.iter_mut().enumerate() {
        let row = weights.get(j * n..(j + 1) * n).unwrap_or(&[]);
        let dot = row.iter().zip(x).fold(0i32, |s, (&w, &a)| {
            s.wrapping_add(w as i8 as i32 * a as i32)
        });
        *o = bias_i8(bias, j).wrapping_add(dot);
    }
}

/// The portable definition for int16 weights: wrapping `i64` sums.
pub(crate) fn dense_i16_scalar(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i64]) {
    let n = x.len();
    for (j, o) in out.iter_mut().enumerate() {
        let row = weights.get(2 * j * n..2 * (j + 1) * n).unwrap_or(&[]);
        let dot = row.chunks_exact(2).zip(x).fold(0i64, |s, (w, &a)| {
            s.wrapping_add(i16::from_le_bytes([w[0], w[1]]) as i64 * a as i64)
        });
        *o = read_i64(bias, 8 * j).wrapping_add(dot);
    }
}

/// Byte mask for a 32-lane chunk: lanes `< skip` zero, the rest all ones.
#[target_feature(enable = "avx2")]
pub(super) fn skip_mask_u8(skip: usize) -> __m256i {
    let idx = _mm256_setr_epi8(
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    );
    _mm256_cmpgt_epi8(idx, _mm256_set1_epi8(skip as i8 - 1))
}

/// Mask for a 16-lane `i16` chunk: lanes `< skip` zero, the rest all ones.
#[target_feature(enable = "avx2")]
pub(super) fn skip_mask_i16(skip: usize) -> __m256i {
    let idx = _mm256_setr_epi8(
        0, 0, 1, 0, 2, 0, 3, 0, 4, 0, 5, 0, 6, 0, 7, 0, 8, 0, 9, 0, 10, 0, 11, 0, 12, 0, 13, 0, 14,
        0, 15, 0,
    );
    _mm256_cmpgt_epi16(idx, _mm256_set1_epi16(skip as i16 - 1))
}

/// Sums of eight `i32x8` accumulators, in row order, as two `i32x4` (rows 0-3 and 4-7).
#[target_feature(enable = "avx2")]
pub(super) fn hsum8_i32(v: &[__m256i; ROWS]) -> (__m128i, __m128i) {
    let h01 = _mm256_hadd_epi32(v[0], v[1]);
    let h23 = _mm256_hadd_epi32(v[2], v[3]);
    let h45 = _mm256_hadd_epi32(v[4], v[5]);
    let h67 = _mm256_hadd_epi32(v[6], v[7]);
    // Low half: rows 0-3 over lanes 0-3; high half: the same rows over lanes 4-7.
    let g0 = _mm256_hadd_epi32(h01, h23);
    let g1 = _mm256_hadd_epi32(h45, h67);
    (
        _mm_add_epi32(
            _mm256_castsi256_si128(g0),
            _mm256_extracti128_si256::<1>(g0),
        ),
        _mm_add_epi32(
            _mm256_castsi256_si128(g1),
            _mm256_extracti128_si256::<1>(g1),
        ),
    )
}

/// Sum of the eight `i32` lanes, wrapping.
#[target_feature(enable = "avx2")]
pub(super) fn hsum_i32(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// Sum of the four `i64` lanes, wrapping.
#[target_feature(enable = "avx2")]
pub(super) fn hsum_i64(v: __m256i) -> i64 {
    let s = _mm_add_epi64(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi64(s, _mm_unpackhi_epi64(s, s));
    _mm_cvtsi128_si64(s)
}

/// `bias + sums` for rows `j0..j0 + 8` (`i16` mantissas << the blob's exponent) as one `i32x8`.
///
/// # Safety
/// `bias.len() >= 2 * (j0 + 8)`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn with_bias8(bias: &[u8], j0: usize, sums: (__m128i, __m128i)) -> __m256i {
    // SAFETY: rows j0..j0 + 8 have `i16` mantissas (caller's contract); unaligned 16-byte load.
    let b = unsafe { _mm_loadu_si128(bias.as_ptr().add(2 * j0).cast()) };
    let count = _mm_cvtsi32_si128(int8_bias_exponent(bias) as i32);
    let b = _mm256_sll_epi32(_mm256_cvtepi16_epi32(b), count);
    _mm256_add_epi32(_mm256_set_m128i(sums.1, sums.0), b)
}

/// Where an int8 kernel delivers finished accumulators (bias included). Implementations are
/// `#[inline(always)]` so that they fuse into the kernel loops (a `#[target_feature]` function
/// cannot be forced inline).
pub(super) trait Sink {
    /// Rows `j0..j0 + 8`; bit `r` of `fresh` is set for rows not delivered before (a final
    /// block may overlap its predecessor).
    ///
    /// # Safety
    /// Only called from AVX2 code (so the CPU supports it), with `j0 + 8 <= n_out`.
    unsafe fn eight(&mut self, j0: usize, acc: __m256i, fresh: i32);
    /// Row `j < n_out`.
    fn one(&mut self, j: usize, acc: i32);
}

/// Stores the accumulators.
pub(super) struct ToI32<'a>(&'a mut [i32]);

impl Sink for ToI32<'_> {
    #[inline(always)]
    unsafe fn eight(&mut self, j0: usize, acc: __m256i, _fresh: i32) {
        // SAFETY: AVX2 is available and j0 + 8 <= n_out = self.0.len() (trait contract, and
        // `dense_i8` passes `out.len()` as `n_out`); unaligned store.
        unsafe { _mm256_storeu_si256(self.0.as_mut_ptr().add(j0).cast(), acc) }
    }

    #[inline(always)]
    fn one(&mut self, j: usize, acc: i32) {
        if let Some(o) = self.0.get_mut(j) {
            *o = acc;
        }
    }
}

/// Requantizes the accumulators of a hidden layer (see [`Requant`]) and counts clamps.
pub(super) struct Hidden<'a> {
    out: &'a mut [i16],
    requant: &'a [u8],
    /// The vector requantizer, when the blob holds every row's multiplier and the shift.
    k: Option<Requant>,
    act_max: i16,
    clamps: u32,
}

impl Sink for Hidden<'_> {
    #[inline(always)]
    unsafe fn eight(&mut self, j0: usize, acc: __m256i, fresh: i32) {
        if let Some(k) = self.k {
            // SAFETY: AVX2 is available (trait contract); j0 + 8 <= n_out = out.len() and the
            // multipliers of all n_out rows exist (`k` is only set then).
            self.clamps += unsafe { k.eight::<true>(self.requant, j0, acc, fresh, self.out) };
            return;
        }
        let mut v = [0i32; ROWS];
        // SAFETY: AVX2 is available; 8 i32 into an 8-element array, unaligned store.
        unsafe { _mm256_storeu_si256(v.as_mut_ptr().cast(), acc) };
        for (r, &a) in v.iter().enumerate() {
            if fresh >> r & 1 != 0 {
                self.clamps += requant1(self.requant, j0 + r, a, self.act_max, self.out);
            }
        }
    }

    #[inline(always)]
    fn one(&mut self, j: usize, acc: i32) {
        self.clamps += requant1(self.requant, j, acc, self.act_max, self.out);
    }
}

/// How the rows `0..n_out` are covered: blocks of eight starting at each `starts()` value (the
/// last may overlap the one before, recomputing identical values), then single rows `singles`.
pub(super) struct RowBlocks {
    full: usize,
    overlap: Option<usize>,
    overlap_fresh: i32,
    singles: core::ops::Range<usize>,
}

impl RowBlocks {
    fn new(n_out: usize) -> Self {
        let full = n_out / ROWS;
        let left = n_out - full * ROWS;
        if left >= 3 && full > 0 {
            Self {
                full,
                overlap: Some(n_out - ROWS),
                // The overlapping block starts 8 - left rows before the end of the full ones.
                overlap_fresh: (0xff << (ROWS - left)) & 0xff,
                singles: n_out..n_out,
            }
        } else {
            Self {
                full,
                overlap: None,
                overlap_fresh: 0xff,
                singles: full * ROWS..n_out,
            }
        }
    }

    /// First rows of the eight-row blocks; each satisfies `start + 8 <= n_out`.
    fn starts(&self) -> impl Iterator<Item = usize> {
        (0..self.full).map(|g| g * ROWS).chain(self.overlap)
    }

    /// Bit mask of the rows of the block at `j0` that no earlier block covered: all of them
    /// except in the overlapping block.
    #[inline(always)]
    fn fresh(&self, j0: usize) -> i32 {
        match self.overlap {
            Some(at) if at == j0 => self.overlap_fresh,
            _ => 0xff,
        }
    }
}

mod int16;
mod int8;
mod requant;
#[cfg(test)]
mod tests;

pub(crate) use int16::*;
pub(crate) use int8::*;
pub(crate) use requant::*;
