//! Comparing QEMU output with the expected files, and running QEMU under a timeout.

use std::io::Read;
use std::process::{Command, ExitStatus, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use super::*;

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
pub(crate) fn lines_within_ulp(a: &str, b: &str, tol: u32) -> Option<u32> {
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
pub(crate) fn f32_token(t: &str) -> Option<f32> {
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
pub(crate) type Captured = (Option<ExitStatus>, String, String);

/// Runs `cmd` with piped output, killing it after `timeout`.
pub(crate) fn run_with_timeout(cmd: &mut Command, timeout: Duration) -> Result<Captured, String> {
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
pub(crate) fn spawn_reader<R: Read + Send + 'static>(mut pipe: R) -> thread::JoinHandle<String> {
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
pub(crate) const MAX_LCS_CELLS: usize = 4_000_000;

/// Cheap diff for huge outputs: compares line `n` with line `n`, no realignment.
pub(crate) fn positional_diff(a: &[&str], b: &[&str]) -> String {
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
