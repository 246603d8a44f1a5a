//! Kernel-against-scalar tests of the AVX2 integer kernels.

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

/// The requant blob without its last row's multiplier (the shift kept): a blob one row short.
fn one_row_short(rec: &[u8]) -> Vec<u8> {
    let (&shift, muls) = rec.split_last().unwrap();
    let mut out = muls[..muls.len().saturating_sub(REQUANT_MULTIPLIER_BYTES)].to_vec();
    out.push(shift);
    out
}

fn have_avx2() -> bool {
    crate::x86::cpu::has(crate::x86::cpu::AVX2)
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
            // i16 mantissas, then the exponent byte (0..=3).
            let b: Vec<u8> = (0..2 * n_out + 1)
                .map(|k| {
                    if k == 2 * n_out {
                        (rng.next() % 4) as u8
                    } else {
                        rng.next() as u8
                    }
                })
                .collect();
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
            let b: Vec<u8> = (0..2 * n_out + 1)
                .map(|k| match k {
                    k if k == 2 * n_out => (rng.next() % 3) as u8,
                    k if k % 2 == 1 => 0,
                    _ => rng.next() as u8 & 0x0f,
                })
                .collect();
            let mut rec = Vec::new();
            for _ in 0..n_out {
                rec.extend_from_slice(&((rng.next() >> 17).max(1) as u16).to_le_bytes());
            }
            rec.push(5 + (rng.next() % 20) as u8);
            for (kind, act_max) in [(0u32, 127i16), (2, 32767)] {
                let x = acts(&mut rng, n_in, kind);
                let mut acc = vec![0i32; n_out];
                dense_i8_scalar(&w, &b, &x, &mut acc);
                let mut want = vec![0i16; n_out];
                let mut want_clamps = 0;
                for (j, &a) in acc.iter().enumerate() {
                    want_clamps += requant1(&rec, j, a, act_max, &mut want);
                }
                // Full records, then records one row short (the checked per-row path).
                let short = one_row_short(&rec);
                for cut in [0usize, 1] {
                    let mut got = vec![-7i16; n_out];
                    let r = if cut == 0 { &rec[..] } else { &short[..] };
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
    // Layer shifts: every value 1..=62, so both the general 64-bit path (below 33) and the
    // high-half path (33 and up) run, and the boundary 32/33 is crossed.
    for shift in 1u8..=62 {
        for n in [0usize, 1, 5, 7, 8, 9, 12, 15, 16, 17, 150] {
            for act_max in [127i16, 32767] {
                let mut rec = Vec::new();
                let mut acc = Vec::new();
                for _ in 0..n {
                    // Log-uniform multiplier and accumulator so that the result spans
                    // zero, the clamp and far beyond; plus the extremes.
                    let m = match rng.next() % 6 {
                        0 => i16::MAX as u16,
                        1 => 1,
                        _ => ((rng.next() >> 17) >> (rng.next() % 15)).max(1) as u16,
                    };
                    let a = match rng.next() % 7 {
                        0 => i32::MAX,
                        1 => i32::MIN,
                        2 => -((rng.next() >> 8) as i32),
                        _ => ((rng.next() >> 1) >> (rng.next() % 31)) as i32,
                    };
                    rec.extend_from_slice(&m.to_le_bytes());
                    acc.push(a);
                }
                rec.push(shift);
                let mut want = vec![0i16; n];
                let mut want_clamps = 0u32;
                for (j, o) in want.iter_mut().enumerate() {
                    let m = i32::from(u16::from_le_bytes([rec[2 * j], rec[2 * j + 1]]));
                    let v = requantize_i64((acc[j] as i64).max(0), m, shift);
                    if v > act_max as i64 {
                        want_clamps += 1;
                    }
                    *o = v.clamp(0, act_max as i64) as i16;
                }
                let mut got = vec![-1i16; n];
                // SAFETY: AVX2 support was checked at the top of the test.
                let clamps = unsafe { requant_hidden_i8(&acc, &rec, act_max, &mut got) };
                assert_eq!(got, want, "n {n} max {act_max} shift {shift}");
                assert_eq!(clamps, want_clamps, "n {n} max {act_max} shift {shift}");
                // The cases are not degenerate: some results are neither 0 nor clamped.
                if n == 150 && (8..=30).contains(&shift) {
                    assert!(want.iter().any(|&w| w > 0 && w < act_max), "shift {shift}");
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
            let shift = match rng.next() % 3 {
                0 => 1 + (rng.next() % 62) as u8,
                _ => 33 + (rng.next() % 30) as u8,
            };
            let acc: Vec<i64> = (0..n)
                .map(|_| {
                    rec.extend_from_slice(
                        &(((rng.next() >> 17) >> (rng.next() % 10)).max(1) as u16).to_le_bytes(),
                    );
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
            rec.push(shift);
            let mut want = vec![0i16; n];
            let mut want_clamps = 0u32;
            for (j, o) in want.iter_mut().enumerate() {
                let m = i32::from(u16::from_le_bytes([rec[2 * j], rec[2 * j + 1]]));
                let v = crate::fixed_scheme::requantize_i128(acc[j].max(0), m, shift);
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
                let short = one_row_short(&rec);
                let r = if cut == 0 { &rec[..] } else { &short[..] };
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
