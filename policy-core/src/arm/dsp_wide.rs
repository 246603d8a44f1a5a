//! The int16 output layer of an `i8a16o16` / `i8o16` model with the Cortex-M4 DSP extension:
//! `SMLALD`, dual 16 x 16-bit multiply with a 64-bit accumulate.
//!
//! Such a model keeps int8 hidden layers (run by [`crate::arm::dsp`]'s kernels) and stores its
//! 150 x 9 output layer as int16 weights with `i64` biases and accumulators, exactly as
//! policy-core's `Int16` scheme; see `policy_core::header::Quantization::Int8WideOutput`.
//!
//! * **Order.** The second hidden layer's kernel stores its activations in natural order for
//!   such a model (`wdrq_hidden_i150_a*_nat`), so each 32-bit word of activations lines up with
//!   a word of two consecutive int16 weights.
//! * **Dot products.** Three rows share every activation load: a group of four inputs costs one
//!   `LDRD` of activations and, per row, two `LDR`s of weights and two `SMLALD`s (13
//!   instructions for 12 multiply-accumulates). Weight words are read with `LDR`, which allows
//!   the unaligned addresses a model blob may have; `LDRD` is only used on the aligned
//!   activation buffer. `SMLALD` adds modulo 2^64 like the portable path's `wrapping_add`,
//!   and addition modulo 2^64 does not depend on the order, so the sums are identical.
//! * **Requantization** is policy-core's rule in `i64` when the product `acc * m` provably fits
//!   (|acc| < 2^47 and the 15-bit multiplier), and its `i128` rule otherwise.

use core::arch::global_asm;

use crate::fixed::{requant_record, FixedScheme, Int16};

use crate::arm::requant::requantize_wide;

// AAPCS: `wdrq_dot16_r3_i150(w, x, bias, acc)` stores to the three i64 at `acc` (8-byte
// aligned) the `i64` biases at `bias` (any alignment) plus rows w[0..3) (150 int16 weights
// each, 300 bytes apart, any alignment) times x (150 activations in natural order,
// word-aligned).
global_asm!(
    r#"
    .syntax unified
    .thumb

    @ Inputs 4k..4k+3 of the three rows: x words r10, r11; weights through r12, lr.
    .macro WDRQ16_GROUP k
        ldrd    r10, r11, [r1, #(8 * \k)]
        ldr     r12, [r0, #(8 * \k)]
        ldr     lr, [r0, #(8 * \k + 4)]
        smlald  r4, r5, r12, r10
        smlald  r4, r5, lr, r11
        ldr     r12, [r0, #(300 + 8 * \k)]
        ldr     lr, [r0, #(300 + 8 * \k + 4)]
        smlald  r6, r7, r12, r10
        smlald  r6, r7, lr, r11
        ldr     r12, [r0, #(600 + 8 * \k)]
        ldr     lr, [r0, #(600 + 8 * \k + 4)]
        smlald  r8, r9, r12, r10
        smlald  r8, r9, lr, r11
    .endm

    .section .text.wdrq_dot16_r3_i150,"ax",%progbits
    .global wdrq_dot16_r3_i150
    .type wdrq_dot16_r3_i150,%function
    .thumb_func
    .p2align 2
wdrq_dot16_r3_i150:
        push    {{r4-r11, lr}}
        ldr     r4, [r2]
        ldr     r5, [r2, #4]
        ldr     r6, [r2, #8]
        ldr     r7, [r2, #12]
        ldr     r8, [r2, #16]
        ldr     r9, [r2, #20]
        .set wdrq_k, 0
        .rept 37
        WDRQ16_GROUP wdrq_k
        .set wdrq_k, wdrq_k + 1
        .endr
        @ Inputs 148 and 149: one word of each.
        ldr     r10, [r1, #296]
        ldr     r12, [r0, #296]
        smlald  r4, r5, r12, r10
        ldr     r12, [r0, #596]
        smlald  r6, r7, r12, r10
        ldr     r12, [r0, #896]
        smlald  r8, r9, r12, r10
        strd    r4, r5, [r3]
        strd    r6, r7, [r3, #8]
        strd    r8, r9, [r3, #16]
        pop     {{r4-r11, pc}}
    .size wdrq_dot16_r3_i150, . - wdrq_dot16_r3_i150

    .text
"#
);

extern "C" {
    fn wdrq_dot16_r3_i150(w: *const u8, x: *const u32, bias: *const u8, acc: *mut i64);
}

/// The nine Q-values of an int16 output layer (`weights`, `bias`, `requant` blobs of a
/// validated model) over the second hidden layer's 150 activations in natural order.
pub fn output_q(
    weights: &[u8],
    bias: &[u8],
    requant: &[u8],
    x: &[i16; 152],
    clamps: &mut u32,
) -> [i32; 9] {
    assert!(
        weights.len() == 9 * 150 * Int16::WEIGHT_BYTES
            && bias.len() == Int16::bias_bytes(9)
            && (x.as_ptr() as usize).is_multiple_of(4)
    );
    let mut acc = [0i64; 9];
    for block in 0..3 {
        // SAFETY: rows 3*block..3*block+3 are the 900 bytes at 900*block and their biases the
        // 24 bytes at 24*block (asserted lengths); the kernel reads those, activations 0..150
        // of the word-aligned `x` (asserted), and writes the three accumulators at
        // `acc[3*block..]`, inside the 8-byte-aligned array.
        unsafe {
            wdrq_dot16_r3_i150(
                weights.as_ptr().add(900 * block),
                x.as_ptr().cast(),
                bias.as_ptr().add(24 * block),
                acc.as_mut_ptr().add(3 * block),
            )
        };
    }
    core::array::from_fn(|j| {
        let (m, shift) = requant_record(requant, j);
        let v = requantize_wide(acc[j], m, shift);
        if v > i64::from(i32::MAX) {
            *clamps = clamps.saturating_add(1);
            i32::MAX
        } else if v < i64::from(i32::MIN) {
            *clamps = clamps.saturating_add(1);
            i32::MIN
        } else {
            v as i32
        }
    })
}
