//! The C firmware images (`firmware-c/`): built with `arm-none-eabi-gcc` and newlib against
//! policy-ffi's static library and arrays from `wdrq export --format c`, run under QEMU and
//! diffed against the Rust images' golden files, then measured beside the Rust images.
//!
//! `firmware-c/qemu-runs.txt` has the format of `firmware/qemu-runs.txt`; a run's `<bin>` is
//! one of [`IMAGES`], which says the model and the path the image runs. Everything is built
//! under `target/firmware-c/`.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use super::sizes::check_snapshot;
use super::{check_elf, parse_runs, Run, RunReport, RUNS_FILE};
use crate::steps::{self, StepResult};
use crate::tools::find_on_path;

/// The C images' directory under the repository root.
pub const DIR: &str = "firmware-c";

/// What one C image runs.
pub(crate) struct Image {
    /// The image name (the golden file's first line), as the Rust image's binary.
    pub(crate) bin: &'static str,
    /// The model under `fixtures/` (the Rust image's default).
    model: &'static str,
    /// The array's name (`WDRQ_MODEL_*`, which the size report finds).
    symbol: &'static str,
    /// The `main.c` path: `WDRQ_FLOAT`, `WDRQ_INTEGER` or `WDRQ_CORRUPT`.
    path: &'static str,
    /// policy-ffi's feature for the model's weight format (the one format the image links).
    feature: &'static str,
}

/// The images `main.c` builds, one per Rust image.
pub(crate) const IMAGES: [Image; 5] = [
    Image {
        bin: "policy-f32",
        model: "placeholder-f32.wdrq",
        symbol: "WDRQ_MODEL_F32",
        path: "WDRQ_FLOAT",
        feature: "format-f32",
    },
    Image {
        bin: "policy-i8",
        model: "placeholder-i8.wdrq",
        symbol: "WDRQ_MODEL_I8",
        path: "WDRQ_INTEGER",
        feature: "format-i8",
    },
    Image {
        bin: "policy-i16",
        model: "placeholder-i16.wdrq",
        symbol: "WDRQ_MODEL_I16",
        path: "WDRQ_INTEGER",
        feature: "format-i16",
    },
    Image {
        bin: "policy-i8o16",
        model: "placeholder-i8a16o16.wdrq",
        symbol: "WDRQ_MODEL_I8A16O16",
        path: "WDRQ_INTEGER",
        feature: "format-i8o16",
    },
    Image {
        bin: "corrupt-model",
        model: "placeholder-i8.wdrq",
        symbol: "WDRQ_MODEL_I8",
        path: "WDRQ_CORRUPT",
        feature: "format-i8",
    },
];

/// The library variant of a generic run: every format (policy-ffi's default features).
const GENERIC: &str = "all-formats";

/// The image a run of `firmware-c/qemu-runs.txt` names.
fn image_of(run: &Run) -> Result<&'static Image, String> {
    IMAGES
        .iter()
        .find(|i| i.bin == run.bin)
        .ok_or_else(|| format!("{DIR}/{RUNS_FILE}:{}: no C image `{}`", run.line, run.bin))
}

/// The policy-ffi feature set a run links: the image's format, or every format.
fn library_variant(run: &Run, image: &Image) -> &'static str {
    if run.generic_library {
        GENERIC
    } else {
        image.feature
    }
}

/// The C sources every image links.
const SOURCES: [&str; 4] = ["main.c", "board.c", "semihosting.c", "startup.c"];

/// `arm-none-eabi-gcc` code-generation flags matching a Rust target's CPU and float ABI.
pub(crate) fn cpu_flags(target: &str) -> Option<&'static [&'static str]> {
    match target {
        "thumbv7em-none-eabihf" => Some(&[
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfloat-abi=hard",
            "-mfpu=fpv4-sp-d16",
        ]),
        "thumbv7m-none-eabi" => Some(&["-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft"]),
        _ => None,
    }
}

/// The golden states as C arrays (`golden_states.h`), from `fixtures/golden/states.txt`.
pub(crate) fn golden_header(states_txt: &str) -> Result<String, String> {
    let mut names = Vec::new();
    let mut q16 = Vec::new();
    let mut bits = Vec::new();
    for (i, line) in states_txt.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = || {
            format!(
                "states.txt line {}: expected `<name> q16 <8 ints> f32 <8 hex>`",
                i + 1
            )
        };
        if f.len() != 19 || f[1] != "q16" || f[10] != "f32" {
            return Err(bad());
        }
        for v in &f[2..10] {
            v.parse::<i32>().map_err(|_| bad())?;
        }
        for v in &f[11..19] {
            u32::from_str_radix(v, 16).map_err(|_| bad())?;
        }
        names.push(format!("\"{}\"", f[0]));
        q16.push(format!("{{{}}}", f[2..10].join(", ")));
        bits.push(format!(
            "{{{}}}",
            f[11..19]
                .iter()
                .map(|v| format!("0x{v}u"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(format!(
        "/* Generated by `cargo xtask firmware` from fixtures/golden/states.txt. */\n\
         #include <stdint.h>\n#define GOLDEN_COUNT {}u\n\
         static const char *const GOLDEN_NAMES[GOLDEN_COUNT] = {{{}}};\n\
         static const int32_t GOLDEN_Q16[GOLDEN_COUNT][8] = {{{}}};\n\
         static const uint32_t GOLDEN_F32_BITS[GOLDEN_COUNT][8] = {{{}}};\n",
        names.len(),
        names.join(", "),
        q16.join(",\n    "),
        bits.join(",\n    ")
    ))
}

/// The workspace's target directory.
fn target_dir(root: &Path) -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(t) if !t.is_empty() => root.join(t),
        _ => root.join("target"),
    }
}

/// Builds and checks every run of `firmware-c/qemu-runs.txt` (none: nothing to do), then
/// prints their sizes and instruction counts beside the Rust images' in `rust`.
pub(crate) fn check(firmware: &Path, rust: &[(&Run, RunReport)]) -> StepResult {
    let root = firmware
        .parent()
        .ok_or_else(|| format!("{} has no parent", firmware.display()))?;
    let dir = root.join(DIR);
    let runs_path = dir.join(RUNS_FILE);
    let Ok(text) = fs::read_to_string(&runs_path) else {
        println!("C images: no {} found; skipped", runs_path.display());
        return Ok(());
    };
    let runs = parse_runs(&text).map_err(|e| format!("{}: {e}", runs_path.display()))?;
    let gcc = find_on_path("arm-none-eabi-gcc").ok_or(
        "arm-none-eabi-gcc is not on PATH; `cargo xtask ci` (ensure-tools) installs Debian's \
         gcc-arm-none-eabi and libnewlib-arm-none-eabi",
    )?;
    let target = target_dir(root);
    let build = target.join("firmware-c");
    fs::create_dir_all(build.join("models")).map_err(|e| format!("{}: {e}", build.display()))?;

    // One static library per target and format set, copied out of cargo's output (which the
    // next build with other features overwrites).
    let mut libraries = BTreeMap::new();
    for run in &runs {
        let image = image_of(run)?;
        let variant = library_variant(run, image);
        let key = (run.target.clone(), variant);
        if libraries.contains_key(&key) {
            continue;
        }
        // `cargo rustc --crate-type staticlib`: built beside the rlib (the manifest's crate
        // types), the archive gets no LTO and keeps every crate's objects, whose merged string
        // sections --gc-sections cannot drop (about 5 KB of core's panic paths).
        // Warnings denied: each format set is a configuration of policy-core's cfgs that no
        // other build compiles.
        let deny = format!("target.{}.rustflags=[\"-D\", \"warnings\"]", run.target);
        let mut args = vec![
            "rustc",
            "-p",
            "policy-ffi",
            "--profile",
            "firmware-c",
            "--target",
            &run.target,
            "--crate-type",
            "staticlib",
            "--config",
            &deny,
        ];
        if variant != GENERIC {
            args.extend(["--no-default-features", "--features", variant]);
        }
        steps::cargo(root, &args)?;
        let built = target
            .join(&run.target)
            .join("firmware-c")
            .join("libpolicy_ffi.a");
        let lib_dir = build.join("lib").join(format!("{}-{variant}", run.target));
        fs::create_dir_all(&lib_dir).map_err(|e| format!("{}: {e}", lib_dir.display()))?;
        let lib = lib_dir.join("libpolicy_ffi.a");
        fs::copy(&built, &lib)
            .map_err(|e| format!("{} -> {}: {e}", built.display(), lib.display()))?;
        libraries.insert(key, lib);
    }
    let states = root.join("fixtures/golden/states.txt");
    let states = fs::read_to_string(&states).map_err(|e| format!("{}: {e}", states.display()))?;
    let golden = build.join("golden_states.h");
    fs::write(&golden, golden_header(&states)?)
        .map_err(|e| format!("{}: {e}", golden.display()))?;

    // The arrays come from the CLI a firmware engineer uses (a debug build: it only copies).
    steps::cargo(root, &["build", "-p", "trainer", "--bin", "wdrq"])?;
    let wdrq = target.join("debug").join("wdrq");
    let mut failed = Vec::new();
    let mut reports = Vec::new();
    for run in &runs {
        let image = image_of(run)?;
        let flags = cpu_flags(&run.target).ok_or_else(|| {
            format!(
                "{DIR}/{RUNS_FILE}:{}: no C flags for target {}",
                run.line, run.target
            )
        })?;
        let stem = image.symbol.to_ascii_lowercase();
        let array = build.join("models").join(format!("{stem}.c"));
        steps::run_command(
            Command::new(&wdrq)
                .args([
                    "export",
                    "--format",
                    "c",
                    "--c-symbol",
                    image.symbol,
                    "--model",
                ])
                .arg(root.join("fixtures").join(image.model))
                .arg("--out")
                .arg(&array),
        )?;
        let out_dir = build.join(&run.target);
        fs::create_dir_all(&out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
        let elf = out_dir.join(format!("{}.elf", run.bin));
        let lib = &libraries[&(run.target.clone(), library_variant(run, image))];
        let mut cc = Command::new(&gcc);
        cc.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-g"])
            .args(flags)
            .args(["-ffunction-sections", "-fdata-sections", "-I"])
            .arg(&dir)
            .arg("-I")
            .arg(root.join("include"))
            .arg("-I")
            .arg(&build)
            .arg("-I")
            .arg(build.join("models"))
            .arg(format!("-DWDRQ_IMAGE=\"{}\"", run.bin))
            .arg(format!("-D{}", image.path))
            .arg(format!("-DWDRQ_MODEL_HEADER=\"{stem}.h\""))
            .arg(format!("-DWDRQ_MODEL_SYMBOL={}", image.symbol))
            .args(run.generic_library.then_some("-DWDRQ_FULL_INIT"))
            .args(SOURCES.iter().map(|s| dir.join(s)))
            .arg(&array)
            .arg(lib)
            .args(["-nostartfiles", "--specs=nano.specs", "-T"])
            .arg(dir.join("link.ld"))
            .args(["-Wl,--gc-sections", "-Wl,-z,noexecstack", "-o"])
            .arg(&elf);
        if let Err(msg) = steps::run_command(&mut cc) {
            println!("FAIL C {}: {msg}", run.name());
            failed.push(run.name());
            continue;
        }
        match check_elf(&dir, &elf, run) {
            Ok(report) => {
                println!("ok   C {}", run.name());
                reports.push((run, report));
            }
            Err(msg) => {
                println!("FAIL C {}: {msg}", run.name());
                failed.push(run.name());
            }
        }
    }
    print_comparison(&reports, rust);
    if let Err(msg) = check_snapshot(&dir, &reports) {
        println!("FAIL C size snapshot: {msg}");
        failed.push("C size snapshot".into());
    }
    if failed.is_empty() {
        println!(
            "C images: {} QEMU run(s) matched the Rust images' golden files",
            runs.len()
        );
        Ok(())
    } else {
        Err(format!(
            "{} C image run(s) failed: {}",
            failed.len(),
            failed.join(", ")
        ))
    }
}

/// Flash without the model blobs: the code and constants an image adds to its model.
fn flash_without_models(r: &RunReport) -> u64 {
    let models: u64 = r.sizes.models.iter().map(|m| u64::from(m.size)).sum();
    r.sizes.flash.saturating_sub(models)
}

/// The C images beside the Rust images of the same board and name.
fn print_comparison(c: &[(&Run, RunReport)], rust: &[(&Run, RunReport)]) {
    println!(
        "\nC images beside the Rust images (bytes; flash without the model blobs; instructions \
         per inference, mean over the golden states)"
    );
    println!(
        "{:<30} {:>9} {:>9} {:>7} {:>8} | {:>7} {:>7} | {:>9} {:>9} {:>7}",
        "run", "C flash", "Rust", "diff", "C ABI", "C RAM", "Rust", "C insns", "Rust", "ratio"
    );
    for (run, cr) in c {
        let twin = rust
            .iter()
            .find(|(r, _)| r.board == run.board && r.bin == run.bin && r.target == run.target);
        let c_flash = flash_without_models(cr);
        let c_insns = super::metric_u64(&cr.metrics, "insns_mean");
        let (r_flash, r_ram, r_insns) = match twin {
            Some((_, rr)) => (
                Some(flash_without_models(rr)),
                Some(rr.sizes.ram()),
                super::metric_u64(&rr.metrics, "insns_mean"),
            ),
            None => (None, None, None),
        };
        let show = |v: Option<u64>| v.map_or("-".to_owned(), |v| v.to_string());
        let diff = r_flash.map_or("-".to_owned(), |r| {
            format!("{:+}", c_flash as i64 - r as i64)
        });
        let ratio = match (c_insns, r_insns) {
            (Some(c), Some(r)) if r > 0 => format!("{:.3}", c as f64 / r as f64),
            _ => "-".to_owned(),
        };
        println!(
            "{:<30} {:>9} {:>9} {:>7} {:>8} | {:>7} {:>7} | {:>9} {:>9} {:>7}",
            run.name(),
            c_flash,
            show(r_flash),
            diff,
            cr.abi_bytes,
            cr.sizes.ram(),
            show(r_ram),
            show(c_insns),
            show(r_insns),
            ratio
        );
    }
    println!(
        "  (C ABI: bytes of the wdrq_* functions in the C image; the Rust policy-i8 image also \
         links a second model and the on-chip self-checks)\n"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_header_holds_every_state_and_refuses_bad_lines() {
        let text = "# comment\ns00 q16 1 2 3 4 5 6 7 -8 f32 3f800000 0 0 0 0 0 0 40000000 # x\n";
        let h = golden_header(text).unwrap();
        assert!(h.contains("#define GOLDEN_COUNT 1u"), "{h}");
        assert!(h.contains("{\"s00\"}"), "{h}");
        assert!(h.contains("{1, 2, 3, 4, 5, 6, 7, -8}"), "{h}");
        assert!(h.contains("0x3f800000u"), "{h}");
        let err = golden_header("s00 q16 1 2 3\n").unwrap_err();
        assert!(err.contains("line 1"), "{err}");
        assert!(golden_header("s00 q16 1 2 3 4 5 6 7 x f32 0 0 0 0 0 0 0 0\n").is_err());
    }

    #[test]
    fn every_image_has_a_path_and_every_c_target_flags() {
        for i in &IMAGES {
            assert!(["WDRQ_FLOAT", "WDRQ_INTEGER", "WDRQ_CORRUPT"].contains(&i.path));
            assert!(i.symbol.starts_with("WDRQ_MODEL_"));
            assert!(i.feature.starts_with("format-"));
        }
        assert!(cpu_flags("thumbv7em-none-eabihf")
            .unwrap()
            .contains(&"-mfloat-abi=hard"));
        assert!(cpu_flags("thumbv6m-none-eabi").is_none());
    }
}
