//! Which Cortex-M kernels a target can run, decided from the target's name.
//!
//! rustc reports no `target_feature` for the DSP extension or the FPU of `thumbv7em`
//! targets, so build scripts decide from the name and set a `--cfg`:
//! * `wdrq_dsp`: the DSP extension (`SMLAD`, `SXTB16`), part of ARMv7E-M and ARMv8-M Mainline;
//! * `wdrq_fpu`: a single-precision FPU with the hard-float ABI (FPv4-SP on the Cortex-M4F).
//!
//! policy-core's own build script includes this file, and the firmware's calls it, so the
//! images and the kernels they link always agree.

/// Whether `target` (a rustc target name) has the DSP extension.
pub fn has_dsp(target: &str) -> bool {
    target.starts_with("thumbv7em") || target.starts_with("thumbv8m.main")
}

/// Whether `target` has a single-precision FPU with the hard-float ABI.
pub fn has_fpu(target: &str) -> bool {
    target.starts_with("thumbv7em") && target.ends_with("eabihf")
}

/// Every kernel cfg, each with whether `target` sets it.
pub fn kernel_cfgs(target: &str) -> [(&'static str, bool); 2] {
    [("wdrq_dsp", has_dsp(target)), ("wdrq_fpu", has_fpu(target))]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_boards_targets_get_their_kernels_and_the_host_none() {
        let on = |t: &str| kernel_cfgs(t).map(|(_, set)| set);
        assert_eq!(on("thumbv7em-none-eabihf"), [true, true]);
        assert_eq!(on("thumbv7em-none-eabi"), [true, false]);
        assert_eq!(on("thumbv8m.main-none-eabihf"), [true, false]);
        assert_eq!(on("thumbv7m-none-eabi"), [false, false]);
        assert_eq!(on("thumbv6m-none-eabi"), [false, false]);
        assert_eq!(on("x86_64-unknown-linux-gnu"), [false, false]);
    }
}
