//! Explicit AVX2 kernels for host-side fixed-point inference (x86-64, `std` only).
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
//! Hidden int8 layers requantise each block of eight rows as soon as its sums are ready
//! ([`Requant`], one variable 64-bit shift per lane via `((p >> (s - 1)) + 1) >> 1`), so the
//! requantisation's shuffles and shifts overlap the next block's multiply-adds. int16 layers
//! requantise in scalar code (the products need up to 94 bits), with a 64-bit fast path.
//!
//! On the Zen-class host these were tuned on, `vpmaddubsw` and `vpmaddwd` issue on a single
//! pipe at one `ymm` per two cycles, which bounds the int8 network at about 1150 such
//! instructions, i.e. roughly 2300 cycles per inference.

use core::arch::x86_64::*;

use crate::fixed::{requant_hidden_wide, requantize_i64, REQUANT_RECORD_BYTES};

/// Rows per register block.
const ROWS: usize = 8;
/// The byte path plans its flushes in a `u64`, one bit per 32-input chunk.
const MAX_U8_INPUTS: usize = 64 * 32;
/// The int16 path plans its flushes in a `u64`, one bit per 16-input chunk.
const MAX_I16_INPUTS: usize = 64 * 16;
/// Largest per-lane activation sum for which an `i16` run sum of `vpmaddubsw` results is exact.
const U8_RUN_LIMIT: i16 = 256;
/// Largest per-lane `|activation|` sum for which an `i32` run sum of int16 products is exact.
const I16_RUN_LIMIT: i32 = 65535;

#[inline(always)]
fn read_i32(bytes: &[u8], at: usize) -> i32 {
    match bytes.get(at..at + 4) {
        Some(b) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        None => 0,
    }
}

#[inline(always)]
fn read_i64(bytes: &[u8], at: usize) -> i64 {
    let mut b = [0u8; 8];
    if let Some(src) = bytes.get(at..at + 8) {
        b.copy_from_slice(src);
    }
    i64::from_le_bytes(b)
}

/// True when `weights` holds `n_in * n_out` weights of `wbytes` and `bias` `n_out` biases.
fn fits(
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
fn dense_i8_scalar(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i32]) {
    let n = x.len();
    for (j, o) in out.iter_mut().enumerate() {
        let row = weights.get(j * n..(j + 1) * n).unwrap_or(&[]);
        let dot = row.iter().zip(x).fold(0i32, |s, (&w, &a)| {
            s.wrapping_add(w as i8 as i32 * a as i32)
        });
        *o = read_i32(bias, 4 * j).wrapping_add(dot);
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
fn skip_mask_u8(skip: usize) -> __m256i {
    let idx = _mm256_setr_epi8(
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    );
    _mm256_cmpgt_epi8(idx, _mm256_set1_epi8(skip as i8 - 1))
}

/// Mask for a 16-lane `i16` chunk: lanes `< skip` zero, the rest all ones.
#[target_feature(enable = "avx2")]
fn skip_mask_i16(skip: usize) -> __m256i {
    let idx = _mm256_setr_epi8(
        0, 0, 1, 0, 2, 0, 3, 0, 4, 0, 5, 0, 6, 0, 7, 0, 8, 0, 9, 0, 10, 0, 11, 0, 12, 0, 13, 0, 14,
        0, 15, 0,
    );
    _mm256_cmpgt_epi16(idx, _mm256_set1_epi16(skip as i16 - 1))
}

/// Sums of eight `i32x8` accumulators, in row order, as two `i32x4` (rows 0-3 and 4-7).
#[target_feature(enable = "avx2")]
fn hsum8_i32(v: &[__m256i; ROWS]) -> (__m128i, __m128i) {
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
fn hsum_i32(v: __m256i) -> i32 {
    let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
    let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
    _mm_cvtsi128_si32(s)
}

/// Sum of the four `i64` lanes, wrapping.
#[target_feature(enable = "avx2")]
fn hsum_i64(v: __m256i) -> i64 {
    let s = _mm_add_epi64(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
    let s = _mm_add_epi64(s, _mm_unpackhi_epi64(s, s));
    _mm_cvtsi128_si64(s)
}

/// `bias + sums` for rows `j0..j0 + 8` as one `i32x8`.
///
/// # Safety
/// `bias.len() >= 4 * (j0 + 8)`.
#[target_feature(enable = "avx2")]
unsafe fn with_bias8(bias: &[u8], j0: usize, sums: (__m128i, __m128i)) -> __m256i {
    // SAFETY: rows j0..j0 + 8 have biases (caller's contract); unaligned load.
    let b = unsafe { _mm256_loadu_si256(bias.as_ptr().add(4 * j0).cast()) };
    _mm256_add_epi32(_mm256_set_m128i(sums.1, sums.0), b)
}

/// Where an int8 kernel delivers finished accumulators (bias included). Implementations are
/// `#[inline(always)]` so that they fuse into the kernel loops (a `#[target_feature]` function
/// cannot be forced inline).
trait Sink {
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
struct ToI32<'a>(&'a mut [i32]);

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

/// Requantises the accumulators of a hidden layer (see [`Requant`]) and counts clamps.
struct Hidden<'a> {
    out: &'a mut [i16],
    requant: &'a [u8],
    records_fit: bool,
    act_max: i16,
    k: Requant,
    clamps: u32,
}

impl Sink for Hidden<'_> {
    #[inline(always)]
    unsafe fn eight(&mut self, j0: usize, acc: __m256i, fresh: i32) {
        if self.records_fit {
            // SAFETY: AVX2 is available (trait contract); j0 + 8 <= n_out = out.len() and the
            // records of all n_out rows exist (`records_fit`).
            self.clamps += unsafe { self.k.eight::<true>(self.requant, j0, acc, fresh, self.out) };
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
struct RowBlocks {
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

/// `out[j] = bias_j + sum_i w[j * n + i] * x[i]` in wrapping `i32` for an output-major int8
/// matrix (`n = x.len()`, `out.len()` rows, biases `i32` LE): the portable result, bit for bit.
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

/// A hidden int8 layer: [`dense_i8`] followed by the requantisation of [`Requant`] (ReLU,
/// rounding rule, clamp to `0..=act_max`) into `out`, fused per block of rows so that the
/// requantisation overlaps the multiply-adds. Returns the number of clamps. Needs validated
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
        records_fit: requant.len() >= REQUANT_RECORD_BYTES * n_out,
        out,
        requant,
        act_max,
        k: Requant::new(act_max),
        clamps: 0,
    };
    dense_i8_rows(weights, bias, x, scratch, n_out, &mut sink);
    sink.clamps
}

/// Runs the best applicable int8 kernel over `n_out` rows, handing the results to `sink`.
#[target_feature(enable = "avx2")]
fn dense_i8_rows(
    weights: &[u8],
    bias: &[u8],
    x: &[i16],
    scratch: &mut [u8],
    n_out: usize,
    sink: &mut impl Sink,
) {
    let n_in = x.len();
    if !fits(weights, 1, bias, 4, n_in, n_out) {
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
fn pack_u7(x: &[i16], act: &mut [u8]) -> bool {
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
fn plan_u8(act: &[u8], nch: usize, last: __m256i) -> u64 {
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
/// `fits(weights, 1, bias, 4, act.len(), n_out)`.
#[target_feature(enable = "avx2")]
fn dense_u8(weights: &[u8], bias: &[u8], act: &[u8], n_out: usize, sink: &mut impl Sink) {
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
        sink.one(j, read_i32(bias, 4 * j).wrapping_add(acc));
    }
}

struct U8Kernel<'a> {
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
    unsafe fn rows<const R: usize>(&self, j0: usize, mut flush: impl FnMut(&[__m256i; R])) {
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
    unsafe fn eight(&self, j0: usize) -> (__m128i, __m128i) {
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
    unsafe fn one(&self, j: usize) -> i32 {
        let mut total = 0i32;
        // SAFETY: forwarded contract.
        unsafe { self.rows::<1>(j, |wide| total = total.wrapping_add(hsum_i32(wide[0]))) };
        total
    }
}

/// Sign-extending kernel for `i16` activations, `n_in >= 16`, `fits(..)` holds.
#[target_feature(enable = "avx2")]
fn dense_i8_wd(weights: &[u8], bias: &[u8], x: &[i16], n_out: usize, sink: &mut impl Sink) {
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
        sink.one(j, read_i32(bias, 4 * j).wrapping_add(hsum_i32(acc[0])));
    }
}

/// Eight-input layers: each 16-byte load holds two rows; `x.len() == 8`, `fits(..)` holds.
#[target_feature(enable = "avx2")]
fn dense_i8_in8(weights: &[u8], bias: &[u8], x: &[i16], n_out: usize, sink: &mut impl Sink) {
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
fn dense_i8_scalar_rows(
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
        sink.one(j, read_i32(bias, 4 * j).wrapping_add(dot));
    }
}

/// One row of [`requant8`], in scalar code; returns 1 if it clamped. Rows past `out` or its
/// records are skipped.
fn requant1(requant: &[u8], j: usize, acc: i32, act_max: i16, out: &mut [i16]) -> u32 {
    let at = REQUANT_RECORD_BYTES * j;
    let (Some(o), Some(&shift)) = (out.get_mut(j), requant.get(at + 4)) else {
        return 0;
    };
    let v = requantize_i64((acc as i64).max(0), read_i32(requant, at), shift);
    if v > act_max as i64 {
        *o = act_max;
        1
    } else {
        *o = v.max(0) as i16;
        0
    }
}

/// Hidden-layer requantisation of eight accumulators at a time:
/// `out[j] = clamp(R(max(acc_j, 0); m_j, s_j), 0, act_max)` with `R` the rule of
/// [`requantize_i64`], the value `FixedMlp`'s portable code computes.
///
/// Requires (as `FixedMlp::new` validates) multipliers `> 0` and shifts in `1..=62`; then for
/// inputs in `[0, 2^32)` (an `i32` after the ReLU, or an int16 accumulator checked by the caller)
/// the product `v * m` is below 2^63 and non-negative, so unsigned 64-bit lanes and logical
/// shifts give the arithmetic result, and nothing overflows. `act_max` must be in `0..=32767`.
#[derive(Clone, Copy)]
struct Requant {
    s_all: __m256i,
    m_even: __m256i,
    m_odd_a: __m256i,
    m_odd_b: __m256i,
    s_even: __m256i,
    s_odd: __m256i,
    max32: __m256i,
}

impl Requant {
    #[target_feature(enable = "avx2")]
    fn new(act_max: i16) -> Self {
        // Each 128-bit half handles four records (20 bytes), loaded as `a` (record bytes 0..16) and
        // `b` (bytes 4..20). These shuffles gather multipliers and shifts into 64-bit lanes: records
        // 0 and 2 of the half ("even", matching `vpmuludq` on the even `i32` lanes) and 1 and 3.
        let m_even = _mm256_setr_epi8(
            0, 1, 2, 3, -1, -1, -1, -1, 10, 11, 12, 13, -1, -1, -1, -1, 0, 1, 2, 3, -1, -1, -1, -1,
            10, 11, 12, 13, -1, -1, -1, -1,
        );
        let m_odd_a = _mm256_setr_epi8(
            5, 6, 7, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 5, 6, 7, 8, -1, -1, -1, -1,
            -1, -1, -1, -1, -1, -1, -1, -1,
        );
        let m_odd_b = _mm256_setr_epi8(
            -1, -1, -1, -1, -1, -1, -1, -1, 11, 12, 13, 14, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
            -1, -1, 11, 12, 13, 14, -1, -1, -1, -1,
        );
        let s_even = _mm256_setr_epi8(
            0, -1, -1, -1, -1, -1, -1, -1, 10, -1, -1, -1, -1, -1, -1, -1, 0, -1, -1, -1, -1, -1,
            -1, -1, 10, -1, -1, -1, -1, -1, -1, -1,
        );
        let s_odd = _mm256_setr_epi8(
            5, -1, -1, -1, -1, -1, -1, -1, 15, -1, -1, -1, -1, -1, -1, -1, 5, -1, -1, -1, -1, -1,
            -1, -1, 15, -1, -1, -1, -1, -1, -1, -1,
        );
        // All four shifts of a half, as i32 lanes (from `b`: record k's shift is byte 5k).
        let s_all = _mm256_setr_epi8(
            0, -1, -1, -1, 5, -1, -1, -1, 10, -1, -1, -1, 15, -1, -1, -1, 0, -1, -1, -1, 5, -1, -1,
            -1, 10, -1, -1, -1, 15, -1, -1, -1,
        );
        Self {
            s_all,
            m_even,
            m_odd_a,
            m_odd_b,
            s_even,
            s_odd,
            max32: _mm256_set1_epi32(act_max as i32),
        }
    }

    /// Requantises rows `j0..j0 + 8` from `acc` into `out[j0..j0 + 8]`, returning how many of the
    /// rows flagged in `fresh` clamped. Not a `#[target_feature]` function so that it can be
    /// forced inline into the kernels.
    ///
    /// # Safety
    /// The CPU supports AVX2, `j0 + 8 <= out.len()` and `requant.len() >= 5 * (j0 + 8)`.
    #[inline(always)]
    unsafe fn eight<const RELU: bool>(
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
    unsafe fn eight_avx2<const RELU: bool>(
        &self,
        requant: &[u8],
        j0: usize,
        acc: __m256i,
        fresh: i32,
        out: &mut [i16],
    ) -> u32 {
        let Self {
            s_all,
            m_even,
            m_odd_a,
            m_odd_b,
            s_even,
            s_odd,
            max32,
        } = *self;
        let one8 = _mm256_set1_epi8(1);
        let one64 = _mm256_set1_epi64x(1);
        let zero = _mm256_setzero_si256();
        // SAFETY: the eight records occupy bytes 5 * j0 .. 5 * j0 + 40 <= requant.len(); the
        // last load ends exactly there.
        let (a, b) = unsafe {
            let r = requant.as_ptr().add(REQUANT_RECORD_BYTES * j0);
            (
                _mm256_loadu2_m128i(r.add(20).cast(), r.cast()),
                _mm256_loadu2_m128i(r.add(24).cast(), r.add(4).cast()),
            )
        };
        // With RELU the lanes are i32 accumulators; without, unsigned values below 2^32 whose ReLU
        // was applied by the caller. Either way `vpmuludq` sees factors below 2^32 and 2^31.
        let v = if RELU {
            _mm256_max_epi32(acc, zero)
        } else {
            acc
        };
        // Shift bytes minus one (shifts are >= 1): R = ((p >> (s - 1)) + 1) >> 1 is exactly
        // (p + 2^(s-1)) >> s, with one variable shift instead of two.
        let b1 = _mm256_sub_epi8(b, one8);
        let me = _mm256_shuffle_epi8(a, m_even);
        let mo = _mm256_or_si256(
            _mm256_shuffle_epi8(a, m_odd_a),
            _mm256_shuffle_epi8(b, m_odd_b),
        );
        let pe = _mm256_mul_epu32(v, me);
        let po = _mm256_mul_epu32(_mm256_srli_epi64::<32>(v), mo);
        // Shifts as i32 lanes in record order.
        let s8 = _mm256_shuffle_epi8(b, s_all);
        if _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpgt_epi32(
            s8,
            _mm256_set1_epi32(32),
        ))) == 0xff
        {
            // Every shift is at least 33: p >> (s - 1) == (p >> 32) >> (s - 33), and p >> 32 (below
            // 2^31) is the high half of each product, so one 32-bit variable shift does all eight.
            let hi = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(pe), po);
            let q = _mm256_srlv_epi32(hi, _mm256_sub_epi32(s8, _mm256_set1_epi32(33)));
            let r = _mm256_srli_epi32::<1>(_mm256_add_epi32(q, _mm256_set1_epi32(1)));
            let c = _mm256_min_epi32(r, max32);
            let kept = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(c, r)));
            let packed =
                _mm_packs_epi32(_mm256_castsi256_si128(c), _mm256_extracti128_si256::<1>(c));
            // SAFETY: out[j0..j0 + 8] exists (contract); unaligned store.
            unsafe { _mm_storeu_si128(out.as_mut_ptr().add(j0).cast(), packed) };
            let over = !kept & fresh & 0xff;
            return if over == 0 { 0 } else { over.count_ones() };
        }
        let re = _mm256_srlv_epi64(pe, _mm256_shuffle_epi8(b1, s_even));
        let ro = _mm256_srlv_epi64(po, _mm256_shuffle_epi8(b1, s_odd));
        let re = _mm256_srli_epi64::<1>(_mm256_add_epi64(re, one64));
        let ro = _mm256_srli_epi64::<1>(_mm256_add_epi64(ro, one64));
        // Results in record order: low and high 32-bit halves (values are below 2^62).
        let lo = _mm256_blend_epi32::<0b1010_1010>(re, _mm256_slli_epi64::<32>(ro));
        let hi = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(re), ro);
        // A non-zero high half saturates the low half, then an unsigned min clamps.
        let lo = _mm256_or_si256(
            lo,
            _mm256_xor_si256(_mm256_cmpeq_epi32(hi, zero), _mm256_set1_epi32(-1)),
        );
        let r = _mm256_min_epu32(lo, max32);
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
/// eight), returning the number of clamps: the kernel tests' view of the fused requantisation.
#[cfg(test)]
#[target_feature(enable = "avx2")]
fn requant_hidden_i8(acc: &[i32], requant: &[u8], act_max: i16, out: &mut [i16]) -> u32 {
    let n = out.len().min(acc.len());
    let blocks = RowBlocks::new(n);
    let mut clamps = 0;
    if requant.len() < REQUANT_RECORD_BYTES * n || n < ROWS {
        for (j, &a) in acc[..n].iter().enumerate() {
            clamps += requant1(requant, j, a, act_max, out);
        }
        return clamps;
    }
    let k = Requant::new(act_max);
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

/// Hidden-layer requantisation of int16 accumulators: `out[j] = clamp(R(max(acc[j], 0); m_j,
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
        let at = REQUANT_RECORD_BYTES * j;
        if let (Some(o), Some(&shift)) = (out.get_mut(j), requant.get(at + 4)) {
            let m = read_i32(requant, at);
            *o = requant_hidden_wide(acc[j].max(0), m, shift, act_max as i64, clamps) as i16;
        }
    };
    if n < ROWS || requant.len() < REQUANT_RECORD_BYTES * n {
        for j in 0..n {
            scalar(j, out, &mut clamps);
        }
        return clamps;
    }
    let k = Requant::new(act_max);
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
unsafe fn store4_i64(out: &mut [i64], bias: &[u8], j: usize, v: [__m256i; 4]) {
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
fn dense_i16_in8(weights: &[u8], bias: &[u8], x: &[i16], out: &mut [i64]) {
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
struct I16Kernel<'a> {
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
    fn chunk(&self, c: usize) -> (__m256i, usize) {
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
    unsafe fn rows<const R: usize>(&self, j0: usize) -> [__m256i; R] {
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;
    use std::vec::Vec;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 33) as u32
        }
        fn byte(&mut self) -> u8 {
            match self.next() % 9 {
                0 => 0x80,
                1 => 0x7f,
                _ => self.next() as u8,
            }
        }
    }

    fn have_avx2() -> bool {
        std::is_x86_feature_detected!("avx2")
    }

    /// Activations of the three kinds the kernels distinguish.
    fn acts(rng: &mut Rng, n: usize, kind: u32) -> Vec<i16> {
        (0..n)
            .map(|_| match kind {
                // Hidden 8-bit: half zeros, the rest 1..=127, some at the top.
                0 => match rng.next() % 4 {
                    0 | 1 => 0,
                    2 => 127,
                    _ => (rng.next() % 128) as i16,
                },
                // Small values: long runs stay narrow.
                1 => (rng.next() % 8) as i16,
                // Any i16 but -32768 (the int16 kernel's fast path), some extremes.
                _ => match rng.next() % 6 {
                    0 => i16::MAX,
                    1 => -i16::MAX,
                    _ => rng.next() as i16,
                },
            })
            .collect()
    }

    #[test]
    fn int8_kernels_match_scalar_for_edge_shapes() {
        if !have_avx2() {
            return;
        }
        let mut rng = Rng(3);
        let ins = [
            1, 7, 8, 9, 15, 16, 17, 31, 32, 33, 47, 48, 63, 64, 65, 100, 150, 257,
        ];
        let outs = [0, 1, 2, 3, 7, 8, 9, 10, 11, 15, 16, 17, 150];
        for &n_in in &ins {
            for &n_out in &outs {
                let w: Vec<u8> = (0..n_in * n_out).map(|_| rng.byte()).collect();
                let b: Vec<u8> = (0..4 * n_out).map(|_| rng.next() as u8).collect();
                for kind in 0..3 {
                    let x = acts(&mut rng, n_in, kind);
                    let mut want = vec![0i32; n_out];
                    dense_i8_scalar(&w, &b, &x, &mut want);
                    let mut got = vec![7i32; n_out];
                    let mut scratch = vec![0u8; n_in];
                    // SAFETY: AVX2 support was checked at the top of the test.
                    unsafe { dense_i8(&w, &b, &x, &mut scratch, &mut got) };
                    assert_eq!(got, want, "in {n_in} out {n_out} kind {kind}");
                }
            }
        }
    }

    #[test]
    fn fused_hidden_layer_matches_dense_then_requant() {
        if !have_avx2() {
            return;
        }
        let mut rng = Rng(7);
        for &n_in in &[8usize, 16, 40, 150] {
            for &n_out in &[1usize, 5, 8, 9, 10, 11, 13, 16, 17, 150] {
                let w: Vec<u8> = (0..n_in * n_out).map(|_| rng.byte()).collect();
                let b: Vec<u8> = (0..4 * n_out).map(|_| rng.next() as u8 & 0x0f).collect();
                let mut rec = Vec::new();
                for _ in 0..n_out {
                    rec.extend_from_slice(&((rng.next() >> 1).max(1) as i32).to_le_bytes());
                    rec.push(20 + (rng.next() % 20) as u8);
                }
                for (kind, act_max) in [(0u32, 127i16), (2, 32767)] {
                    let x = acts(&mut rng, n_in, kind);
                    let mut acc = vec![0i32; n_out];
                    dense_i8_scalar(&w, &b, &x, &mut acc);
                    let mut want = vec![0i16; n_out];
                    let mut want_clamps = 0;
                    for (j, &a) in acc.iter().enumerate() {
                        want_clamps += requant1(&rec, j, a, act_max, &mut want);
                    }
                    // Full records, then records one short (the checked per-row path).
                    for cut in [0usize, 1] {
                        let mut got = vec![-7i16; n_out];
                        let r = &rec[..rec.len() - cut];
                        // SAFETY: AVX2 support was checked at the top of the test.
                        let clamps = unsafe {
                            dense_i8_hidden(&w, &b, r, act_max, &x, &mut vec![0u8; n_in], &mut got)
                        };
                        let keep = if cut == 0 { n_out } else { n_out - 1 };
                        assert_eq!(
                            &got[..keep],
                            &want[..keep],
                            "in {n_in} out {n_out} cut {cut}"
                        );
                        if cut == 0 {
                            assert_eq!(clamps, want_clamps, "in {n_in} out {n_out}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn byte_kernel_is_exact_at_the_run_limit() {
        if !have_avx2() {
            return;
        }
        // All weights -128. Activations 127: every run is one chunk (pair sums -32512).
        // 64: two chunks per run reach exactly -32768. 65: two chunks would reach -33280, so
        // runs must stay one chunk long. 16 over 256 inputs: one run of eight chunks at -32768.
        for (fill, n_in) in [
            (127i16, 150usize),
            (64, 150),
            (65, 150),
            (65, 64),
            (16, 256),
            (13, 150),
            (1, 2048),
        ] {
            let n_out = 9;
            let w = vec![0x80u8; n_in * n_out];
            let b = vec![0u8; 4 * n_out];
            let x = vec![fill; n_in];
            let mut want = vec![0i32; n_out];
            dense_i8_scalar(&w, &b, &x, &mut want);
            let mut got = vec![0i32; n_out];
            let mut scratch = vec![0u8; n_in];
            // SAFETY: AVX2 support was checked at the top of the test.
            unsafe { dense_i8(&w, &b, &x, &mut scratch, &mut got) };
            assert_eq!(got, want, "fill {fill} n_in {n_in}");
            assert_eq!(want[0], -128 * fill as i32 * n_in as i32);
        }
        // Chunk 0 all 64, chunk 1 pairs (64, 65): a two-chunk run would hold 257 per lane,
        // i.e. -32896, just past the i16 range, so the kernel must widen in between.
        let (n_in, n_out) = (64, 8);
        let w = vec![0x80u8; n_in * n_out];
        let x: Vec<i16> = (0..n_in)
            .map(|i| 64 + (i >= 32 && i % 2 == 1) as i16)
            .collect();
        let mut want = vec![0i32; n_out];
        dense_i8_scalar(&w, &[0; 32], &x, &mut want);
        let mut got = vec![0i32; n_out];
        // SAFETY: AVX2 support was checked at the top of the test.
        unsafe { dense_i8(&w, &[0; 32], &x, &mut [0u8; 64], &mut got) };
        assert_eq!(got, want);
    }

    #[test]
    fn wrong_lengths_fall_back_to_scalar() {
        if !have_avx2() {
            return;
        }
        let x = [1i16; 40];
        let w = [1u8; 40 * 3 - 1];
        let b = [0u8; 12];
        let mut got = [0i32; 3];
        let mut want = [0i32; 3];
        dense_i8_scalar(&w, &b, &x, &mut want);
        // SAFETY: AVX2 support was checked at the top of the test.
        unsafe { dense_i8(&w, &b, &x, &mut [0u8; 40], &mut got) };
        assert_eq!(got, want);
        let mut got16 = [0i64; 3];
        let mut want16 = [0i64; 3];
        dense_i16_scalar(&w, &b, &x, &mut want16);
        // SAFETY: as above.
        unsafe { dense_i16(&w, &b, &x, &mut got16) };
        assert_eq!(got16, want16);
    }

    #[test]
    fn int16_kernel_matches_scalar_for_edge_shapes() {
        if !have_avx2() {
            return;
        }
        let mut rng = Rng(5);
        let ins = [1, 8, 15, 16, 17, 31, 32, 33, 150, 300];
        let outs = [0, 1, 2, 3, 7, 8, 9, 11, 16, 17, 150];
        for &n_in in &ins {
            for &n_out in &outs {
                let w: Vec<u8> = (0..2 * n_in * n_out).map(|_| rng.byte()).collect();
                let b: Vec<u8> = (0..8 * n_out).map(|_| rng.next() as u8).collect();
                for kind in 0..4 {
                    let mut x = acts(&mut rng, n_in, kind.min(2));
                    if kind == 3 && n_in > 3 {
                        x[3] = i16::MIN;
                    }
                    let mut want = vec![0i64; n_out];
                    dense_i16_scalar(&w, &b, &x, &mut want);
                    let mut got = vec![7i64; n_out];
                    // SAFETY: AVX2 support was checked at the top of the test.
                    unsafe { dense_i16(&w, &b, &x, &mut got) };
                    assert_eq!(got, want, "in {n_in} out {n_out} kind {kind}");
                }
            }
        }
        // Worst cases for the i32 runs, all weights -32768: activations +-32767 (one chunk per
        // run), and -16384, where two chunks would sum to exactly +2^31 in a lane.
        let (n_in, n_out) = (150, 9);
        let w: Vec<u8> = (0..n_in * n_out)
            .flat_map(|_| (-32768i16).to_le_bytes())
            .collect();
        let b = vec![0u8; 8 * n_out];
        for x in [
            vec![32767i16; n_in],
            vec![-32767i16; n_in],
            vec![-16384i16; n_in],
            vec![-16383i16; n_in],
        ] {
            let mut want = vec![0i64; n_out];
            dense_i16_scalar(&w, &b, &x, &mut want);
            let mut got = vec![0i64; n_out];
            // SAFETY: AVX2 support was checked at the top of the test.
            unsafe { dense_i16(&w, &b, &x, &mut got) };
            assert_eq!(got, want);
        }
    }

    #[test]
    fn requant_matches_scalar_and_counts_clamps_once() {
        if !have_avx2() {
            return;
        }
        let mut rng = Rng(9);
        // Shift ranges: any (mostly the general 64-bit path), all >= 33 (the high-half path),
        // and >= 33 with an occasional smaller one (blocks switch paths).
        for shifts in [(1u8, 62u8, 0u32), (33, 62, 0), (33, 48, 13)] {
            for n in [0usize, 1, 5, 7, 8, 9, 12, 15, 16, 17, 150] {
                for act_max in [127i16, 32767] {
                    let mut rec = Vec::new();
                    let mut acc = Vec::new();
                    for _ in 0..n {
                        let (lo, hi, odd) = shifts;
                        let s = if odd > 0 && rng.next().is_multiple_of(odd) {
                            // 32 is the first shift the high-half path must not take.
                            [32, 1 + (rng.next() % 32) as u8][rng.next() as usize % 2]
                        } else {
                            lo + (rng.next() % (hi - lo + 1) as u32) as u8
                        };
                        // Log-uniform multiplier and accumulator so that the result spans
                        // zero, the clamp and far beyond; plus the extremes.
                        let m = match rng.next() % 6 {
                            0 => i32::MAX,
                            1 => 1,
                            _ => ((rng.next() >> 1) >> (rng.next() % 31)).max(1) as i32,
                        };
                        let a = match rng.next() % 7 {
                            0 => i32::MAX,
                            1 => i32::MIN,
                            2 => -((rng.next() >> 8) as i32),
                            _ => ((rng.next() >> 1) >> (rng.next() % 31)) as i32,
                        };
                        rec.extend_from_slice(&m.to_le_bytes());
                        rec.push(s);
                        acc.push(a);
                    }
                    let mut want = vec![0i16; n];
                    let mut want_clamps = 0u32;
                    for (j, o) in want.iter_mut().enumerate() {
                        let m = i32::from_le_bytes(rec[5 * j..5 * j + 4].try_into().unwrap());
                        let v = requantize_i64((acc[j] as i64).max(0), m, rec[5 * j + 4]);
                        if v > act_max as i64 {
                            want_clamps += 1;
                        }
                        *o = v.clamp(0, act_max as i64) as i16;
                    }
                    let mut got = vec![-1i16; n];
                    // SAFETY: AVX2 support was checked at the top of the test.
                    let clamps = unsafe { requant_hidden_i8(&acc, &rec, act_max, &mut got) };
                    assert_eq!(got, want, "n {n} max {act_max} shifts {shifts:?}");
                    assert_eq!(clamps, want_clamps, "n {n} max {act_max} shifts {shifts:?}");
                    // The cases are not degenerate: some results are neither 0 nor clamped.
                    if n == 150 {
                        assert!(want.iter().any(|&w| w > 0 && w < act_max), "{shifts:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn int16_requant_matches_the_wide_rule() {
        if !have_avx2() {
            return;
        }
        let mut rng = Rng(13);
        for n in [0usize, 3, 8, 9, 12, 16, 17, 150] {
            for act_max in [127i16, 32767] {
                let mut rec = Vec::new();
                let acc: Vec<i64> = (0..n)
                    .map(|_| {
                        rec.extend_from_slice(
                            &((rng.next() >> 1) >> (rng.next() % 20))
                                .max(1)
                                .to_le_bytes()[..4],
                        );
                        rec.push(match rng.next() % 3 {
                            0 => 1 + (rng.next() % 62) as u8,
                            _ => 33 + (rng.next() % 30) as u8,
                        });
                        match rng.next() % 40 {
                            // Rare values at or above 2^32 send their block down the scalar path.
                            0 => i64::MAX >> (rng.next() % 30),
                            1 => (1 << 31) + (rng.next() % 3) as i64,
                            2 => (1 << 32) - 1 + (rng.next() % 2) as i64,
                            _ if rng.next().is_multiple_of(2) => -((rng.next() >> 4) as i64),
                            _ => ((rng.next() >> 1) >> (rng.next() % 31)) as i64,
                        }
                    })
                    .collect();
                let mut want = vec![0i16; n];
                let mut want_clamps = 0u32;
                for (j, o) in want.iter_mut().enumerate() {
                    let m = i32::from_le_bytes(rec[5 * j..5 * j + 4].try_into().unwrap());
                    let v = crate::fixed::requantize_i128(acc[j].max(0), m, rec[5 * j + 4]);
                    if v > act_max as i64 {
                        want_clamps += 1;
                    }
                    *o = v.clamp(0, act_max as i64) as i16;
                }
                for cut in [0usize, 1] {
                    if n == 0 && cut == 1 {
                        continue;
                    }
                    let mut got = vec![-1i16; n];
                    let r = &rec[..rec.len() - cut];
                    // SAFETY: AVX2 support was checked at the top of the test.
                    let clamps = unsafe { requant_hidden_i16(&acc, r, act_max, &mut got) };
                    let keep = n - cut;
                    assert_eq!(&got[..keep], &want[..keep], "n {n} max {act_max} cut {cut}");
                    if cut == 0 {
                        assert_eq!(clamps, want_clamps, "n {n} max {act_max}");
                    }
                }
            }
        }
    }

    #[test]
    fn helpers_cover_every_skip() {
        if !have_avx2() {
            return;
        }
        for skip in 0..32 {
            // SAFETY: AVX2 support was checked at the top of the test.
            let m = unsafe { skip_mask_u8(skip) };
            let mut bytes = [0u8; 32];
            // SAFETY: 32-byte unaligned store into a 32-byte array.
            unsafe { core::arch::x86_64::_mm256_storeu_si256(bytes.as_mut_ptr().cast(), m) };
            for (t, &b) in bytes.iter().enumerate() {
                assert_eq!(b, if t < skip { 0 } else { 0xff });
            }
        }
    }
}
