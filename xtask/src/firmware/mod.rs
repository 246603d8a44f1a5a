//! `firmware`: builds the `firmware/` crate, checks its images' QEMU output (RTIC-style) and
//! reports and guards their sizes.
//!
//! `firmware/qemu-runs.txt` lists one run per line, `#` starts a comment:
//!
//! ```text
//! <board> <target> <bin-name> <expected-output-file> [option=value]...
//! mps2-an386 thumbv7em-none-eabihf hello expected/hello.txt max-insns=40000
//! ```
//!
//! The expected file is relative to `firmware/`. The ELF is taken from
//! `$CARGO_TARGET_DIR` (relative paths resolved against `firmware/`) or `firmware/target`,
//! at `<target>/release/<bin-name>`. Each image runs under
//! `qemu-system-arm -semihosting-config enable=on,target=native -icount shift=0` (one
//! instruction per nanosecond of virtual time, which the firmware's SysTick instruction
//! counter relies on), must exit with the expected status (semihosting exit) within
//! [`QEMU_TIMEOUT`], and its stdout must match the expected file.
//!
//! Options:
//! * `exit=N`: the expected exit status (default 0);
//! * `ulp=N`: tokens `<8 hex digits>/<decimal>` (an f32's bits and its decimal) may differ by
//!   up to N units in the last place (default 0: the whole line must match);
//! * `max-insns=N`: the image's `metric insns_max` must not exceed N;
//! * `max-stack=N`: its `metric stack_inference` (bytes) must not exceed N;
//! * `soft-float=allowed`: soft-float routines may be linked on an FPU-less board;
//! * `library=generic` (C images only): link policy-ffi with every weight format and validate
//!   the whole header at start-up, instead of the image's one format and the trusted init.
//!
//! Only QEMU's stdout is compared: semihosting writes to `:tt` opened for writing
//! (`cortex_m_semihosting::hprintln!`) land there, while `heprintln!`, `SYS_WRITE0`/`SYS_WRITEC`
//! and QEMU's own warnings go to stderr, which is shown only when a run fails. The firmware
//! prints its measurements on stderr as `metric <name> <value>` lines; every
//! `selfcheck_<x>_identical` must equal its `selfcheck_<x>_total`.
//!
//! After the runs come:
//! * a size report read from each ELF's section headers (flash = allocated PROGBITS sections,
//!   i.e. `.vector_table`, `.text`, `.rodata` and `.data`'s load image; RAM = allocated
//!   sections at or above `0x2000_0000` plus the measured stack high-water mark), with the
//!   address and section of every `WDRQ_MODEL_*` blob, which must be read-only (flash);
//! * for boards without an FPU, proof that no floating point is linked: no soft-float
//!   routine in the symbol table and no coprocessor/FP instruction in the code (decoded
//!   between the ELF's `$t`/`$d` mapping symbols);
//! * the size check against `firmware/size-snapshot.txt`: a run fails if its flash or RAM
//!   grew more than [`GROWTH_PERCENT`]% (`WDRQ_BLESS=1` rewrites the snapshot instead);
//! * a build with a corrupted int8 model, which must fail in `build.rs` and name the reason.

use std::collections::{BTreeMap, BTreeSet};
use std::env;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use crate::steps::{self, StepResult};

mod c_images;
pub mod elf;
mod float_check;
mod models;
mod output;
mod sizes;
#[cfg(test)]
mod tests;

pub use models::check_model;

use float_check::*;
use output::*;
use sizes::*;

/// Longest a single QEMU run may take before it is killed and the run fails.
pub const QEMU_TIMEOUT: Duration = Duration::from_secs(60);

/// Name of the run list inside `firmware/`.
pub const RUNS_FILE: &str = "qemu-runs.txt";

/// Name of the size snapshot inside `firmware/`.
pub const SNAPSHOT_FILE: &str = "size-snapshot.txt";

/// Allowed growth of flash or RAM over the snapshot, in percent.
pub const GROWTH_PERCENT: u64 = 5;

/// Start of RAM on both boards; allocated sections from here on occupy RAM.
pub(crate) const RAM_START: u32 = 0x2000_0000;

/// One line of `qemu-runs.txt`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Run {
    /// QEMU `-machine` name, e.g. `mps2-an386`.
    pub board: String,
    /// Rust target triple the image is built for.
    pub target: String,
    /// Binary name inside the firmware crate.
    pub bin: String,
    /// Expected-stdout file, relative to `firmware/`.
    pub expected: PathBuf,
    /// 1-based line number in the run list, for messages.
    pub line: usize,
    /// Expected exit status.
    pub exit: i32,
    /// Allowed ulp distance of f32 tokens.
    pub ulp: u32,
    /// Budget for `metric insns_max`.
    pub max_insns: Option<u64>,
    /// Budget for `metric stack_inference`.
    pub max_stack: Option<u64>,
    /// Whether soft-float routines may be linked on an FPU-less board (`soft-float=allowed`;
    /// the C images validate the header's floats at start-up). FP instructions never may.
    pub soft_float_allowed: bool,
    /// Whether a C image links the generic library (`library=generic`: every weight format,
    /// full header validation at start-up).
    pub generic_library: bool,
}

impl Run {
    pub(crate) fn name(&self) -> String {
        format!("{} on {}", self.image(), self.board)
    }

    /// The image's name in reports and the size snapshot: the binary, marked when a C image
    /// links the generic library.
    pub(crate) fn image(&self) -> String {
        if self.generic_library {
            format!("{}+generic", self.bin)
        } else {
            self.bin.clone()
        }
    }
}

/// Returns `firmware/` under `root` if it holds a `Cargo.toml`.
pub fn crate_dir(root: &Path) -> Option<PathBuf> {
    let dir = root.join("firmware");
    dir.join("Cargo.toml").is_file().then_some(dir)
}

/// Whether `WDRQ_BLESS` asks for snapshots to be rewritten (`1` or `true`).
pub(crate) fn blessing() -> bool {
    env::var("WDRQ_BLESS").is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

/// What a passing run measured.
pub(crate) struct RunReport {
    metrics: BTreeMap<String, String>,
    sizes: Sizes,
    max_ulp: u32,
    /// Bytes of the `wdrq_*` functions (the C interface layer) in the image.
    abi_bytes: u64,
}

/// Builds the firmware crate and checks every run in its run list; the C images' arrays come
/// from the debug `wdrq` that `cli` names.
pub fn check(dir: &Path, cli: steps::DebugCli) -> StepResult {
    let runs = load_runs(dir)?;
    steps::cargo(dir, &["build", "--release"])?;
    build_targets(dir, &runs, &[])?;
    if runs.is_empty() {
        println!("firmware: built; no QEMU runs listed in firmware/{RUNS_FILE}");
        return Ok(());
    }
    let target_dir = steps::target_dir(dir);
    let mut failed = Vec::new();
    let mut reports = Vec::new();
    for run in &runs {
        match check_run(dir, &target_dir, run) {
            Ok(report) => {
                let ulp = if run.ulp > 0 {
                    format!(" (f32 within {} ulp; max seen {})", run.ulp, report.max_ulp)
                } else {
                    String::new()
                };
                println!("ok   {}{ulp}", run.name());
                reports.push((run, report));
            }
            Err(msg) => {
                println!("FAIL {}: {msg}", run.name());
                failed.push(run.name());
            }
        }
    }
    print_size_report(&reports);
    if let Err(msg) = c_images::check(dir, &reports, cli) {
        println!("FAIL C images: {msg}");
        failed.push("C images".into());
    }
    if let Err(msg) = check_snapshot(dir, &reports) {
        println!("FAIL size snapshot: {msg}");
        failed.push("size snapshot".into());
    }
    match check_bad_model(dir, &target_dir, &runs[0].target) {
        Ok(reason) => println!("ok   corrupted model rejected by build.rs: {reason}"),
        Err(msg) => {
            println!("FAIL corrupted model build check: {msg}");
            failed.push("corrupted model build check".into());
        }
    }
    if failed.is_empty() {
        println!("firmware: {} QEMU run(s) matched", runs.len());
        Ok(())
    } else {
        Err(format!(
            "{} firmware check(s) failed: {}",
            failed.len(),
            failed.join(", ")
        ))
    }
}

/// The Rust targets the runs need, each once.
pub(crate) fn run_targets(runs: &[Run]) -> BTreeSet<&str> {
    runs.iter().map(|r| r.target.as_str()).collect()
}

/// Builds the firmware (release) for every target the runs need, with `vars` (model
/// variables such as `WDRQ_MODEL_I8`) set for its build script.
pub(crate) fn build_targets(dir: &Path, runs: &[Run], vars: &[(&str, PathBuf)]) -> StepResult {
    for target in run_targets(runs) {
        let mut cmd = steps::cargo_command(dir, &["build", "--release", "--target", target]);
        cmd.envs(vars.iter().map(|(var, path)| (*var, path)));
        steps::run_command(&mut cmd)?;
    }
    Ok(())
}

/// Reads and parses `firmware/qemu-runs.txt`; a missing file means no runs.
pub(crate) fn load_runs(dir: &Path) -> Result<Vec<Run>, String> {
    let path = dir.join(RUNS_FILE);
    match fs::read_to_string(&path) {
        Ok(text) => parse_runs(&text).map_err(|e| format!("{}: {e}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            println!("firmware: no {} found; building only", path.display());
            Ok(Vec::new())
        }
        Err(e) => Err(format!("could not read {}: {e}", path.display())),
    }
}

/// Parses the run-list format described in the module docs.
pub fn parse_runs(text: &str) -> Result<Vec<Run>, String> {
    let mut runs = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() < 4 {
            return Err(format!(
                "line {}: expected 4 fields `<board> <target> <bin-name> <expected-output-file>` \
                 and options, got {}",
                i + 1,
                fields.len()
            ));
        }
        let [board, target, bin, expected] = [fields[0], fields[1], fields[2], fields[3]];
        if board_info(board).is_none() {
            return Err(format!(
                "line {}: unknown board `{board}`; known boards: {}",
                i + 1,
                BOARDS.iter().map(|b| b.name).collect::<Vec<_>>().join(", ")
            ));
        }
        let mut run = Run {
            board: board.to_owned(),
            target: target.to_owned(),
            bin: bin.to_owned(),
            expected: PathBuf::from(expected),
            line: i + 1,
            exit: 0,
            ulp: 0,
            max_insns: None,
            max_stack: None,
            soft_float_allowed: false,
            generic_library: false,
        };
        for opt in &fields[4..] {
            let bad = |why: &str| format!("line {}: option `{opt}`: {why}", i + 1);
            let (key, value) = opt
                .split_once('=')
                .ok_or_else(|| bad("expected `key=value`"))?;
            let number = || {
                value
                    .parse::<u64>()
                    .map_err(|_| bad("value is not a non-negative integer"))
            };
            match key {
                "exit" => {
                    run.exit = i32::try_from(number()?).map_err(|_| bad("exit status too large"))?
                }
                "ulp" => run.ulp = u32::try_from(number()?).map_err(|_| bad("too large"))?,
                "max-insns" => run.max_insns = Some(number()?),
                "max-stack" => run.max_stack = Some(number()?),
                "soft-float" if value == "allowed" => run.soft_float_allowed = true,
                "soft-float" => return Err(bad("the only value is `allowed`")),
                "library" if value == "generic" => run.generic_library = true,
                "library" => return Err(bad("the only value is `generic`")),
                _ => {
                    return Err(bad(
                        "unknown option (exit, ulp, max-insns, max-stack, soft-float, library)",
                    ))
                }
            }
        }
        runs.push(run);
    }
    Ok(runs)
}

/// A QEMU machine we know.
pub(crate) struct Board {
    name: &'static str,
    cpu: &'static str,
    fpu: bool,
}

/// QEMU machines we know, with the CPU each needs.
pub(crate) const BOARDS: [Board; 2] = [
    Board {
        name: "mps2-an386",
        cpu: "cortex-m4",
        fpu: true,
    },
    Board {
        name: "lm3s6965evb",
        cpu: "cortex-m3",
        fpu: false,
    },
];

pub(crate) fn board_info(board: &str) -> Option<&'static Board> {
    BOARDS.iter().find(|b| b.name == board)
}

/// Runs one image under QEMU, compares its stdout with the expected file and checks its
/// exit status, metrics, budgets and (on FPU-less boards) the absence of floating point.
pub(crate) fn check_run(dir: &Path, target_dir: &Path, run: &Run) -> Result<RunReport, String> {
    let elf_path = target_dir.join(&run.target).join("release").join(&run.bin);
    if !elf_path.is_file() {
        return Err(format!(
            "{RUNS_FILE}:{}: no ELF at {} (is `{}` a binary of the firmware crate?)",
            run.line,
            elf_path.display(),
            run.bin
        ));
    }
    check_elf(dir, &elf_path, run)
}

/// [`check_run`] of the image at `elf_path`; `dir` is where the run's paths are relative to.
pub(crate) fn check_elf(dir: &Path, elf_path: &Path, run: &Run) -> Result<RunReport, String> {
    let expected_path = dir.join(&run.expected);
    let expected = fs::read_to_string(&expected_path)
        .map_err(|e| format!("could not read {}: {e}", expected_path.display()))?;
    let board = board_info(&run.board).ok_or_else(|| format!("unknown board `{}`", run.board))?;

    let mut cmd = Command::new("qemu-system-arm");
    cmd.args(["-cpu", board.cpu, "-machine", &run.board, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=0", "-kernel"])
        .arg(elf_path)
        .current_dir(dir);
    let (status, stdout, stderr) = run_with_timeout(&mut cmd, QEMU_TIMEOUT)?;
    let actual = stdout.replace("\r\n", "\n");

    let mut problems = Vec::new();
    match status.map(|s| s.code()) {
        None => problems.push(format!(
            "QEMU timed out after {}s and was killed",
            QEMU_TIMEOUT.as_secs()
        )),
        Some(code) if code != Some(run.exit) => problems.push(format!(
            "QEMU exited with {}, expected status {}",
            status.map_or_else(String::new, |s| s.to_string()),
            run.exit
        )),
        Some(_) => {}
    }
    let (diff, max_ulp) = compare_output(&expected.replace("\r\n", "\n"), &actual, run.ulp);
    if let Some(diff) = &diff {
        problems.push(format!("stdout differs from {}", run.expected.display()));
        println!("--- expected ({})", run.expected.display());
        println!("+++ actual (qemu stdout of {})", run.bin);
        print!("{diff}");
    }
    let metrics = parse_metrics(&stderr);
    problems.extend(check_metrics(run, &metrics));

    let bytes = fs::read(elf_path).map_err(|e| format!("{}: {e}", elf_path.display()))?;
    let elf = elf::Elf::parse(&bytes).map_err(|e| format!("{}: {e}", elf_path.display()))?;
    let sizes = Sizes::of(&elf, &metrics);
    for m in &sizes.models {
        if !m.flash {
            problems.push(format!(
                "model blob {} lies in writable section {} (RAM), not in flash",
                m.symbol, m.section
            ));
        }
    }
    if board.fpu {
        println!(
            "     {}: {} FP/coprocessor instructions (FPU board; the same scan must find 0 on \
             FPU-less boards)",
            run.name(),
            elf.coprocessor_instructions()
        );
    } else {
        let soft = soft_float_symbols(&elf);
        let fp = elf.coprocessor_instructions();
        if soft.is_empty() && fp == 0 {
            println!(
                "     {}: no floating point linked (no soft-float symbol, 0 FP/coprocessor \
                 instructions in {} code bytes)",
                run.name(),
                elf.code_bytes()
            );
        }
        if !soft.is_empty() && run.soft_float_allowed {
            println!(
                "     {}: {} soft-float routines linked (allowed), 0 FP/coprocessor instructions \
                 required",
                run.name(),
                soft.len()
            );
        } else if !soft.is_empty() {
            problems.push(format!(
                "FPU-less board links soft-float routines: {}",
                soft.join(", ")
            ));
        }
        if fp > 0 {
            problems.push(format!(
                "FPU-less board image holds {fp} FP/coprocessor instructions"
            ));
        }
    }

    if problems.is_empty() {
        let abi_bytes = elf
            .symbols
            .iter()
            .filter(|s| s.name.starts_with("wdrq_") && s.value & 1 == 1)
            .map(|s| u64::from(s.size))
            .sum();
        return Ok(RunReport {
            metrics,
            sizes,
            max_ulp,
            abi_bytes,
        });
    }
    if !stderr.trim().is_empty() {
        println!("qemu stderr:\n{}", stderr.trim_end());
    }
    Err(problems.join("; "))
}

/// `metric <name> <value>` lines of the firmware's stderr.
pub(crate) fn parse_metrics(stderr: &str) -> BTreeMap<String, String> {
    stderr
        .lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("metric ")?;
            let (k, v) = rest.split_once(' ')?;
            Some((k.to_owned(), v.trim().to_owned()))
        })
        .collect()
}

pub(crate) fn metric_u64(metrics: &BTreeMap<String, String>, key: &str) -> Option<u64> {
    metrics.get(key).and_then(|v| v.parse().ok())
}

/// Self-check counts and budgets.
pub(crate) fn check_metrics(run: &Run, metrics: &BTreeMap<String, String>) -> Vec<String> {
    let mut problems = Vec::new();
    for (key, value) in metrics {
        if let Some(stem) = key
            .strip_prefix("selfcheck_")
            .and_then(|k| k.strip_suffix("_identical"))
        {
            let total = metrics.get(&format!("selfcheck_{stem}_total"));
            if total != Some(value) {
                problems.push(format!(
                    "self-check {stem}: {value} of {} identical",
                    total.map_or("?", String::as_str)
                ));
            }
        }
    }
    for (budget, key, what) in [
        (run.max_insns, "insns_max", "instructions per inference"),
        (
            run.max_stack,
            "stack_inference",
            "stack bytes per inference",
        ),
    ] {
        let Some(limit) = budget else { continue };
        match metric_u64(metrics, key) {
            Some(v) if v <= limit => {}
            Some(v) => problems.push(format!("{what}: {v} exceeds the budget {limit}")),
            None => problems.push(format!("{what}: no `metric {key}` reported")),
        }
    }
    problems
}

/// Builds the firmware with a corrupted copy of the int8 model (`WDRQ_MODEL_I8`) and expects
/// `build.rs` to refuse it with the reason; returns the reason line.
pub(crate) fn check_bad_model(
    dir: &Path,
    target_dir: &Path,
    target: &str,
) -> Result<String, String> {
    let source = match env::var_os("WDRQ_MODEL_I8") {
        Some(p) if !p.is_empty() => dir.join(p),
        _ => dir.join("../fixtures/placeholder-i8.wdrq"),
    };
    let mut bytes = fs::read(&source).map_err(|e| format!("{}: {e}", source.display()))?;
    // Flip bit 0 of the middle payload byte, as the `corrupt-model` image does.
    let at = policy_core::layout::envelope::payload_middle(&bytes)
        .ok_or_else(|| format!("{} is shorter than its envelope says", source.display()))?;
    bytes[at] ^= 1;
    let bad_dir = target_dir.join("bad-model-check");
    fs::create_dir_all(&bad_dir).map_err(|e| format!("{}: {e}", bad_dir.display()))?;
    let bad = bad_dir.join("corrupt-i8.wdrq");
    fs::write(&bad, &bytes).map_err(|e| format!("{}: {e}", bad.display()))?;
    let bad = fs::canonicalize(&bad).unwrap_or(bad);

    let mut cmd = Command::new("cargo");
    cmd.args(["check", "--release", "--lib", "--target", target])
        .env("WDRQ_MODEL_I8", &bad)
        .current_dir(dir);
    let args: Vec<_> = cmd.get_args().collect();
    println!(
        "$ WDRQ_MODEL_I8={} {}",
        bad.display(),
        steps::display_command(cmd.get_program(), &args)
    );
    let out = cmd
        .output()
        .map_err(|e| format!("could not run cargo check: {e}"))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let reason = text
        .lines()
        .find(|l| l.contains("WDRQ_MODEL_I8") && l.contains("model rejected"))
        .map(|l| l.trim().to_owned());
    match (out.status.success(), reason) {
        (false, Some(reason)) => Ok(reason),
        (true, _) => Err("the build accepted a corrupted model".into()),
        (false, None) => Err(format!(
            "the build failed, but not with build.rs's `model rejected` message:\n{text}"
        )),
    }
}
