//! `include/wdrq.h` (at the repository root) is what cbindgen generates from this crate today.
//!
//! A C caller compiles against the committed header, so a change to the Rust interface that
//! is not regenerated into it would hand C code a stale layout. `WDRQ_BLESS=1` rewrites it.

use std::path::Path;

#[test]
fn committed_header_is_the_generated_one() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml"))
        .expect("policy-ffi/cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen parses policy-ffi")
        .write(&mut generated);
    let generated = String::from_utf8(generated).expect("cbindgen writes UTF-8");
    let path = crate_dir.join("../include/wdrq.h");
    if std::env::var_os("WDRQ_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("writing include/wdrq.h");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "{} differs from cbindgen's output; rerun with WDRQ_BLESS=1 and commit it",
        path.display()
    );
}
