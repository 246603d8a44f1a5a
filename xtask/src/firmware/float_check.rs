//! Proof that no floating point is linked into FPU-less images.

use super::elf;

/// Soft-float routines in the symbol table: the AEABI and libgcc names, and Rust's
/// `compiler_builtins::float` / `libm` items (mangled).
pub(crate) fn soft_float_symbols(elf: &elf::Elf) -> Vec<String> {
    const AEABI: [&str; 10] = [
        "__aeabi_f",
        "__aeabi_d",
        "__aeabi_i2f",
        "__aeabi_i2d",
        "__aeabi_ui2f",
        "__aeabi_ui2d",
        "__aeabi_l2f",
        "__aeabi_l2d",
        "__aeabi_ul2f",
        "__aeabi_ul2d",
    ];
    const LIBGCC_SUFFIXES: [&str; 18] = [
        "sf2", "sf3", "df2", "df3", "sfsi", "sfdi", "sfti", "dfsi", "dfdi", "dfti", "sisf", "disf",
        "tisf", "sidf", "didf", "tidf", "sfdf", "dfsf",
    ];
    let mut found: Vec<String> = elf
        .symbols
        .iter()
        .map(|s| s.name.as_str())
        .filter(|n| {
            let c_name = n.starts_with("__")
                && (AEABI.iter().any(|p| n.starts_with(p))
                    || LIBGCC_SUFFIXES.iter().any(|s| n.ends_with(s)));
            let rust_item = n.contains("17compiler_builtins5float") || n.contains("4libm");
            c_name || rust_item
        })
        .map(str::to_owned)
        .collect();
    found.sort();
    found.dedup();
    found
}
