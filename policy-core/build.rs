//! Tells the crate which Cortex-M kernels its target can run.
//!
//! rustc reports no `target_feature` for the DSP extension or the FPU of `thumbv7em` targets,
//! so the choice is made from the target name:
//! * `wdrq_dsp`: the DSP extension (`SMLAD`, `SXTB16`), part of ARMv7E-M and ARMv8-M Mainline;
//! * `wdrq_fpu`: a single-precision FPU with the hard-float ABI (FPv4-SP on the Cortex-M4F).

fn main() {
    println!("cargo::rustc-check-cfg=cfg(wdrq_dsp)");
    println!("cargo::rustc-check-cfg=cfg(wdrq_fpu)");
    println!("cargo:rerun-if-changed=build.rs");
    let target = std::env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv7em") || target.starts_with("thumbv8m.main") {
        println!("cargo:rustc-cfg=wdrq_dsp");
    }
    if target.starts_with("thumbv7em") && target.ends_with("eabihf") {
        println!("cargo:rustc-cfg=wdrq_fpu");
    }
}
