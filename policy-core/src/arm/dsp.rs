//! int8 inference with the Cortex-M4 DSP extension: `SMLAD` dual 16-bit multiply-accumulate.
//!
//! The kernel reads the same validated weight bytes as policy-core's portable path (output-major
//! int8 rows, `i16` bias mantissas with a per-layer exponent, 15-bit multipliers with one shift
//! per layer; format version 2, straight from flash) and computes the
//! same integers, so its [`FixedOutput`] equals `FixedMlp::q_values_portable`'s bit for bit:
//!
//! * **Dot products.** One 32-bit load fetches four weights `w0..w3` of a row; `SXTB16`
//!   sign-extends `(w0, w2)` and, rotated by 8, `(w1, w3)` into 16-bit halves. Activations are
//!   stored in the matching order (within each group of four, positions 1 and 2 swapped; see
//!   [`slot`]), so one `LDRD` yields both partner pairs and two `SMLAD`s add the four products
//!   to the accumulator. Six rows share each activation load and the loop over the inputs is
//!   fully unrolled with immediate offsets: a group of four inputs costs `1 + 5 * 6`
//!   instructions for 24 multiply-accumulates. The first layer (8 inputs) keeps all eight
//!   activations in registers instead. Integer addition is associative, so the order of the
//!   products does not change the sum, and the sum fits `i32` (policy-core proves it in
//!   `FixedMlp::new`); `SMLAD` wraps exactly like the portable path's `wrapping_add`.
//! * **Requantization.** `R(v; m, shift) = floor((v * m + 2^(shift-1)) / 2^shift)` is computed
//!   as `((P >> (shift - 1)) + 1) >> 1` with `P = v * m`, and for `shift >= 17` from
//!   `P >> 16` alone, which is what one `SMULWB` (32 x 16-bit signed multiply, top 32 bits of
//!   the 48-bit product) gives for a multiplier below 2^15 (see [`crate::arm::requant`]).
//! * **Biases** are `mantissa << exponent` (`LDRSH`, then `LSL` by the layer's exponent).
//! * **Input quantization** uses the same identity in `i64` instead of policy-core's `i128`
//!   (see [`crate::arm::requant::quantize_input`]).
//! * **Clamps** are counted exactly as in the portable path.
//!
//! The kernel is assembled for the 8-150-150-9 network; [`DspInt8::new`] goes through
//! policy-core's validation, which rejects other shapes.
//!
//! `policy-i8` checks on the chip that `q_values` equals `FixedMlp::q_values_portable` on
//! every golden state and on 512 pseudo-random states, and that the rules of
//! [`crate::arm::requant`] equal policy-core's on random operands.

use core::arch::global_asm;

use crate::fixed::{
    requant_bytes, requant_record, FixedError, FixedLayer, FixedMlp, FixedOutput, FixedScheme,
    Int16, Int8,
};

use crate::arch::{HIDDEN, INPUTS, OUTPUTS};
use crate::arm::requant::{quantize_input, requantize, FAST_SHIFT_MIN};
use crate::model::{ModelError, ModelView};

/// Where activation `i` is stored: bits 0 and 1 of the index swapped, so that the 32-bit
/// words of the buffer hold `(x[4k], x[4k+2])` and `(x[4k+1], x[4k+3])`.
#[inline(always)]
pub const fn slot(i: usize) -> usize {
    (i & !3) | ((i & 1) << 1) | ((i >> 1) & 1)
}

// The kernels, assembled for the 8-150-150-9 network.
//
// Register use inside the dot products: accumulators r4..r9, activation pair words r10/r11,
// the weight word r12 and its sign-extended halves lr; r0 = first weight row, r1 = activation
// words (SXTB16 order, zero-padded to a multiple of 4).
//
// `ctx` ([`Ctx`], offsets fixed): +0 weights, +4 activations in, +8 bias mantissas, +12
// multipliers, +16 activations out (i16, the slot of the first row), +20 act_max, +24 clamps,
// +28 scratch (loop counter), +32 the layer's shift minus 17, +36 its bias exponent.
global_asm!(
    r#"
    .syntax unified
    .thumb

    .macro WDRQ_ROW acc, off
        ldr     r12, [r0, #\off]
        sxtb16  lr, r12
        smlad   \acc, lr, r10, \acc
        sxtb16  lr, r12, ror #8
        smlad   \acc, lr, r11, \acc
    .endm

    @ The last two inputs of a row: their slots are the low halves of the pair words.
    .macro WDRQ_ROW_TAIL2 acc, off
        ldrsb   r12, [r0, #\off]
        smlabb  \acc, r12, r10, \acc
        ldrsb   r12, [r0, #(\off + 1)]
        smlabb  \acc, r12, r11, \acc
    .endm

    .macro WDRQ_ROWS rows, in, k, row
        ldrd    r10, r11, [r1, #(8 * \k)]
        \row    r4, (0 * \in + 4 * \k)
        .if \rows > 1
        \row    r5, (1 * \in + 4 * \k)
        .endif
        .if \rows > 2
        \row    r6, (2 * \in + 4 * \k)
        .endif
        .if \rows > 3
        \row    r7, (3 * \in + 4 * \k)
        .endif
        .if \rows > 4
        \row    r8, (4 * \in + 4 * \k)
        .endif
        .if \rows > 5
        \row    r9, (5 * \in + 4 * \k)
        .endif
    .endm

    @ One bias into \reg: the i32 word k of [\base], or, when \e (a register) is given, the
    @ i16 mantissa k shifted left by \e.
    .macro WDRQ_BIAS1 reg, k, base, e
        .ifb \e
        ldr     \reg, [\base, #(4 * \k)]
        .else
        ldrsh   \reg, [\base, #(2 * \k)]
        lsl     \reg, \reg, \e
        .endif
    .endm

    @ Loads `rows` biases from [\base] into r4.. (see WDRQ_BIAS1).
    .macro WDRQ_BIAS rows, base, e
        WDRQ_BIAS1 r4, 0, \base, \e
        .if \rows > 1
        WDRQ_BIAS1 r5, 1, \base, \e
        .endif
        .if \rows > 2
        WDRQ_BIAS1 r6, 2, \base, \e
        .endif
        .if \rows > 3
        WDRQ_BIAS1 r7, 3, \base, \e
        .endif
        .if \rows > 4
        WDRQ_BIAS1 r8, 4, \base, \e
        .endif
        .if \rows > 5
        WDRQ_BIAS1 r9, 5, \base, \e
        .endif
    .endm

    .macro WDRQ_FUNC name
        .section .text.\name,"ax",%progbits
        .global \name
        .type \name,%function
        .thumb_func
        .p2align 2
    \name:
    .endm

    @ Subroutine (not AAPCS): adds rows r0[0..rows) . x (150 inputs) to r4.. ; keeps r0-r9.
    .macro WDRQ_ACC name, rows
        WDRQ_FUNC \name
        push    {{lr}}
        .set wdrq_k, 0
        .rept 37
        WDRQ_ROWS \rows, 150, wdrq_k, WDRQ_ROW
        .set wdrq_k, wdrq_k + 1
        .endr
        WDRQ_ROWS \rows, 150, 37, WDRQ_ROW_TAIL2
        pop     {{pc}}
        .size \name, . - \name
    .endm

    WDRQ_ACC wdrq_acc6_i150, 6
    WDRQ_ACC wdrq_acc3_i150, 3

    @ AAPCS: wdrq_dot_r<R>_i150(w, x, bias, out): R accumulators of a 150-input layer.
    WDRQ_FUNC wdrq_dot_r6_i150
        push    {{r4-r11, lr}}
        WDRQ_BIAS 6, r2
        bl      wdrq_acc6_i150
        stm     r3, {{r4-r9}}
        pop     {{r4-r11, pc}}
    .size wdrq_dot_r6_i150, . - wdrq_dot_r6_i150

    WDRQ_FUNC wdrq_dot_r3_i150
        push    {{r4-r11, lr}}
        WDRQ_BIAS 3, r2
        bl      wdrq_acc3_i150
        stm     r3, {{r4-r6}}
        pop     {{r4-r11, pc}}
    .size wdrq_dot_r3_i150, . - wdrq_dot_r3_i150

    @ ReLU and requantize accumulator \acc in place: multiplier \r at r3, shift - 17 at
    @ [\sb, #\so]; shifts below 17 take the exact out-of-line path. Temporaries r10, r11.
    .macro WDRQ_REQUANT acc, r, sb, so
        ldrh    r10, [r3, #(2 * \r)]
        ldr     r11, [\sb, #\so]
        bic     \acc, \acc, \acc, asr #31
        cmp     r11, #0
        bge     5f
        adds    r11, r11, #17
        push    {{r0-r3, r12, lr}}
        mov     r0, \acc
        mov     r1, r10
        mov     r2, r11
        bl      wdrq_requant_slow
        mov     \acc, r0
        pop     {{r0-r3, r12, lr}}
        b       6f
    5:
        smulwb  \acc, \acc, r10
        asr     \acc, \acc, r11
        adds    \acc, \acc, #1
        asrs    \acc, \acc, #1
    6:
    .endm

    @ WDRQ_REQUANT, then clamp to [0, r1] counting in lr, store as i16 at [\out, #\off].
    .macro WDRQ_ACT acc, r, out, off, sb, so
        WDRQ_REQUANT \acc, \r, \sb, \so
        cmp     \acc, r1
        itt     gt
        movgt   \acc, r1
        addgt   lr, lr, #1
        strh    \acc, [\out, #\off]
    .endm

    @ WDRQ_REQUANT (shift at [r2, #32]), then saturate with USAT (bits \ab: act_max =
    @ 2^\ab - 1) into r12, leaving the unclamped value in \acc; a saturation sets the sticky
    @ Q flag, and the block then counts its clamps from the unclamped values (WDRQ_RECOUNT).
    .macro WDRQ_ACT_SAT acc, r, out, off, ab
        WDRQ_REQUANT \acc, \r, r2, 32
        usat    r12, #\ab, \acc
        strh    r12, [\out, #\off]
    .endm

    @ If Q is set, adds to lr the number of r4..r9 above act_max (r1) and clears Q.
    .macro WDRQ_RECOUNT
        mrs     r12, apsr
        tst     r12, #0x08000000
        beq     9f
        .irp acc, r4, r5, r6, r7, r8, r9
        cmp     \acc, r1
        it      gt
        addgt   lr, lr, #1
        .endr
        movs    r12, #0
        msr     apsr_nzcvq, r12
    9:
    .endm

    @ Six rows of the 150-input hidden layer; o0..o5 are the rows' slot byte offsets.
    .macro WDRQ_BLOCK150 ab, o0, o1, o2, o3, o4, o5
        ldr     r0, [r2]
        ldr     r1, [r2, #4]
        ldr     r3, [r2, #8]
        ldr     r12, [r2, #36]
        WDRQ_BIAS 6, r3, r12
        adds    r3, r3, #12
        str     r3, [r2, #8]
        bl      wdrq_acc6_i150
        addw    r0, r0, #900
        str     r0, [r2]
        ldr     r3, [r2, #12]
        ldr     r0, [r2, #16]
        ldr     r1, [r2, #20]
        ldr     lr, [r2, #24]
        WDRQ_ACT_SAT r4, 0, r0, \o0, \ab
        WDRQ_ACT_SAT r5, 1, r0, \o1, \ab
        WDRQ_ACT_SAT r6, 2, r0, \o2, \ab
        WDRQ_ACT_SAT r7, 3, r0, \o3, \ab
        WDRQ_ACT_SAT r8, 4, r0, \o4, \ab
        WDRQ_ACT_SAT r9, 5, r0, \o5, \ab
        adds    r3, r3, #12
        str     r3, [r2, #12]
        adds    r0, r0, #12
        str     r0, [r2, #16]
        WDRQ_RECOUNT
        str     lr, [r2, #24]
    .endm

    @ AAPCS: wdrq_hidden_i150_a<bits>(ctx): the 150x150 hidden layer, 25 blocks of six rows.
    @ In slot order (for the int8 layer after it) a block starting at row 0 mod 4 stores to
    @ slots +0 +2 +1 +3 +4 +6, one at 2 mod 4 to -1 +1 +2 +4 +3 +5 (times 2 bytes); in natural
    @ order (`_nat`, for an int16 output layer) every block stores to +0 .. +5.
    .macro WDRQ_HIDDEN150 name, ab, natural
        WDRQ_FUNC \name
        push    {{r3-r11, lr}}
        mov     r2, r0
        movs    r3, #0
        msr     apsr_nzcvq, r3
        movs    r3, #12
        str     r3, [r2, #28]
    7:
        .if \natural
        WDRQ_BLOCK150 \ab, 0, 2, 4, 6, 8, 10
        WDRQ_BLOCK150 \ab, 0, 2, 4, 6, 8, 10
        .else
        WDRQ_BLOCK150 \ab, 0, 4, 2, 6, 8, 12
        WDRQ_BLOCK150 \ab, -2, 2, 4, 8, 6, 10
        .endif
        ldr     r3, [r2, #28]
        subs    r3, r3, #1
        str     r3, [r2, #28]
        bne     7b
        .if \natural
        WDRQ_BLOCK150 \ab, 0, 2, 4, 6, 8, 10
        .else
        WDRQ_BLOCK150 \ab, 0, 4, 2, 6, 8, 12
        .endif
        pop     {{r3-r11, pc}}
        .size \name, . - \name
    .endm

    WDRQ_HIDDEN150 wdrq_hidden_i150_a8, 7, 0
    WDRQ_HIDDEN150 wdrq_hidden_i150_a16, 15, 0
    WDRQ_HIDDEN150 wdrq_hidden_i150_a8_nat, 7, 1
    WDRQ_HIDDEN150 wdrq_hidden_i150_a16_nat, 15, 1

    @ One row of the 8-input layer: weights at r0 + 8k, bias mantissa r2 + 2k (exponent at
    @ [sp, #12]), multiplier k at r3; activations in r4..r7; result stored at [r9, #\off].
    .macro WDRQ_ROW8 k, off
        ldr     r12, [sp, #12]
        ldrsh   r8, [r2, #(2 * \k)]
        lsl     r8, r8, r12
        ldr     r10, [r0, #(8 * \k)]
        ldr     r11, [r0, #(8 * \k + 4)]
        sxtb16  r12, r10
        smlad   r8, r12, r4, r8
        sxtb16  r12, r10, ror #8
        smlad   r8, r12, r5, r8
        sxtb16  r12, r11
        smlad   r8, r12, r6, r8
        sxtb16  r12, r11, ror #8
        smlad   r8, r12, r7, r8
        WDRQ_ACT r8, \k, r9, \off, sp, 8
    .endm

    @ AAPCS: wdrq_hidden_i8(ctx): the 8x150 first layer, four rows per iteration.
    WDRQ_FUNC wdrq_hidden_i8
        push    {{r3-r11, lr}}
        @ [sp] ctx, [sp, #4] loop end, [sp, #8] shift - 17, [sp, #12] bias exponent.
        push    {{r0-r3}}
        ldr     r12, [r0, #32]
        str     r12, [sp, #8]
        ldr     r12, [r0, #36]
        str     r12, [sp, #12]
        ldr     r1, [r0, #4]
        ldrd    r4, r5, [r1]
        ldrd    r6, r7, [r1, #8]
        ldr     r9, [r0, #16]
        ldr     r3, [r0, #12]
        ldr     r2, [r0, #8]
        ldr     r1, [r0, #20]
        ldr     lr, [r0, #24]
        ldr     r0, [r0]
        add     r12, r2, #296
        str     r12, [sp, #4]
    8:
        WDRQ_ROW8 0, 0
        WDRQ_ROW8 1, 4
        WDRQ_ROW8 2, 2
        WDRQ_ROW8 3, 6
        adds    r0, r0, #32
        adds    r2, r2, #8
        adds    r3, r3, #8
        adds    r9, r9, #8
        ldr     r12, [sp, #4]
        cmp     r2, r12
        bne     8b
        WDRQ_ROW8 0, 0
        WDRQ_ROW8 1, 4
        pop     {{r0-r3}}
        str     lr, [r0, #24]
        pop     {{r3-r11, pc}}
    .size wdrq_hidden_i8, . - wdrq_hidden_i8

    .text
"#
);

/// State of a hidden-layer pass, shared with the assembly (field offsets are fixed).
#[repr(C)]
struct Ctx {
    w: *const u8,
    x: *const u32,
    bias: *const u8,
    req: *const u8,
    out: *mut i16,
    act_max: i32,
    clamps: u32,
    scratch: u32,
    /// The layer's shift minus [`FAST_SHIFT_MIN`] (negative: the exact out-of-line path).
    shift_m17: i32,
    /// The layer's bias exponent.
    bias_exp: u32,
}

extern "C" {
    fn wdrq_dot_r6_i150(w: *const u8, x: *const u32, bias: *const u8, out: *mut i32);
    fn wdrq_dot_r3_i150(w: *const u8, x: *const u32, bias: *const u8, out: *mut i32);
    fn wdrq_hidden_i8(ctx: *mut Ctx);
    fn wdrq_hidden_i150_a8(ctx: *mut Ctx);
    fn wdrq_hidden_i150_a16(ctx: *mut Ctx);
    fn wdrq_hidden_i150_a8_nat(ctx: *mut Ctx);
    fn wdrq_hidden_i150_a16_nat(ctx: *mut Ctx);
}

/// Activations in SXTB16 pair order ([`slot`]), zero-padded to `N` (a multiple of 4).
#[derive(Clone, Copy)]
#[repr(C, align(4))]
struct Acts<const N: usize>([i16; N]);

impl<const N: usize> Acts<N> {
    const ZERO: Self = Self([0; N]);

    #[inline(always)]
    fn words(&self) -> *const u32 {
        self.0.as_ptr().cast()
    }
}

/// The paper's 8-150-150-9 int8 network run by the DSP kernel, with policy-core's validated
/// network over the same bytes alongside (the reference of the on-chip cross-check).
///
/// `SO` is the output layer's scheme: `Int8`, or `Int16` for an `i8o16`/`i8a16o16` model (its
/// output layer runs in [`crate::arm::dsp_wide`]).
#[derive(Debug, Clone, Copy)]
pub struct DspInt8<'a, SO: FixedScheme = Int8> {
    portable: FixedMlp<'a, Int8, INPUTS, HIDDEN, HIDDEN, OUTPUTS, SO>,
    input: &'a [u8],
    layers: [FixedLayer<'a>; 3],
    act_max: i32,
    hidden150: unsafe extern "C" fn(*mut Ctx),
}

/// The paper's network (the only shape the kernel is assembled for).
pub type PaperDsp<'a> = DspInt8<'a>;

/// The paper's network with an int16 output layer.
pub type PaperDspWide<'a> = DspInt8<'a, Int16>;

impl<'a, SO: FixedScheme> DspInt8<'a, SO> {
    /// Whether the output layer is int16 (run by [`crate::arm::dsp_wide`]).
    const WIDE_OUTPUT: bool = SO::WEIGHT_BYTES == Int16::WEIGHT_BYTES;

    /// Where a 150-unit layer's kernel leaves the two padding entries of its 152 outputs: slot
    /// order puts rows 150 and 151 at 149 and 151, natural order at 150 and 151.
    const PADDING: [[usize; 2]; 2] = [[slot(150), slot(151)], [150, 151]];

    /// Validates exactly as `FixedMlp::new` does (it is called), then borrows the same bytes.
    pub fn new(
        input: &'a [u8],
        layers: [FixedLayer<'a>; 3],
        act_bits: u8,
    ) -> Result<Self, FixedError> {
        let portable = FixedMlp::new(input, layers, act_bits)?;
        let act_max = i32::from(portable.activation_max());
        Ok(Self {
            portable,
            input,
            layers,
            act_max,
            // USAT saturates to 2^bits - 1: 127 or 32767, the only activation ranges. An int16
            // output layer reads its activations in natural order.
            hidden150: match (act_max == 127, Self::WIDE_OUTPUT) {
                (true, false) => wdrq_hidden_i150_a8,
                (false, false) => wdrq_hidden_i150_a16,
                (true, true) => wdrq_hidden_i150_a8_nat,
                (false, true) => wdrq_hidden_i150_a16_nat,
            },
        })
    }

    /// The kernel over the blobs of `view`, whose int8 format (with output scheme `SO`) the
    /// caller has checked (`ModelView::fixed_mlp` or `wide_output_mlp`, or `Network`).
    pub fn from_view(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let body = view.body();
        let layers = body.layers.map(|l| FixedLayer {
            weights: l.weights,
            bias: l.bias,
            requant: l.requant,
        });
        let bits = view.header().quant.activation_bits();
        Ok(Self::new(body.input_quant, layers, bits)?)
    }

    /// policy-core's portable network over the same bytes.
    pub fn portable(&self) -> &FixedMlp<'a, Int8, INPUTS, HIDDEN, HIDDEN, OUTPUTS, SO> {
        &self.portable
    }

    /// Q-values, greedy action and clamp count for a Q16.16 state, bit-identical to
    /// `FixedMlp::q_values_portable`.
    pub fn q_values(&self, state_q16: &[i32; 8]) -> FixedOutput<9> {
        let mut clamps = 0u32;
        let x = quantize_input(self.input, state_q16, self.act_max, &mut clamps);
        let mut a0 = Acts::<8>::ZERO;
        for (i, &v) in x.iter().enumerate() {
            a0.0[slot(i)] = v;
        }
        let a1 = self.hidden::<8>(0, wdrq_hidden_i8, Self::PADDING[0], &a0, &mut clamps);
        let padding = Self::PADDING[usize::from(Self::WIDE_OUTPUT)];
        let a2 = self.hidden::<152>(1, self.hidden150, padding, &a1, &mut clamps);
        let q = self.output(&a2, &mut clamps);
        FixedOutput {
            q,
            action: crate::mlp::argmax(&q),
            clamps,
        }
    }

    /// A 150-unit hidden layer over `INP` (padded) inputs.
    fn hidden<const INP: usize>(
        &self,
        k: usize,
        kernel: unsafe extern "C" fn(*mut Ctx),
        padding: [usize; 2],
        x: &Acts<INP>,
        clamps: &mut u32,
    ) -> Acts<152> {
        let layer = &self.layers[k];
        let n_in: usize = if k == 0 { 8 } else { 150 };
        assert!(
            INP == n_in.div_ceil(4) * 4
                && layer.weights.len() == 150 * n_in
                && layer.bias.len() == Int8::bias_bytes(150)
                && layer.requant.len() == requant_bytes(150)
                && padding.iter().all(|&p| p < 152)
        );
        // The kernel writes the entries of rows 0..150, i.e. every entry but `padding` (rows
        // 150 and 151 in the kernel's order), which are the zero padding.
        let mut out = core::mem::MaybeUninit::<Acts<152>>::uninit();
        let base: *mut i16 = out.as_mut_ptr().cast();
        // SAFETY: both indices are inside the 152-entry array (asserted).
        unsafe {
            base.add(padding[0]).write(0);
            base.add(padding[1]).write(0);
        }
        let mut ctx = Ctx {
            w: layer.weights.as_ptr(),
            x: x.words(),
            bias: layer.bias.as_ptr(),
            req: layer.requant.as_ptr(),
            out: base,
            act_max: self.act_max,
            clamps: *clamps,
            scratch: 0,
            shift_m17: i32::from(requant_record(layer.requant, 0).1) - FAST_SHIFT_MIN,
            bias_exp: u32::from(layer.bias[layer.bias.len() - 1]),
        };
        // SAFETY: the assertion above gives the kernel the 150 rows of `n_in` weights, biases
        // and records it reads and the padded activations; it writes the entries of rows
        // 0..150 (all below 152, none of them `padding`) of `out` and the fields of `ctx`.
        // `kernel` is the routine for `n_in` inputs (`wdrq_hidden_i8` for layer 0,
        // `wdrq_hidden_i150_a*` for layer 1, whose USAT width matches `act_max` and whose
        // order, slot or natural, is the one `padding` was chosen for).
        unsafe { kernel(&mut ctx) };
        *clamps = ctx.clamps;
        // SAFETY: every entry is now written (see above).
        unsafe { out.assume_init() }
    }

    /// The nine Q-values: rows 0..6 and 6..9 of the last layer.
    fn output(&self, x: &Acts<152>, clamps: &mut u32) -> [i32; 9] {
        let layer = &self.layers[2];
        if SO::WEIGHT_BYTES == Int16::WEIGHT_BYTES {
            return crate::arm::dsp_wide::output_q(
                layer.weights,
                layer.bias,
                layer.requant,
                &x.0,
                clamps,
            );
        }
        assert!(
            layer.weights.len() == 9 * 150
                && layer.bias.len() == Int8::bias_bytes(9)
                && layer.requant.len() == requant_bytes(9)
        );
        // Nine biases: decoded here and handed to the dot kernels as i32 words.
        let bias: [i32; 9] = core::array::from_fn(|j| Int8::bias(layer.bias, j) as i32);
        let mut acc = [0i32; 9];
        // SAFETY: rows 0..6 and 6..9 (150 bytes each), their nine decoded biases and the outputs exist
        // (asserted), and `x` holds the 152 padded activations the kernels read.
        unsafe {
            wdrq_dot_r6_i150(
                layer.weights.as_ptr(),
                x.words(),
                bias.as_ptr().cast(),
                acc.as_mut_ptr(),
            );
            wdrq_dot_r3_i150(
                layer.weights.as_ptr().add(6 * 150),
                x.words(),
                bias.as_ptr().add(6).cast(),
                acc.as_mut_ptr().add(6),
            );
        }
        let mut q = [0i32; 9];
        for (j, (qj, &a)) in q.iter_mut().zip(&acc).enumerate() {
            let (m, shift) = requant_record(layer.requant, j);
            let v = requantize(a, m, shift);
            *qj = if v > i64::from(i32::MAX) {
                *clamps = clamps.saturating_add(1);
                i32::MAX
            } else if v < i64::from(i32::MIN) {
                *clamps = clamps.saturating_add(1);
                i32::MIN
            } else {
                v as i32
            };
        }
        q
    }
}
