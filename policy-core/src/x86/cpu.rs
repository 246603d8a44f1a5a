//! Run-time CPU feature detection without `std`, so that every x86-64 build (the C archive
//! of a plain `cargo build -p policy-ffi` included) picks the same kernels as the CLI.
//!
//! The rule is `std::is_x86_feature_detected!`'s: a feature bit of `cpuid` counts only when
//! the instruction set's register state is enabled by the OS. AVX, AVX2 and FMA use the `ymm`
//! registers, so they need `OSXSAVE` (the OS has enabled `xgetbv`) and `XCR0` bits 1 and 2
//! (the OS saves `xmm` and `ymm` state on a context switch); without them the instructions
//! fault or lose their upper halves. The answer is detected once and cached in an atomic
//! byte, so a dispatch costs one relaxed load afterwards.

use core::arch::x86_64::{__cpuid_count, _xgetbv, CpuidResult};
use core::sync::atomic::{AtomicU8, Ordering};

/// AVX2 (256-bit integer SIMD), what the integer kernels need.
pub(crate) const AVX2: u8 = 1 << 0;
/// FMA3 (fused multiply-add on `ymm` registers).
pub(crate) const FMA: u8 = 1 << 1;
/// `popcnt`.
pub(crate) const POPCNT: u8 = 1 << 2;
/// Everything the float kernel (`x86::mlp`) needs.
pub(crate) const FLOAT_KERNEL: u8 = AVX2 | FMA | POPCNT;

/// Set in [`DETECTED`] once it holds an answer: 0 means "not detected yet".
const KNOWN: u8 = 1 << 7;

/// The detected feature bits with [`KNOWN`], or 0 before the first query. Every thread
/// computes the same value, so a race only repeats the detection.
static DETECTED: AtomicU8 = AtomicU8::new(0);

/// Whether the CPU and the OS support every feature in `features` (bits of this module).
#[inline]
pub(crate) fn has(features: u8) -> bool {
    detected() & features == features
}

/// The feature bits, detected on the first call.
#[inline]
fn detected() -> u8 {
    let cached = DETECTED.load(Ordering::Relaxed);
    if cached & KNOWN != 0 {
        return cached;
    }
    let fresh = detect() | KNOWN;
    DETECTED.store(fresh, Ordering::Relaxed);
    fresh
}

/// Bits of `cpuid` leaf 1, `ecx`.
const LEAF1_FMA: u32 = 1 << 12;
const LEAF1_POPCNT: u32 = 1 << 23;
const LEAF1_XSAVE: u32 = 1 << 26;
const LEAF1_OSXSAVE: u32 = 1 << 27;
/// Bit of `cpuid` leaf 7, sub-leaf 0, `ebx`.
const LEAF7_AVX2: u32 = 1 << 5;
/// `XCR0` bits: the OS saves `xmm` (bit 1) and `ymm` upper halves (bit 2).
const XCR0_XMM_YMM: u64 = 0b110;

/// Reads `cpuid` and, when the OS has enabled it, `XCR0`, and decides.
#[cold]
fn detect() -> u8 {
    if cfg!(target_env = "sgx") {
        // An enclave cannot trust `cpuid` (the host supplies it); std reports nothing either.
        return 0;
    }
    let max_leaf = cpuid(0, 0).eax;
    let leaf1_ecx = if max_leaf >= 1 { cpuid(1, 0).ecx } else { 0 };
    let leaf7_ebx = if max_leaf >= 7 { cpuid(7, 0).ebx } else { 0 };
    let xcr0 = if leaf1_ecx & (LEAF1_XSAVE | LEAF1_OSXSAVE) == LEAF1_XSAVE | LEAF1_OSXSAVE {
        // SAFETY: `xgetbv` exists when the CPU reports XSAVE, and the OS allows it (instead of
        // raising #UD) when it has set CR4.OSXSAVE, which `cpuid` reports as OSXSAVE: both
        // bits were checked just above.
        unsafe { _xgetbv(0) }
    } else {
        0
    };
    decide(leaf1_ecx, leaf7_ebx, xcr0)
}

/// `cpuid` with a leaf and sub-leaf.
fn cpuid(leaf: u32, sub_leaf: u32) -> CpuidResult {
    // SAFETY: every x86-64 CPU has `cpuid`, and leaves above the maximum return zeros or the
    // highest leaf's values, never a fault. (Rust 1.88, the minimum version, declares it
    // `unsafe`; later versions made it safe, hence the allow.)
    #[allow(unused_unsafe)]
    unsafe {
        __cpuid_count(leaf, sub_leaf)
    }
}

/// The feature bits from `cpuid` leaf 1 `ecx`, leaf 7 `ebx` and `XCR0` (0 when unreadable).
/// `XCR0` counts only with `OSXSAVE`, and the `ymm` features only when it enables both states.
fn decide(leaf1_ecx: u32, leaf7_ebx: u32, xcr0: u64) -> u8 {
    let mut features = 0;
    if leaf1_ecx & LEAF1_POPCNT != 0 {
        features |= POPCNT;
    }
    let os_saves_ymm = leaf1_ecx & (LEAF1_XSAVE | LEAF1_OSXSAVE) == LEAF1_XSAVE | LEAF1_OSXSAVE
        && xcr0 & XCR0_XMM_YMM == XCR0_XMM_YMM;
    if os_saves_ymm {
        if leaf1_ecx & LEAF1_FMA != 0 {
            features |= FMA;
        }
        if leaf7_ebx & LEAF7_AVX2 != 0 {
            features |= AVX2;
        }
    }
    features
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL_LEAF1: u32 = LEAF1_FMA | LEAF1_POPCNT | LEAF1_XSAVE | LEAF1_OSXSAVE;

    #[test]
    fn ymm_features_need_osxsave_and_both_register_states() {
        assert_eq!(decide(ALL_LEAF1, LEAF7_AVX2, 0b111), FLOAT_KERNEL);
        // The OS has not enabled `xgetbv`: whatever XCR0 would say, no ymm feature.
        assert_eq!(
            decide(ALL_LEAF1 & !LEAF1_OSXSAVE, LEAF7_AVX2, 0b111),
            POPCNT
        );
        assert_eq!(decide(ALL_LEAF1 & !LEAF1_XSAVE, LEAF7_AVX2, 0b111), POPCNT);
        // The OS saves xmm but not ymm state (or the reverse).
        assert_eq!(decide(ALL_LEAF1, LEAF7_AVX2, 0b011), POPCNT);
        assert_eq!(decide(ALL_LEAF1, LEAF7_AVX2, 0b101), POPCNT);
        // Each feature from its own bit.
        assert_eq!(decide(ALL_LEAF1, 0, 0b111), FMA | POPCNT);
        assert_eq!(
            decide(ALL_LEAF1 & !LEAF1_FMA, LEAF7_AVX2, 0b111),
            AVX2 | POPCNT
        );
        assert_eq!(
            decide(ALL_LEAF1 & !LEAF1_POPCNT, LEAF7_AVX2, 0b111),
            AVX2 | FMA
        );
        assert_eq!(decide(0, 0, 0), 0);
    }

    #[cfg(feature = "std")]
    #[test]
    fn agrees_with_std_detection() {
        for (bit, name, std_says) in [
            (AVX2, "avx2", std::is_x86_feature_detected!("avx2")),
            (FMA, "fma", std::is_x86_feature_detected!("fma")),
            (POPCNT, "popcnt", std::is_x86_feature_detected!("popcnt")),
        ] {
            assert_eq!(has(bit), std_says, "{name}");
            // The uncached detection agrees with the cache.
            assert_eq!(detect() & bit != 0, std_says, "{name} (uncached)");
        }
        assert_eq!(
            has(FLOAT_KERNEL),
            std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
                && std::is_x86_feature_detected!("popcnt")
        );
        assert_ne!(
            DETECTED.load(Ordering::Relaxed) & KNOWN,
            0,
            "the answer is cached"
        );
    }
}
