//! `ensure-tools`: installs the Rust targets, rustup components, QEMU and GCC for Arm that CI
//! needs, only if missing.

use std::env;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::steps::{self, StepResult};

/// Cross targets the workspace and firmware build for.
pub const TARGETS: [&str; 3] = [
    "thumbv6m-none-eabi",
    "thumbv7em-none-eabihf",
    "thumbv7m-none-eabi",
];

/// Free space a clean `cargo xtask ci` needs, with margin: one wrote 10 GB on 2026-12-22, 5.7 GB
/// of it the Python step's venv (torch comes with stable-baselines3).
pub const DISK_NEEDED_BYTES: u64 = 12 << 30;

/// Installs whatever is missing of [`TARGETS`], rustfmt, clippy, `qemu-system-arm` and
/// `arm-none-eabi-gcc` (with newlib), and
/// reports the free disk space under `root`.
pub fn ensure_all(root: &Path) -> StepResult {
    report_disk(root);
    ensure_targets()?;
    ensure_component("rustfmt", "fmt")?;
    ensure_component("clippy", "clippy")?;
    ensure_msrv_toolchain()?;
    ensure_apt_tool("qemu-system-arm", &["qemu-system-arm"])?;
    // The C firmware images (firmware-c/): GCC for Arm and newlib, from Debian's packages.
    ensure_apt_tool(
        "arm-none-eabi-gcc",
        &["gcc-arm-none-eabi", "libnewlib-arm-none-eabi"],
    )
}

/// The workspace's declared minimum Rust version (root `Cargo.toml`), which the `msrv` step
/// builds with.
pub const MSRV: &str = "1.88";

/// Installs the [`MSRV`] toolchain (minimal profile) unless `cargo +MSRV --version` works.
fn ensure_msrv_toolchain() -> StepResult {
    if cargo_works(&[&format!("+{MSRV}"), "--version"]) {
        println!("toolchain {MSRV}: present");
        return Ok(());
    }
    println!("toolchain {MSRV}: installing (minimal profile)");
    steps::run(
        Path::new("."),
        "rustup",
        &["toolchain", "install", MSRV, "--profile", "minimal"],
    )
}

/// Adds the rustup targets from [`TARGETS`] that `rustup target list --installed` does not show.
pub fn ensure_targets() -> StepResult {
    let out = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| {
            format!("could not run `rustup target list --installed`: {e} (is rustup installed?)")
        })?;
    if !out.status.success() {
        return Err(format!(
            "`rustup target list --installed` exited with {}",
            out.status
        ));
    }
    let installed = String::from_utf8_lossy(&out.stdout);
    let missing = missing_targets(&installed, &TARGETS);
    if missing.is_empty() {
        println!("targets: all present ({})", TARGETS.join(", "));
        return Ok(());
    }
    println!("targets: installing missing {}", missing.join(", "));
    let mut args = vec!["target", "add"];
    args.extend(missing);
    steps::run(Path::new("."), "rustup", &args)
}

/// Prints the free space where the build goes, with a warning below [`DISK_NEEDED_BYTES`]: a
/// CI run once failed half-way with "No space left on device". Never fails the step (`df` may
/// be missing, and the need is an estimate).
fn report_disk(root: &Path) {
    let text = Command::new("df")
        .arg("-Pk")
        .arg(root)
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned());
    let gib = |b: u64| b as f64 / f64::from(1u32 << 30);
    match text.as_deref().and_then(df_available_bytes) {
        Some(free) if free < DISK_NEEDED_BYTES => println!(
            "disk: WARNING: {:.1} GiB free under {}, a clean run needs about {:.1} GiB",
            gib(free),
            root.display(),
            gib(DISK_NEEDED_BYTES)
        ),
        Some(free) => println!("disk: {:.1} GiB free under {}", gib(free), root.display()),
        None => println!("disk: free space unknown (`df -Pk` gave nothing readable)"),
    }
}

/// Available bytes from `df -Pk` output: the data line's fourth column, in KiB.
pub fn df_available_bytes(text: &str) -> Option<u64> {
    let line = text.lines().nth(1)?;
    let kib: u64 = line.split_whitespace().nth(3)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Returns the entries of `wanted` that do not appear as a line of `installed`.
pub fn missing_targets<'a>(installed: &str, wanted: &[&'a str]) -> Vec<&'a str> {
    let have: Vec<&str> = installed.lines().map(str::trim).collect();
    wanted
        .iter()
        .copied()
        .filter(|t| !have.contains(t))
        .collect()
}

/// Whether `cargo args...` runs and succeeds (output discarded).
fn cargo_works(args: &[&str]) -> bool {
    Command::new("cargo")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Adds rustup component `component` unless `cargo <subcommand> --version` already works.
fn ensure_component(component: &str, subcommand: &str) -> StepResult {
    if cargo_works(&[subcommand, "--version"]) {
        println!("component {component}: present");
        return Ok(());
    }
    println!("component {component}: `cargo {subcommand} --version` failed, installing");
    steps::run(Path::new("."), "rustup", &["component", "add", component])
}

/// Installs `packages` with apt-get (via sudo when not root) unless `binary` is on PATH.
fn ensure_apt_tool(binary: &str, packages: &[&str]) -> StepResult {
    if let Some(path) = find_on_path(binary) {
        println!("{binary}: present ({})", path.display());
        return Ok(());
    }
    let names = packages.join(" ");
    if find_on_path("apt-get").is_none() {
        return Err(format!(
            "{binary} is not on PATH and apt-get is not available to install it; install \
             {names} (Debian package names) by hand"
        ));
    }
    let root = is_root();
    if !root && find_on_path("sudo").is_none() {
        return Err(format!(
            "{binary} is not on PATH; installing {names} needs root, and sudo is not available"
        ));
    }
    println!("{binary}: not on PATH, installing {names} with apt-get");
    apt_get(root, &["update"])?;
    apt_get(root, &[&["install", "-y"], packages].concat())?;
    match find_on_path(binary) {
        Some(path) => {
            println!("{binary}: installed ({})", path.display());
            Ok(())
        }
        None => Err(format!(
            "apt-get installed {names} but {binary} is still not on PATH"
        )),
    }
}

/// Runs `apt-get args...` non-interactively, prefixed with `sudo env` when not root.
fn apt_get(root: bool, args: &[&str]) -> StepResult {
    let mut cmd = if root {
        let mut c = Command::new("apt-get");
        c.env("DEBIAN_FRONTEND", "noninteractive");
        c
    } else {
        let mut c = Command::new("sudo");
        c.args(["env", "DEBIAN_FRONTEND=noninteractive", "apt-get"]);
        c
    };
    cmd.args(args).stdin(Stdio::null());
    steps::run_command(&mut cmd)
}

/// Whether this process runs as uid 0 (per `id -u`; assumes not root if that fails).
fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Finds an executable file named `name` in a PATH directory.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = env::var_os("PATH")?;
    env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|candidate| is_executable(candidate))
}

#[cfg(unix)]
fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.metadata()
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

#[cfg(not(unix))]
fn is_executable(path: &Path) -> bool {
    path.is_file()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_targets_ignores_installed_and_whitespace() {
        let installed = "thumbv6m-none-eabi\n  x86_64-unknown-linux-gnu \nthumbv7m-none-eabi\n";
        assert_eq!(
            missing_targets(installed, &TARGETS),
            vec!["thumbv7em-none-eabihf"]
        );
        assert!(missing_targets(&TARGETS.join("\n"), &TARGETS).is_empty());
        assert_eq!(missing_targets("", &TARGETS), TARGETS.to_vec());
    }

    #[test]
    fn df_output_is_read() {
        let text = "Filesystem     1024-blocks      Used Available Capacity Mounted on\n\
                    /dev/vda         263174212  89000000 5872025      94% /\n";
        assert_eq!(df_available_bytes(text), Some(5_872_025 * 1024));
        assert_eq!(df_available_bytes("Filesystem\n"), None);
        assert_eq!(df_available_bytes(""), None);
        assert_eq!(df_available_bytes("h\n/dev/x 1 2 lots 3% /\n"), None);
    }

    #[test]
    fn path_lookup() {
        assert!(find_on_path("sh").is_some());
        assert!(find_on_path("definitely-not-a-real-tool-xyz").is_none());
    }
}
