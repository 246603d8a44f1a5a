//! Section sizes, the size report, and the growth check against the snapshot.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use super::*;

/// Where a `WDRQ_MODEL_*` blob ended up.
pub(crate) struct ModelPlacement {
    pub(crate) symbol: String,
    pub(crate) size: u32,
    pub(crate) addr: u32,
    pub(crate) section: String,
    pub(crate) flash: bool,
}

/// Section sizes of one image and its measured stack.
#[derive(Default)]
pub(crate) struct Sizes {
    pub(crate) text: u64,
    pub(crate) rodata: u64,
    pub(crate) data: u64,
    pub(crate) bss: u64,
    /// Allocated PROGBITS sections (what is programmed into flash).
    pub(crate) flash: u64,
    /// Allocated sections in RAM.
    pub(crate) ram_static: u64,
    /// Stack high-water mark over the whole run (`metric stack_high_water`).
    pub(crate) stack: u64,
    pub(crate) models: Vec<ModelPlacement>,
}

impl Sizes {
    pub(crate) fn of(elf: &elf::Elf, metrics: &BTreeMap<String, String>) -> Self {
        let mut s = Sizes {
            stack: metric_u64(metrics, "stack_high_water").unwrap_or(0),
            ..Sizes::default()
        };
        for sec in elf.sections.iter().filter(|s| s.alloc()) {
            let size = u64::from(sec.size);
            match sec.name.as_str() {
                ".text" => s.text += size,
                ".rodata" => s.rodata += size,
                ".data" => s.data += size,
                ".bss" | ".uninit" => s.bss += size,
                _ => {}
            }
            if sec.kind == elf::SHT_PROGBITS {
                s.flash += size;
            }
            if sec.addr >= RAM_START {
                s.ram_static += size;
            }
        }
        for sym in elf
            .symbols
            .iter()
            .filter(|s| s.name.starts_with("WDRQ_MODEL_"))
        {
            let sec = elf.sections.get(usize::from(sym.shndx));
            s.models.push(ModelPlacement {
                symbol: sym.name.clone(),
                size: sym.size,
                addr: sym.value,
                section: sec.map_or_else(|| "?".to_owned(), |s| s.name.clone()),
                flash: sec.is_some_and(|s| !s.writable() && s.addr < RAM_START),
            });
        }
        s
    }

    /// RAM including the stack high-water mark.
    pub(crate) fn ram(&self) -> u64 {
        self.ram_static + self.stack
    }
}

pub(crate) fn print_size_report(reports: &[(&Run, RunReport)]) {
    println!(
        "\nfirmware size report (bytes; flash = .vector_table + .text + .rodata + .data image; \
         RAM = .data + .bss + .uninit + stack high-water)"
    );
    println!(
        "{:<34} {:>7} {:>7} {:>5} {:>5} {:>7} {:>8} {:>6} | {:>8} {:>8} {:>8} {:>7}",
        "run",
        ".text",
        ".rodata",
        ".data",
        ".bss",
        "flash",
        "stack-hw",
        "RAM",
        "insn-min",
        "insn-avg",
        "insn-max",
        "inf-stk"
    );
    for (run, r) in reports {
        let s = &r.sizes;
        let m = |k: &str| r.metrics.get(k).map_or("-", String::as_str).to_owned();
        println!(
            "{:<34} {:>7} {:>7} {:>5} {:>5} {:>7} {:>8} {:>6} | {:>8} {:>8} {:>8} {:>7}",
            run.name(),
            s.text,
            s.rodata,
            s.data,
            s.bss,
            s.flash,
            s.stack,
            s.ram(),
            m("insns_min"),
            m("insns_mean"),
            m("insns_max"),
            m("stack_inference")
        );
    }
    for (run, r) in reports {
        for m in &r.sizes.models {
            println!(
                "  {}: {} = {} bytes at {:#010x} in {} ({})",
                run.name(),
                m.symbol,
                m.size,
                m.addr,
                m.section,
                if m.flash { "flash" } else { "RAM" }
            );
        }
        if let Some(k) = r.metrics.get("kernel") {
            let portable = r
                .metrics
                .get("insns_portable_mean")
                .map(|p| format!(", policy-core portable path {p} instructions on average"))
                .unwrap_or_default();
            let a16 = r
                .metrics
                .get("insns_a16_mean")
                .map(|p| format!(", 16-bit activations {p}"))
                .unwrap_or_default();
            println!("  {}: kernel {k}{portable}{a16}", run.name());
        }
    }
    println!();
}

/// `(bin, target)` -> `(flash, ram)` bytes.
pub(crate) type Snapshot = BTreeMap<(String, String), (u64, u64)>;

/// Parses the snapshot text.
pub(crate) fn parse_snapshot(text: &str) -> Result<Snapshot, String> {
    let mut out = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let value = |s: &str, key: &str| {
            s.strip_prefix(key)
                .and_then(|v| v.parse::<u64>().ok())
                .ok_or_else(|| format!("line {}: expected `{key}<bytes>`, got `{s}`", i + 1))
        };
        if f.len() != 4 {
            return Err(format!(
                "line {}: expected `<bin> <target> flash=<bytes> ram=<bytes>`",
                i + 1
            ));
        }
        out.insert(
            (f[0].to_owned(), f[1].to_owned()),
            (value(f[2], "flash=")?, value(f[3], "ram=")?),
        );
    }
    Ok(out)
}

pub(crate) fn render_snapshot(reports: &[(&Run, RunReport)]) -> String {
    let mut s = String::from(
        "# Flash and RAM of each QEMU run's image (bytes), checked by `cargo xtask firmware`:\n\
         # it fails when either grows more than 5% over these. Rewrite with\n\
         # `WDRQ_BLESS=1 cargo xtask firmware` after an intended change.\n\
         # flash = .vector_table + .text + .rodata + .data; ram = .data + .bss + .uninit + stack high-water\n",
    );
    let mut seen = BTreeSet::new();
    for (run, r) in reports {
        if seen.insert((run.image(), &run.target)) {
            let _ = writeln!(
                s,
                "{} {} flash={} ram={}",
                run.image(),
                run.target,
                r.sizes.flash,
                r.sizes.ram()
            );
        }
    }
    s
}

/// Whether `new` grew more than [`GROWTH_PERCENT`] over `old`.
pub fn grew_too_much(old: u64, new: u64) -> bool {
    new * 100 > old * (100 + GROWTH_PERCENT)
}

pub(crate) fn check_snapshot(dir: &Path, reports: &[(&Run, RunReport)]) -> Result<(), String> {
    let path = dir.join(SNAPSHOT_FILE);
    if blessing() {
        fs::write(&path, render_snapshot(reports))
            .map_err(|e| format!("writing {}: {e}", path.display()))?;
        println!("size snapshot: wrote {} (WDRQ_BLESS)", path.display());
        return Ok(());
    }
    let text = fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (create it with `WDRQ_BLESS=1 cargo xtask firmware`)",
            path.display()
        )
    })?;
    let snap = parse_snapshot(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut problems = Vec::new();
    for (run, r) in reports {
        let key = (run.image(), run.target.clone());
        let Some(&(flash, ram)) = snap.get(&key) else {
            problems.push(format!(
                "no snapshot entry for {} {} (re-bless with WDRQ_BLESS=1)",
                key.0, run.target
            ));
            continue;
        };
        for (what, old, new) in [("flash", flash, r.sizes.flash), ("RAM", ram, r.sizes.ram())] {
            if grew_too_much(old, new) {
                problems.push(format!(
                    "{} {}: {what} {new} bytes is more than {GROWTH_PERCENT}% over the snapshot's {old}",
                    key.0, run.target
                ));
            } else if new * 100 < old * (100 - GROWTH_PERCENT) {
                println!(
                    "note: {} {}: {what} shrank from {old} to {new} bytes; consider \
                     `WDRQ_BLESS=1 cargo xtask firmware`",
                    key.0, run.target
                );
            }
        }
    }
    if problems.is_empty() {
        println!("size snapshot: every run within {GROWTH_PERCENT}% of {SNAPSHOT_FILE}");
        Ok(())
    } else {
        Err(problems.join("; "))
    }
}
