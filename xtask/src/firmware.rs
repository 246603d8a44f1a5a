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
//! * `max-stack=N`: its `metric stack_inference` (bytes) must not exceed N.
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
use std::fmt::Write as _;
use std::fs;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use crate::steps::{self, StepResult};

/// Longest a single QEMU run may take before it is killed and the run fails.
pub const QEMU_TIMEOUT: Duration = Duration::from_secs(60);

/// Name of the run list inside `firmware/`.
pub const RUNS_FILE: &str = "qemu-runs.txt";

/// Name of the size snapshot inside `firmware/`.
pub const SNAPSHOT_FILE: &str = "size-snapshot.txt";

/// Allowed growth of flash or RAM over the snapshot, in percent.
pub const GROWTH_PERCENT: u64 = 5;

/// Start of RAM on both boards; allocated sections from here on occupy RAM.
const RAM_START: u32 = 0x2000_0000;

/// One line of `qemu-runs.txt`.
#[derive(Debug, PartialEq, Eq)]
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
}

impl Run {
    fn name(&self) -> String {
        format!("{} on {}", self.bin, self.board)
    }
}

/// Returns `firmware/` under `root` if it holds a `Cargo.toml`.
pub fn crate_dir(root: &Path) -> Option<PathBuf> {
    let dir = root.join("firmware");
    dir.join("Cargo.toml").is_file().then_some(dir)
}

/// Whether `WDRQ_BLESS` asks for snapshots to be rewritten (`1` or `true`).
fn blessing() -> bool {
    env::var("WDRQ_BLESS").is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

/// What a passing run measured.
struct RunReport {
    metrics: BTreeMap<String, String>,
    sizes: Sizes,
    max_ulp: u32,
}

/// Builds the firmware crate and checks every run in its run list.
pub fn check(dir: &Path) -> StepResult {
    let runs = load_runs(dir)?;
    steps::cargo(dir, &["build", "--release"])?;
    let targets: BTreeSet<&str> = runs.iter().map(|r| r.target.as_str()).collect();
    for target in &targets {
        steps::cargo(dir, &["build", "--release", "--target", target])?;
    }
    if runs.is_empty() {
        println!("firmware: built; no QEMU runs listed in firmware/{RUNS_FILE}");
        return Ok(());
    }
    let target_dir = target_dir(dir);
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

/// Reads and parses `firmware/qemu-runs.txt`; a missing file means no runs.
fn load_runs(dir: &Path) -> Result<Vec<Run>, String> {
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
                _ => return Err(bad("unknown option (exit, ulp, max-insns, max-stack)")),
            }
        }
        runs.push(run);
    }
    Ok(runs)
}

/// A QEMU machine we know.
struct Board {
    name: &'static str,
    cpu: &'static str,
    fpu: bool,
}

/// QEMU machines we know, with the CPU each needs.
const BOARDS: [Board; 2] = [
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

fn board_info(board: &str) -> Option<&'static Board> {
    BOARDS.iter().find(|b| b.name == board)
}

/// Where cargo puts the firmware build output.
fn target_dir(dir: &Path) -> PathBuf {
    match env::var_os("CARGO_TARGET_DIR") {
        Some(t) if !t.is_empty() => dir.join(t),
        _ => dir.join("target"),
    }
}

/// Runs one image under QEMU, compares its stdout with the expected file and checks its
/// exit status, metrics, budgets and (on FPU-less boards) the absence of floating point.
fn check_run(dir: &Path, target_dir: &Path, run: &Run) -> Result<RunReport, String> {
    let elf_path = target_dir.join(&run.target).join("release").join(&run.bin);
    if !elf_path.is_file() {
        return Err(format!(
            "{RUNS_FILE}:{}: no ELF at {} (is `{}` a binary of the firmware crate?)",
            run.line,
            elf_path.display(),
            run.bin
        ));
    }
    let expected_path = dir.join(&run.expected);
    let expected = fs::read_to_string(&expected_path)
        .map_err(|e| format!("could not read {}: {e}", expected_path.display()))?;
    let board = board_info(&run.board).ok_or_else(|| format!("unknown board `{}`", run.board))?;

    let mut cmd = Command::new("qemu-system-arm");
    cmd.args(["-cpu", board.cpu, "-machine", &run.board, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=0", "-kernel"])
        .arg(&elf_path)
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

    let bytes = fs::read(&elf_path).map_err(|e| format!("{}: {e}", elf_path.display()))?;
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
        if !soft.is_empty() {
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
        return Ok(RunReport {
            metrics,
            sizes,
            max_ulp,
        });
    }
    if !stderr.trim().is_empty() {
        println!("qemu stderr:\n{}", stderr.trim_end());
    }
    Err(problems.join("; "))
}

/// `metric <name> <value>` lines of the firmware's stderr.
fn parse_metrics(stderr: &str) -> BTreeMap<String, String> {
    stderr
        .lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("metric ")?;
            let (k, v) = rest.split_once(' ')?;
            Some((k.to_owned(), v.trim().to_owned()))
        })
        .collect()
}

fn metric_u64(metrics: &BTreeMap<String, String>, key: &str) -> Option<u64> {
    metrics.get(key).and_then(|v| v.parse().ok())
}

/// Self-check counts and budgets.
fn check_metrics(run: &Run, metrics: &BTreeMap<String, String>) -> Vec<String> {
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

/// Compares QEMU's stdout with the expected text; with `ulp > 0`, lines that differ only in
/// f32 tokens (`<bits>/<decimal>`) within `ulp` units in the last place count as equal.
/// Returns the diff (if any) and the largest ulp distance tolerated.
pub fn compare_output(expected: &str, actual: &str, ulp: u32) -> (Option<String>, u32) {
    let exp: Vec<&str> = expected.lines().collect();
    let mut max_seen = 0;
    let mut normalised = String::new();
    for (i, line) in actual.lines().enumerate() {
        let tolerated = exp
            .get(i)
            .filter(|e| ulp > 0 && *e != &line)
            .and_then(|e| lines_within_ulp(e, line, ulp));
        match tolerated {
            Some(d) => {
                max_seen = max_seen.max(d);
                normalised.push_str(exp[i]);
            }
            None => normalised.push_str(line),
        }
        normalised.push('\n');
    }
    (line_diff(expected, &normalised), max_seen)
}

/// The largest ulp distance between corresponding f32 tokens if the lines are otherwise
/// identical and every distance is at most `tol`.
fn lines_within_ulp(a: &str, b: &str, tol: u32) -> Option<u32> {
    let sep = |c: char| c == ',' || c == ' ' || c == '=';
    let ta: Vec<&str> = a.split(sep).collect();
    let tb: Vec<&str> = b.split(sep).collect();
    if ta.len() != tb.len() {
        return None;
    }
    let mut worst = 0;
    for (x, y) in ta.iter().zip(&tb) {
        if x == y {
            continue;
        }
        let d = ulp_distance(f32_token(x)?, f32_token(y)?);
        if d > tol {
            return None;
        }
        worst = worst.max(d);
    }
    Some(worst)
}

/// The float of a `<8 hex digits>/<anything>` token.
fn f32_token(t: &str) -> Option<f32> {
    let (bits, _) = t.split_once('/')?;
    if bits.len() != 8 {
        return None;
    }
    u32::from_str_radix(bits, 16).ok().map(f32::from_bits)
}

/// Units in the last place between two floats (0 for equal values, including +0 and -0).
pub fn ulp_distance(a: f32, b: f32) -> u32 {
    let key = |v: f32| {
        let bits = v.to_bits() as i32;
        if bits < 0 {
            i32::MIN.wrapping_sub(bits)
        } else {
            bits
        }
    };
    key(a).abs_diff(key(b))
}

/// Output of [`run_with_timeout`]: exit status (`None` if killed on timeout), stdout, stderr.
type Captured = (Option<ExitStatus>, String, String);

/// Runs `cmd` with piped output, killing it after `timeout`.
fn run_with_timeout(cmd: &mut Command, timeout: Duration) -> Result<Captured, String> {
    let args: Vec<_> = cmd.get_args().collect();
    let shown = steps::display_command(cmd.get_program(), &args);
    println!("$ {shown}");
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not start `{shown}`: {e}"))?;
    let out = child.stdout.take().map(spawn_reader);
    let err = child.stderr.take().map(spawn_reader);

    let deadline = Instant::now() + timeout;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if Instant::now() >= deadline => {
                // Killing can only fail if it already exited; wait() reaps it either way.
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(format!("waiting for `{shown}` failed: {e}")),
        }
    };
    let collect = |h: Option<thread::JoinHandle<String>>| {
        h.map(|h| h.join().unwrap_or_default()).unwrap_or_default()
    };
    Ok((status, collect(out), collect(err)))
}

/// Reads a pipe to the end on its own thread, lossily as UTF-8.
fn spawn_reader<R: Read + Send + 'static>(mut pipe: R) -> thread::JoinHandle<String> {
    thread::spawn(move || {
        let mut buf = Vec::new();
        // A read error just truncates the capture; the diff will show it.
        let _ = pipe.read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).into_owned()
    })
}

/// Line-by-line diff of `expected` against `actual`; `None` if equal.
///
/// Lines are prefixed ` ` (same), `-` (only expected) or `+` (only actual), aligned on the
/// longest common subsequence of lines.
pub fn line_diff(expected: &str, actual: &str) -> Option<String> {
    let a: Vec<&str> = expected.lines().collect();
    let b: Vec<&str> = actual.lines().collect();
    if a == b {
        return None;
    }
    if a.len().saturating_mul(b.len()) > MAX_LCS_CELLS {
        return Some(positional_diff(&a, &b));
    }
    // lcs[i][j] = LCS length of a[i..] and b[j..].
    let mut lcs = vec![vec![0u32; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            lcs[i][j] = if a[i] == b[j] {
                lcs[i + 1][j + 1] + 1
            } else {
                lcs[i + 1][j].max(lcs[i][j + 1])
            };
        }
    }
    let mut out = String::new();
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        if i < a.len() && j < b.len() && a[i] == b[j] {
            out.push_str(&format!(" {}\n", a[i]));
            i += 1;
            j += 1;
        } else if i < a.len() && (j == b.len() || lcs[i + 1][j] >= lcs[i][j + 1]) {
            out.push_str(&format!("-{}\n", a[i]));
            i += 1;
        } else {
            out.push_str(&format!("+{}\n", b[j]));
            j += 1;
        }
    }
    Some(out)
}

/// Above this many LCS table cells [`line_diff`] falls back to [`positional_diff`].
const MAX_LCS_CELLS: usize = 4_000_000;

/// Cheap diff for huge outputs: compares line `n` with line `n`, no realignment.
fn positional_diff(a: &[&str], b: &[&str]) -> String {
    let mut out = String::new();
    for n in 0..a.len().max(b.len()) {
        match (a.get(n), b.get(n)) {
            (Some(x), Some(y)) if x == y => out.push_str(&format!(" {x}\n")),
            (x, y) => {
                if let Some(x) = x {
                    out.push_str(&format!("-{x}\n"));
                }
                if let Some(y) = y {
                    out.push_str(&format!("+{y}\n"));
                }
            }
        }
    }
    out
}

/// Where a `WDRQ_MODEL_*` blob ended up.
struct ModelPlacement {
    symbol: String,
    size: u32,
    addr: u32,
    section: String,
    flash: bool,
}

/// Section sizes of one image and its measured stack.
#[derive(Default)]
struct Sizes {
    text: u64,
    rodata: u64,
    data: u64,
    bss: u64,
    /// Allocated PROGBITS sections (what is programmed into flash).
    flash: u64,
    /// Allocated sections in RAM.
    ram_static: u64,
    /// Stack high-water mark over the whole run (`metric stack_high_water`).
    stack: u64,
    models: Vec<ModelPlacement>,
}

impl Sizes {
    fn of(elf: &elf::Elf, metrics: &BTreeMap<String, String>) -> Self {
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
    fn ram(&self) -> u64 {
        self.ram_static + self.stack
    }
}

fn print_size_report(reports: &[(&Run, RunReport)]) {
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
            println!("  {}: kernel {k}{portable}", run.name());
        }
    }
    println!();
}

/// `(bin, target)` -> `(flash, ram)` bytes.
type Snapshot = BTreeMap<(String, String), (u64, u64)>;

/// Parses the snapshot text.
fn parse_snapshot(text: &str) -> Result<Snapshot, String> {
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

fn render_snapshot(reports: &[(&Run, RunReport)]) -> String {
    let mut s = String::from(
        "# Flash and RAM of each QEMU run's image (bytes), checked by `cargo xtask firmware`:\n\
         # it fails when either grows more than 5% over these. Rewrite with\n\
         # `WDRQ_BLESS=1 cargo xtask firmware` after an intended change.\n\
         # flash = .vector_table + .text + .rodata + .data; ram = .data + .bss + .uninit + stack high-water\n",
    );
    let mut seen = BTreeSet::new();
    for (run, r) in reports {
        if seen.insert((&run.bin, &run.target)) {
            let _ = writeln!(
                s,
                "{} {} flash={} ram={}",
                run.bin,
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

fn check_snapshot(dir: &Path, reports: &[(&Run, RunReport)]) -> Result<(), String> {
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
        let key = (run.bin.clone(), run.target.clone());
        let Some(&(flash, ram)) = snap.get(&key) else {
            problems.push(format!(
                "no snapshot entry for {} {} (re-bless with WDRQ_BLESS=1)",
                run.bin, run.target
            ));
            continue;
        };
        for (what, old, new) in [("flash", flash, r.sizes.flash), ("RAM", ram, r.sizes.ram())] {
            if grew_too_much(old, new) {
                problems.push(format!(
                    "{} {}: {what} {new} bytes is more than {GROWTH_PERCENT}% over the snapshot's {old}",
                    run.bin, run.target
                ));
            } else if new * 100 < old * (100 - GROWTH_PERCENT) {
                println!(
                    "note: {} {}: {what} shrank from {old} to {new} bytes; consider \
                     `WDRQ_BLESS=1 cargo xtask firmware`",
                    run.bin, run.target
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

/// Builds the firmware with a corrupted copy of the int8 model (`WDRQ_MODEL_I8`) and expects
/// `build.rs` to refuse it with the reason; returns the reason line.
fn check_bad_model(dir: &Path, target_dir: &Path, target: &str) -> Result<String, String> {
    let source = match env::var_os("WDRQ_MODEL_I8") {
        Some(p) if !p.is_empty() => dir.join(p),
        _ => dir.join("../fixtures/placeholder-i8.wdrq"),
    };
    let mut bytes = fs::read(&source).map_err(|e| format!("{}: {e}", source.display()))?;
    if bytes.len() < 14 {
        return Err(format!("{} is too short to corrupt", source.display()));
    }
    // Flip bit 0 of the middle payload byte (the envelope: 10-byte head, u32 length at 6..10).
    let len = u32::from_le_bytes([bytes[6], bytes[7], bytes[8], bytes[9]]) as usize;
    let at = (10 + len / 2).min(bytes.len() - 1);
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

/// Soft-float routines in the symbol table: the AEABI and libgcc names, and Rust's
/// `compiler_builtins::float` / `libm` items (mangled).
fn soft_float_symbols(elf: &elf::Elf) -> Vec<String> {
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

/// A dependency-free reader of the ELF32 little-endian section headers and symbol table.
pub mod elf {
    /// `SHT_PROGBITS`.
    pub const SHT_PROGBITS: u32 = 1;
    /// `SHT_SYMTAB`.
    pub const SHT_SYMTAB: u32 = 2;
    const SHF_WRITE: u32 = 1;
    const SHF_ALLOC: u32 = 2;
    const SHF_EXECINSTR: u32 = 4;

    /// One section header.
    #[derive(Debug, Clone)]
    pub struct Section {
        /// Name from `.shstrtab`.
        pub name: String,
        /// `sh_type`.
        pub kind: u32,
        /// `sh_flags`.
        pub flags: u32,
        /// `sh_addr`.
        pub addr: u32,
        /// `sh_offset`.
        pub offset: u32,
        /// `sh_size`.
        pub size: u32,
    }

    impl Section {
        /// Occupies memory at run time.
        pub fn alloc(&self) -> bool {
            self.flags & SHF_ALLOC != 0
        }
        /// Writable at run time.
        pub fn writable(&self) -> bool {
            self.flags & SHF_WRITE != 0
        }
        /// Holds code.
        pub fn exec(&self) -> bool {
            self.flags & SHF_EXECINSTR != 0
        }
    }

    /// One symbol-table entry.
    #[derive(Debug, Clone)]
    pub struct Symbol {
        /// Name from the linked string table.
        pub name: String,
        /// `st_value` (the address; bit 0 set for Thumb functions).
        pub value: u32,
        /// `st_size`.
        pub size: u32,
        /// `st_shndx`.
        pub shndx: u16,
    }

    /// The parts of an ELF file the size report and the float check need.
    pub struct Elf<'a> {
        /// The file.
        pub bytes: &'a [u8],
        /// Section headers, index 0 included.
        pub sections: Vec<Section>,
        /// Every `.symtab` entry.
        pub symbols: Vec<Symbol>,
    }

    fn u16_at(b: &[u8], at: usize) -> Result<u16, String> {
        b.get(at..at + 2)
            .map(|s| u16::from_le_bytes([s[0], s[1]]))
            .ok_or_else(|| format!("truncated ELF (offset {at})"))
    }

    fn u32_at(b: &[u8], at: usize) -> Result<u32, String> {
        b.get(at..at + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
            .ok_or_else(|| format!("truncated ELF (offset {at})"))
    }

    fn c_str(b: &[u8], at: usize) -> String {
        let tail = b.get(at..).unwrap_or(&[]);
        let end = tail.iter().position(|&c| c == 0).unwrap_or(tail.len());
        String::from_utf8_lossy(&tail[..end]).into_owned()
    }

    impl<'a> Elf<'a> {
        /// Parses a 32-bit little-endian ELF file.
        pub fn parse(bytes: &'a [u8]) -> Result<Self, String> {
            if bytes.get(..4) != Some(b"\x7fELF".as_slice()) {
                return Err("not an ELF file".into());
            }
            if bytes.get(4) != Some(&1) || bytes.get(5) != Some(&1) {
                return Err("not a 32-bit little-endian ELF file".into());
            }
            let shoff = u32_at(bytes, 0x20)? as usize;
            let shentsize = usize::from(u16_at(bytes, 0x2e)?);
            let shnum = usize::from(u16_at(bytes, 0x30)?);
            let shstrndx = usize::from(u16_at(bytes, 0x32)?);
            if shentsize < 40 {
                return Err(format!("section header entries of {shentsize} bytes"));
            }
            let mut raw = Vec::with_capacity(shnum);
            for i in 0..shnum {
                let h = shoff + i * shentsize;
                raw.push((
                    u32_at(bytes, h)?,
                    Section {
                        name: String::new(),
                        kind: u32_at(bytes, h + 4)?,
                        flags: u32_at(bytes, h + 8)?,
                        addr: u32_at(bytes, h + 12)?,
                        offset: u32_at(bytes, h + 16)?,
                        size: u32_at(bytes, h + 20)?,
                    },
                    u32_at(bytes, h + 24)?,
                ));
            }
            let names_at = raw
                .get(shstrndx)
                .map(|(_, s, _)| s.offset as usize)
                .ok_or("no section name table")?;
            let mut sections = Vec::with_capacity(shnum);
            let mut links = Vec::with_capacity(shnum);
            for (name, mut sec, link) in raw {
                sec.name = c_str(bytes, names_at + name as usize);
                sections.push(sec);
                links.push(link as usize);
            }
            let mut symbols = Vec::new();
            for (i, sec) in sections.iter().enumerate() {
                if sec.kind != SHT_SYMTAB {
                    continue;
                }
                let strtab = sections
                    .get(links[i])
                    .map(|s| s.offset as usize)
                    .ok_or("symbol table without string table")?;
                let start = sec.offset as usize;
                for e in (0..sec.size as usize / 16).map(|k| start + 16 * k) {
                    symbols.push(Symbol {
                        name: c_str(bytes, strtab + u32_at(bytes, e)? as usize),
                        value: u32_at(bytes, e + 4)?,
                        size: u32_at(bytes, e + 8)?,
                        shndx: u16_at(bytes, e + 14)?,
                    });
                }
            }
            Ok(Self {
                bytes,
                sections,
                symbols,
            })
        }

        /// `[start, end)` address ranges of Thumb code: from each `$t` mapping symbol to the
        /// next mapping symbol (or the end of its executable section).
        pub fn code_ranges(&self) -> Vec<(u32, u32)> {
            let mut ranges = Vec::new();
            for (idx, sec) in self.sections.iter().enumerate() {
                if !(sec.exec() && sec.kind == SHT_PROGBITS) {
                    continue;
                }
                let mut marks: Vec<(u32, bool)> = self
                    .symbols
                    .iter()
                    .filter(|s| usize::from(s.shndx) == idx)
                    .filter_map(|s| {
                        let code = s.name == "$t" || s.name.starts_with("$t.");
                        let data = s.name == "$d" || s.name.starts_with("$d.");
                        (code || data).then_some((s.value, code))
                    })
                    .collect();
                marks.sort();
                let end = sec.addr + sec.size;
                for (k, &(at, code)) in marks.iter().enumerate() {
                    let next = marks.get(k + 1).map_or(end, |m| m.0).min(end);
                    if code && next > at {
                        ranges.push((at, next));
                    }
                }
            }
            ranges
        }

        /// Bytes of Thumb code found by [`Elf::code_ranges`].
        pub fn code_bytes(&self) -> u32 {
            self.code_ranges().iter().map(|(a, b)| b - a).sum()
        }

        fn read_code(&self, addr: u32) -> Option<u16> {
            let sec = self
                .sections
                .iter()
                .find(|s| s.exec() && s.addr <= addr && addr + 2 <= s.addr + s.size)?;
            let at = (sec.offset + addr - sec.addr) as usize;
            self.bytes
                .get(at..at + 2)
                .map(|b| u16::from_le_bytes([b[0], b[1]]))
        }

        /// 32-bit Thumb instructions in the coprocessor space (`0b111x_11xx` first halfword):
        /// on ARMv7-M these are exactly the FP (VFP, coprocessors 10/11) and other coprocessor
        /// instructions.
        pub fn coprocessor_instructions(&self) -> usize {
            let mut count = 0;
            for (start, end) in self.code_ranges() {
                let mut pc = start;
                while pc + 2 <= end {
                    let Some(hw) = self.read_code(pc) else { break };
                    if matches!(hw >> 11, 0b11101..=0b11111) {
                        if hw & 0xec00 == 0xec00 {
                            count += 1;
                        }
                        pc += 4;
                    } else {
                        pc += 2;
                    }
                }
            }
            count
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_runs_with_comments_and_blanks() {
        let text = "# board target bin expected\n\n\
                    mps2-an386 thumbv7em-none-eabihf hello expected/hello.txt # trailing\n\
                    lm3s6965evb   thumbv7m-none-eabi  policy  expected/policy.txt\n";
        let runs = parse_runs(text).unwrap();
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0].bin, "hello");
        assert_eq!(runs[0].line, 3);
        assert_eq!(runs[0].exit, 0);
        assert_eq!(runs[1].board, "lm3s6965evb");
        assert_eq!(runs[1].expected, PathBuf::from("expected/policy.txt"));
    }

    #[test]
    fn parses_options() {
        let text = "mps2-an386 t b e.txt exit=2 ulp=3 max-insns=40000 max-stack=4096\n";
        let run = &parse_runs(text).unwrap()[0];
        assert_eq!(
            (run.exit, run.ulp, run.max_insns, run.max_stack),
            (2, 3, Some(40000), Some(4096))
        );
        let err = parse_runs("mps2-an386 t b e.txt fast=1\n").unwrap_err();
        assert!(err.contains("unknown option"), "{err}");
        let err = parse_runs("mps2-an386 t b e.txt ulp\n").unwrap_err();
        assert!(err.contains("key=value"), "{err}");
        let err = parse_runs("mps2-an386 t b e.txt ulp=-1\n").unwrap_err();
        assert!(err.contains("integer"), "{err}");
    }

    #[test]
    fn rejects_bad_lines() {
        let err = parse_runs("mps2-an386 thumbv7em-none-eabihf hello\n").unwrap_err();
        assert!(err.contains("line 1") && err.contains("got 3"), "{err}");
        let err = parse_runs("\nvirt thumbv7m-none-eabi a b\n").unwrap_err();
        assert!(
            err.contains("line 2") && err.contains("unknown board"),
            "{err}"
        );
    }

    #[test]
    fn board_cpus() {
        let cpu = |b: &str| board_info(b).map(|b| (b.cpu, b.fpu));
        assert_eq!(cpu("mps2-an386"), Some(("cortex-m4", true)));
        assert_eq!(cpu("lm3s6965evb"), Some(("cortex-m3", false)));
        assert_eq!(cpu("virt"), None);
    }

    #[test]
    fn diff_equal_and_changed() {
        assert_eq!(line_diff("a\nb\n", "a\nb"), None);
        let d = line_diff("a\nb\nc\n", "a\nx\nc\nd\n").unwrap();
        assert_eq!(d, " a\n-b\n+x\n c\n+d\n");
        let big_a = "x\n".repeat(3000);
        let big_b = format!("{big_a}y\n");
        assert!(line_diff(&big_a, &big_b).unwrap().ends_with(" x\n+y\n"));
    }

    #[test]
    fn ulp_tolerant_comparison() {
        let one = 1.0f32.to_bits();
        let exp = format!("s0 action=1 q={one:08x}/1,{one:08x}/1\nend\n");
        let near = format!("s0 action=1 q={one:08x}/1,{:08x}/1.0000001\nend\n", one + 2);
        assert_eq!(compare_output(&exp, &exp, 0), (None, 0));
        assert!(compare_output(&exp, &near, 0).0.is_some());
        assert!(compare_output(&exp, &near, 1).0.is_some());
        assert_eq!(compare_output(&exp, &near, 2), (None, 2));
        // Other tokens must still match exactly.
        let other = near.replace("action=1", "action=2");
        assert!(compare_output(&exp, &other, 8).0.is_some());
        assert_eq!(ulp_distance(0.0, -0.0), 0);
        assert_eq!(
            ulp_distance(-f32::MIN_POSITIVE, f32::MIN_POSITIVE),
            0x0100_0000
        );
    }

    #[test]
    fn metrics_self_checks_and_budgets() {
        let m = parse_metrics(
            "qemu: warning\nmetric insns_max 39000\nmetric stack_inference 5000\n\
             metric selfcheck_a_identical 5\nmetric selfcheck_a_total 5\n\
             metric selfcheck_b_identical 4\nmetric selfcheck_b_total 5\n",
        );
        assert_eq!(m.get("insns_max").map(String::as_str), Some("39000"));
        let mut run = parse_runs("mps2-an386 t b e max-insns=40000 max-stack=4096\n")
            .unwrap()
            .remove(0);
        let problems = check_metrics(&run, &m);
        assert_eq!(problems.len(), 2, "{problems:?}");
        assert!(problems[0].contains("self-check b: 4 of 5"));
        assert!(problems[1].contains("5000 exceeds the budget 4096"));
        run.max_insns = Some(38000);
        run.max_stack = None;
        assert!(check_metrics(&run, &m)[1].contains("39000 exceeds"));
    }

    #[test]
    fn snapshot_round_trip_and_growth() {
        let snap = parse_snapshot("# c\npolicy-i8 thumbv7m-none-eabi flash=100 ram=20\n").unwrap();
        assert_eq!(
            snap.get(&("policy-i8".into(), "thumbv7m-none-eabi".into())),
            Some(&(100, 20))
        );
        assert!(parse_snapshot("a b flash=1\n").is_err());
        assert!(parse_snapshot("a b flash=x ram=1\n").is_err());
        assert!(!grew_too_much(100, 105));
        assert!(grew_too_much(100, 106));
        assert!(!grew_too_much(1000, 1050));
        assert!(grew_too_much(1000, 1051));
    }

    /// A minimal ELF32: `.text` (two Thumb instructions, one a VFP `vadd.f32`, then a literal
    /// marked `$d`), `.rodata`, `.bss`, a symbol table and the name tables.
    fn tiny_elf() -> Vec<u8> {
        let mut text = Vec::new();
        text.extend_from_slice(&0x4770u16.to_le_bytes()); // bx lr
        text.extend_from_slice(&[0x30, 0xee, 0x01, 0x0a]); // vadd.f32 s0, s0, s2
        text.extend_from_slice(&[0x00, 0xee, 0x00, 0xee]); // literal that looks like FP
        let rodata = [7u8; 12];
        let shstr = b"\0.text\0.rodata\0.bss\0.symtab\0.strtab\0.shstrtab\0".to_vec();
        let strtab = b"\0$t\0$d\0WDRQ_MODEL_X\0__addsf3\0".to_vec();
        let mut sym = vec![0u8; 16];
        let mut push_sym = |name: u32, value: u32, size: u32, shndx: u16| {
            sym.extend_from_slice(&name.to_le_bytes());
            sym.extend_from_slice(&value.to_le_bytes());
            sym.extend_from_slice(&size.to_le_bytes());
            sym.extend_from_slice(&[0, 0]);
            sym.extend_from_slice(&shndx.to_le_bytes());
        };
        push_sym(1, 0x400, 0, 1); // $t
        push_sym(4, 0x406, 0, 1); // $d
        push_sym(7, 0x1000, 12, 2); // WDRQ_MODEL_X
        push_sym(20, 0x401, 2, 1); // __addsf3
        let mut file = vec![0u8; 52];
        let place = |file: &mut Vec<u8>, data: &[u8]| {
            let at = file.len() as u32;
            file.extend_from_slice(data);
            at
        };
        let text_at = place(&mut file, &text);
        let ro_at = place(&mut file, &rodata);
        let sym_at = place(&mut file, &sym);
        let str_at = place(&mut file, &strtab);
        let shstr_at = place(&mut file, &shstr);
        let shoff = file.len() as u32;
        // name, type, flags, addr, offset, size, link
        let headers: [(u32, u32, u32, u32, u32, u32, u32); 7] = [
            (0, 0, 0, 0, 0, 0, 0),
            (1, 1, 6, 0x400, text_at, text.len() as u32, 0),
            (7, 1, 2, 0x1000, ro_at, 12, 0),
            (15, 8, 3, 0x2000_0000, 0, 64, 0),
            (20, 2, 0, 0, sym_at, sym.len() as u32, 5),
            (28, 3, 0, 0, str_at, strtab.len() as u32, 0),
            (36, 3, 0, 0, shstr_at, shstr.len() as u32, 0),
        ];
        for (name, kind, flags, addr, offset, size, link) in headers {
            for v in [name, kind, flags, addr, offset, size, link, 0, 4, 0] {
                file.extend_from_slice(&v.to_le_bytes());
            }
        }
        file[..6].copy_from_slice(b"\x7fELF\x01\x01");
        file[0x20..0x24].copy_from_slice(&shoff.to_le_bytes());
        file[0x2e..0x30].copy_from_slice(&40u16.to_le_bytes());
        file[0x30..0x32].copy_from_slice(&7u16.to_le_bytes());
        file[0x32..0x34].copy_from_slice(&6u16.to_le_bytes());
        file
    }

    #[test]
    fn elf_sections_symbols_and_fp_scan() {
        let bytes = tiny_elf();
        let e = elf::Elf::parse(&bytes).unwrap();
        let names: Vec<&str> = e.sections.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "",
                ".text",
                ".rodata",
                ".bss",
                ".symtab",
                ".strtab",
                ".shstrtab"
            ]
        );
        let sizes = Sizes::of(&e, &BTreeMap::new());
        assert_eq!(
            (
                sizes.text,
                sizes.rodata,
                sizes.bss,
                sizes.flash,
                sizes.ram()
            ),
            (10, 12, 64, 22, 64)
        );
        assert_eq!(sizes.models.len(), 1);
        assert!(sizes.models[0].flash && sizes.models[0].section == ".rodata");
        // The literal after `$d` is not decoded; the vadd is found.
        assert_eq!(e.code_ranges(), vec![(0x400, 0x406)]);
        assert_eq!(e.coprocessor_instructions(), 1);
        assert_eq!(soft_float_symbols(&e), vec!["__addsf3".to_owned()]);
        assert!(elf::Elf::parse(b"\x7fELF\x02\x01").is_err());
        assert!(elf::Elf::parse(b"MZ").is_err());
    }

    #[test]
    fn timeout_kills() {
        let mut cmd = Command::new("sleep");
        cmd.arg("5");
        let (status, _, _) = run_with_timeout(&mut cmd, Duration::from_millis(100)).unwrap();
        assert!(status.is_none());
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "echo hi; exit 3"]);
        let (status, out, _) = run_with_timeout(&mut cmd, Duration::from_secs(5)).unwrap();
        assert_eq!(status.and_then(|s| s.code()), Some(3));
        assert_eq!(out, "hi\n");
    }
}
