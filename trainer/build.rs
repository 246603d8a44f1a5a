//! Tells the crate whether this compiler can enable AVX-512 (stable from Rust 1.89; the
//! workspace's MSRV is 1.88), for the AVX-512 copies of the training step's elementwise loops.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(wdrq_avx512)");
    println!("cargo:rerun-if-changed=build.rs");
    if autocfg::new().probe_rustc_version(1, 89) {
        println!("cargo:rustc-cfg=wdrq_avx512");
    }
}
