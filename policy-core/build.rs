//! Tells the crate which Cortex-M kernels its target can run (`src/kernel_cfg.rs` holds the
//! rule; the firmware's build script calls the same file through the library).

#[path = "src/kernel_cfg.rs"]
mod kernel_cfg;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/kernel_cfg.rs");
    let target = std::env::var("TARGET").unwrap_or_default();
    for (name, set) in kernel_cfg::kernel_cfgs(&target) {
        println!("cargo::rustc-check-cfg=cfg({name})");
        if set {
            println!("cargo:rustc-cfg={name}");
        }
    }
}
