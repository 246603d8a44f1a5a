//! f32 inference for FPv4-SP cores (Cortex-M4F), bit-identical to policy-core's portable path.
//!
//! policy-core's float layers are input-major (`w[i * OUT + j]`) and its portable forward pass
//! computes, for every output `j`, `acc = bias[j]` and then `acc = x[i] * w[i][j] + acc` (a
//! rounded multiply, then a rounded add) over the inputs with `x[i] != 0.0`, in increasing
//! `i`, followed by `max(acc, 0.0)` on hidden layers. This kernel performs exactly those
//! operations in exactly that order for every output, so every result is the same float; it
//! only keeps a block of 25 (or 9) accumulators in FPU registers across the input loop instead
//! of policy-core's 64-wide block in memory, uses `VMLA.F32` (a rounded multiply, then a
//! rounded add: not fused), and reads the weights (stored at any alignment) with integer
//! loads, because `VLDR`/`VLDM` need word-aligned addresses.
//!
//! `policy-f32` checks on the chip that it equals `F32Mlp::q_values_portable` bit for bit on
//! the golden states and on pseudo-random states.

use core::arch::global_asm;

use crate::arch::{HIDDEN, INPUTS, OUTPUTS};
use crate::mlp::F32Mlp;
use crate::model::ModelView;

// Register-blocked kernels: `job` ([`Job`]) = weights of the block's first column (+0),
// byte offsets of the active inputs' rows (+4), their values (+8), their count (+12), and
// the accumulators (+16, 4-aligned, holding the biases on entry). For every active input, in
// order: `acc[b] = acc[b] + x * w[b]` with `VMLA.F32`, which (unlike `VFMA`) rounds the
// product and then the sum, i.e. exactly `x * w + acc` in Rust. Weights are read in pairs
// with unaligned-capable `LDR` and moved with one `VMOV` into s26/s27.
global_asm!(
    r#"
    .syntax unified
    .thumb
    .fpu fpv4-sp-d16

    .macro WDRQ_FFUNC name
        .section .text.\name,"ax",%progbits
        .global \name
        .type \name,%function
        .thumb_func
        .p2align 2
    \name:
    .endm

    .macro WDRQ_FPAIR a, b, x, off
        ldr     r5, [r4, #\off]
        ldr     r6, [r4, #(\off + 4)]
        vmov    s26, s27, r5, r6
        vmla.f32 \a, \x, s26
        vmla.f32 \b, \x, s27
    .endm

    .macro WDRQ_FONE a, x, off
        ldr     r5, [r4, #\off]
        vmov    s26, r5
        vmla.f32 \a, \x, s26
    .endm

    @ Block kernel entry: loads the job (r0 base, r1 offsets, r2 values, r3 count, r12
    @ accumulators), the accumulators \first-\last, and opens the loop over active inputs
    @ with the input value in \x and its weight row at r4.
    .macro WDRQ_FBLOCK_ENTER name, first, last, x
        WDRQ_FFUNC \name
        push    {{r4-r6, lr}}
        vpush   {{s16-s31}}
        ldr     r1, [r0, #4]
        ldr     r2, [r0, #8]
        ldr     r3, [r0, #12]
        ldr     r12, [r0, #16]
        ldr     r0, [r0]
        vldmia  r12, {{\first-\last}}
        cmp     r3, #0
        beq     4f
    3:
        ldr     r4, [r1], #4
        vldmia  r2!, {{\x}}
        add     r4, r0, r4
    .endm

    @ Closes the loop and stores the accumulators back.
    .macro WDRQ_FBLOCK_LEAVE name, first, last
        subs    r3, r3, #1
        bne     3b
    4:
        vstmia  r12, {{\first-\last}}
        vpop    {{s16-s31}}
        pop     {{r4-r6, pc}}
        .size \name, . - \name
    .endm

    WDRQ_FBLOCK_ENTER wdrq_f32_block25, s0, s24, s25
        WDRQ_FPAIR s0, s1, s25, 0
        WDRQ_FPAIR s2, s3, s25, 8
        WDRQ_FPAIR s4, s5, s25, 16
        WDRQ_FPAIR s6, s7, s25, 24
        WDRQ_FPAIR s8, s9, s25, 32
        WDRQ_FPAIR s10, s11, s25, 40
        WDRQ_FPAIR s12, s13, s25, 48
        WDRQ_FPAIR s14, s15, s25, 56
        WDRQ_FPAIR s16, s17, s25, 64
        WDRQ_FPAIR s18, s19, s25, 72
        WDRQ_FPAIR s20, s21, s25, 80
        WDRQ_FPAIR s22, s23, s25, 88
        WDRQ_FONE s24, s25, 96
    WDRQ_FBLOCK_LEAVE wdrq_f32_block25, s0, s24

    WDRQ_FBLOCK_ENTER wdrq_f32_block9, s0, s8, s9
        WDRQ_FPAIR s0, s1, s9, 0
        WDRQ_FPAIR s2, s3, s9, 8
        WDRQ_FPAIR s4, s5, s9, 16
        WDRQ_FPAIR s6, s7, s9, 24
        WDRQ_FONE s8, s9, 32
    WDRQ_FBLOCK_LEAVE wdrq_f32_block9, s0, s8

    .text
"#
);

/// A block job for the assembly (field offsets are fixed).
#[repr(C)]
struct Job {
    base: *const u8,
    offs: *const u32,
    vals: *const f32,
    n: u32,
    acc: *mut f32,
}

extern "C" {
    fn wdrq_f32_block25(job: *const Job);
    fn wdrq_f32_block9(job: *const Job);
}

/// One float layer's bytes, validated by `F32Mlp::new` (lengths and finiteness).
#[derive(Debug, Clone, Copy)]
struct Layer<'a> {
    weights: &'a [u8],
    bias: &'a [u8],
}

/// The paper's 8-150-150-9 float network.
#[derive(Debug, Clone, Copy)]
pub struct FastF32<'a> {
    portable: F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>,
    layers: [Layer<'a>; 3],
}

#[inline(always)]
fn word(bytes: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([
        bytes[4 * i],
        bytes[4 * i + 1],
        bytes[4 * i + 2],
        bytes[4 * i + 3],
    ])
}

impl<'a> FastF32<'a> {
    /// Wraps the validated network and the same layer bytes it was built from.
    pub fn new(
        portable: F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>,
        layers: [(&'a [u8], &'a [u8]); 3],
    ) -> Self {
        Self {
            portable,
            layers: layers.map(|(weights, bias)| Layer { weights, bias }),
        }
    }

    /// The kernel over the layers of `view`, with `portable` the float network validated from
    /// the same view.
    pub fn from_view(
        view: &ModelView<'a>,
        portable: F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>,
    ) -> Self {
        let layers = &view.body().layers;
        Self::new(
            portable,
            [0, 1, 2].map(|k| (layers[k].weights, layers[k].bias)),
        )
    }

    /// policy-core's network over the same bytes.
    pub fn portable(&self) -> &F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS> {
        &self.portable
    }

    /// Q-values for a raw state, equal to `F32Mlp::q_values_portable` bit for bit.
    pub fn q_values(&self, state: &[f32; 8]) -> [f32; 9] {
        let x = self.portable.normalise(state);
        let h1: [f32; 150] = dense::<8, 150, 25>(&self.layers[0], &x, true, wdrq_f32_block25);
        let h2: [f32; 150] = dense::<150, 150, 25>(&self.layers[1], &h1, true, wdrq_f32_block25);
        dense::<150, 9, 9>(&self.layers[2], &h2, false, wdrq_f32_block9)
    }
}

/// One dense layer; `B` accumulators per block (`OUT` must be a multiple of `B`), `kernel`
/// the assembly routine for `B`.
#[inline(always)]
fn dense<const IN: usize, const OUT: usize, const B: usize>(
    layer: &Layer<'_>,
    x: &[f32; IN],
    relu: bool,
    kernel: unsafe extern "C" fn(*const Job),
) -> [f32; OUT] {
    const { assert!(OUT.is_multiple_of(B) && (B == 25 || B == 9)) };
    assert!(layer.weights.len() == 4 * IN * OUT && layer.bias.len() == 4 * OUT);
    // The inputs policy-core does not skip, in order, with their rows' byte offsets.
    let mut offs = [0u32; IN];
    let mut vals = [0.0f32; IN];
    let mut n = 0;
    for (i, &xi) in x.iter().enumerate() {
        if xi != 0.0 {
            offs[n] = (4 * i * OUT) as u32;
            vals[n] = xi;
            n += 1;
        }
    }
    let mut out = [0.0f32; OUT];
    for j0 in (0..OUT).step_by(B) {
        let mut acc: [f32; B] = core::array::from_fn(|b| word(layer.bias, j0 + b));
        let job = Job {
            base: layer.weights[4 * j0..].as_ptr(),
            offs: offs.as_ptr(),
            vals: vals.as_ptr(),
            n: n as u32,
            acc: acc.as_mut_ptr(),
        };
        // SAFETY: for every active input i < IN, columns j0..j0 + B of row i lie inside the
        // IN * OUT weights (asserted), i.e. base + 4 * i * OUT + 4 * (B - 1) + 3 is in bounds;
        // `offs`/`vals` hold n entries and `acc` B aligned floats; `kernel` handles exactly B.
        unsafe { kernel(&job) };
        for (o, a) in out[j0..j0 + B].iter_mut().zip(acc) {
            *o = if relu { a.max(0.0) } else { a };
        }
    }
    out
}
