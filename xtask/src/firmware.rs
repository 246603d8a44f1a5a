//! `firmware`: builds the `firmware/` crate and checks its images' QEMU output (RTIC-style).
//!
//! `firmware/qemu-runs.txt` lists one run per line, `#` starts a comment:
//!
//! ```text
//! <board> <target> <bin-name> <expected-output-file>
//! mps2-an386 thumbv7em-none-eabihf hello expected/hello.txt
//! ```
//!
//! The expected file is relative to `firmware/`. The ELF is taken from
//! `$CARGO_TARGET_DIR` (relative paths resolved against `firmware/`) or `firmware/target`,
//! at `<target>/release/<bin-name>`. Each image runs under
//! `qemu-system-arm -semihosting-config enable=on,target=native`, must exit 0
//! (semihosting exit) within [`QEMU_TIMEOUT`], and its stdout must match the expected file.
//!
//! Only QEMU's stdout is compared: semihosting writes to `:tt` opened for writing
//! (`cortex_m_semihosting::hprintln!`) land there, while `heprintln!`, `SYS_WRITE0`/`SYS_WRITEC`
//! and QEMU's own warnings go to stderr, which is shown only when a run fails.

use std::collections::BTreeSet;
use std::env;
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
}

/// Returns `firmware/` under `root` if it holds a `Cargo.toml`.
pub fn crate_dir(root: &Path) -> Option<PathBuf> {
    let dir = root.join("firmware");
    dir.join("Cargo.toml").is_file().then_some(dir)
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
    for run in &runs {
        if let Err(msg) = check_run(dir, &target_dir, run) {
            println!("FAIL {} on {}: {msg}", run.bin, run.board);
            failed.push(format!("{} on {}", run.bin, run.board));
        } else {
            println!("ok   {} on {}", run.bin, run.board);
        }
    }
    if failed.is_empty() {
        println!("firmware: {} QEMU run(s) matched", runs.len());
        Ok(())
    } else {
        Err(format!(
            "{} of {} QEMU run(s) failed: {}",
            failed.len(),
            runs.len(),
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
        let [board, target, bin, expected] = fields[..] else {
            return Err(format!(
                "line {}: expected 4 fields `<board> <target> <bin-name> <expected-output-file>`, got {}",
                i + 1,
                fields.len()
            ));
        };
        if cpu_for_board(board).is_none() {
            return Err(format!(
                "line {}: unknown board `{board}`; known boards: {}",
                i + 1,
                BOARDS
                    .iter()
                    .map(|(b, _)| *b)
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        runs.push(Run {
            board: board.to_owned(),
            target: target.to_owned(),
            bin: bin.to_owned(),
            expected: PathBuf::from(expected),
            line: i + 1,
        });
    }
    Ok(runs)
}

/// QEMU machines we know, with the CPU each needs.
const BOARDS: [(&str, &str); 2] = [("mps2-an386", "cortex-m4"), ("lm3s6965evb", "cortex-m3")];

/// The QEMU `-cpu` for a `-machine`, if the board is known.
pub fn cpu_for_board(board: &str) -> Option<&'static str> {
    BOARDS.iter().find(|(b, _)| *b == board).map(|(_, c)| *c)
}

/// Where cargo puts the firmware build output.
fn target_dir(dir: &Path) -> PathBuf {
    match env::var_os("CARGO_TARGET_DIR") {
        Some(t) if !t.is_empty() => dir.join(t),
        _ => dir.join("target"),
    }
}

/// Runs one image under QEMU and compares its stdout with the expected file.
fn check_run(dir: &Path, target_dir: &Path, run: &Run) -> Result<(), String> {
    let elf = target_dir.join(&run.target).join("release").join(&run.bin);
    if !elf.is_file() {
        return Err(format!(
            "{RUNS_FILE}:{}: no ELF at {} (is `{}` a binary of the firmware crate?)",
            run.line,
            elf.display(),
            run.bin
        ));
    }
    let expected_path = dir.join(&run.expected);
    let expected = fs::read_to_string(&expected_path)
        .map_err(|e| format!("could not read {}: {e}", expected_path.display()))?;
    let cpu = cpu_for_board(&run.board).ok_or_else(|| format!("unknown board `{}`", run.board))?;

    let mut cmd = Command::new("qemu-system-arm");
    cmd.args(["-cpu", cpu, "-machine", &run.board, "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(&elf)
        .current_dir(dir);
    let (status, stdout, stderr) = run_with_timeout(&mut cmd, QEMU_TIMEOUT)?;
    let actual = stdout.replace("\r\n", "\n");

    let mut problems = Vec::new();
    match status {
        None => problems.push(format!(
            "QEMU timed out after {}s and was killed",
            QEMU_TIMEOUT.as_secs()
        )),
        Some(s) if !s.success() => problems.push(format!("QEMU exited with {s}")),
        Some(_) => {}
    }
    let diff = line_diff(&expected.replace("\r\n", "\n"), &actual);
    if let Some(diff) = &diff {
        problems.push(format!("stdout differs from {}", run.expected.display()));
        println!("--- expected ({})", run.expected.display());
        println!("+++ actual (qemu stdout of {})", run.bin);
        print!("{diff}");
    }
    if problems.is_empty() {
        return Ok(());
    }
    if !stderr.trim().is_empty() {
        println!("qemu stderr:\n{}", stderr.trim_end());
    }
    Err(problems.join("; "))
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
        assert_eq!(runs[1].board, "lm3s6965evb");
        assert_eq!(runs[1].expected, PathBuf::from("expected/policy.txt"));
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
        assert_eq!(cpu_for_board("mps2-an386"), Some("cortex-m4"));
        assert_eq!(cpu_for_board("lm3s6965evb"), Some("cortex-m3"));
        assert_eq!(cpu_for_board("virt"), None);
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
