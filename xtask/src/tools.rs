//! `ensure-tools`: installs the Rust targets, rustup components, QEMU, GCC for Arm, Python's
//! venv and Slurm that the xtask commands need, only if missing.
//!
//! [`needs`] is the one place that says which command needs which [`Tool`]; `main` ensures
//! them before a command runs (`ci` through its `ensure-tools` step), so a fresh machine gets
//! what it lacks installed, or one line saying what to run.

use std::env;
use std::ffi::OsString;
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

/// Something an xtask command runs that a fresh machine may lack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool {
    /// The rustup targets of [`TARGETS`] (the firmware and the no_std builds).
    CrossTargets,
    /// rustfmt (rustup component).
    Rustfmt,
    /// clippy (rustup component).
    Clippy,
    /// The [`MSRV`] toolchain.
    MsrvToolchain,
    /// `qemu-system-arm`, which runs the firmware images.
    Qemu,
    /// `arm-none-eabi-gcc` with newlib, which builds the C firmware images.
    ArmGcc,
    /// `python3` with its `venv` module (and pip's bootstrap, `ensurepip`).
    PythonVenv,
    /// Slurm's `slurmctld` and `slurmd`, and munge's `munged`.
    Slurm,
}

/// An xtask command, as far as the tools it needs go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// `cargo xtask ci`: every step's tools.
    Ci,
    /// `cargo xtask firmware [--model F]`.
    Firmware,
    /// `cargo xtask python`.
    Python,
    /// `cargo xtask bench` (policy-core's criterion benchmarks).
    Bench,
    /// `cargo xtask bench --peer` without `--install`: a given or existing Python.
    BenchPeer,
    /// `cargo xtask bench --peer --install`: creates the peers' venv.
    BenchPeerInstall,
    /// `cargo xtask slurm`.
    Slurm,
}

/// The tools `task` needs, in the order they are ensured.
pub fn needs(task: Task) -> &'static [Tool] {
    use Tool::*;
    match task {
        // fmt, clippy and msrv; the deploy and python steps' venvs; the firmware step.
        Task::Ci => &[
            CrossTargets,
            Rustfmt,
            Clippy,
            MsrvToolchain,
            Qemu,
            ArmGcc,
            PythonVenv,
        ],
        Task::Firmware => &[CrossTargets, Qemu, ArmGcc],
        Task::Python | Task::BenchPeerInstall => &[PythonVenv],
        Task::Bench | Task::BenchPeer => &[],
        Task::Slurm => &[Slurm],
    }
}

/// Where the tools are looked for: the directories of a `PATH` value.
#[derive(Debug, Clone)]
pub struct Host {
    path: Option<OsString>,
}

impl Host {
    /// This process's `PATH`.
    pub fn current() -> Self {
        Self {
            path: env::var_os("PATH"),
        }
    }

    /// A host whose programs are those of the `PATH` value `path` (tests point it at a
    /// directory without a tool).
    #[cfg(test)]
    pub fn with_path(path: impl Into<OsString>) -> Self {
        Self {
            path: Some(path.into()),
        }
    }

    /// Finds an executable file named `name` in a directory of this host's `PATH`.
    pub fn find(&self, name: &str) -> Option<PathBuf> {
        env::split_paths(self.path.as_ref()?)
            .map(|dir| dir.join(name))
            .find(|candidate| is_executable(candidate))
    }

    /// A command running `program` as found on this host's `PATH` (the bare name if it is not
    /// there, so starting it fails with the usual "not found"), with that `PATH`.
    fn command(&self, program: &str) -> Command {
        let mut cmd = Command::new(self.find(program).unwrap_or_else(|| program.into()));
        if let Some(path) = &self.path {
            cmd.env("PATH", path);
        }
        cmd
    }
}

/// Installs what `task` [`needs`] and is missing on `host`; the error is one line naming what
/// to run.
pub fn ensure_for(task: Task, host: &Host) -> StepResult {
    needs(task).iter().try_for_each(|&tool| ensure(tool, host))
}

/// Installs `tool` on `host` unless it is there.
pub fn ensure(tool: Tool, host: &Host) -> StepResult {
    match tool {
        Tool::CrossTargets => ensure_targets(host),
        Tool::Rustfmt => ensure_component(host, "rustfmt", "fmt"),
        Tool::Clippy => ensure_component(host, "clippy", "clippy"),
        Tool::MsrvToolchain => ensure_msrv_toolchain(host),
        Tool::Qemu => ensure_apt_tool(host, &["qemu-system-arm"], &["qemu-system-arm"]),
        // The C firmware images (firmware-c/): GCC for Arm and newlib, from Debian's packages.
        Tool::ArmGcc => ensure_apt_tool(
            host,
            &["arm-none-eabi-gcc"],
            &["gcc-arm-none-eabi", "libnewlib-arm-none-eabi"],
        ),
        Tool::PythonVenv => ensure_python_venv(host),
        Tool::Slurm => ensure_apt_tool(
            host,
            &["slurmctld", "slurmd", "munged"],
            &["slurm-wlm", "munge"],
        ),
    }
}

/// What the `ensure-tools` CI step does: reports the free disk space under `root` and
/// ensures the tools of [`Task::Ci`].
pub fn ensure_all(root: &Path) -> StepResult {
    report_disk(root);
    ensure_for(Task::Ci, &Host::current())
}

/// The workspace's declared minimum Rust version (root `Cargo.toml`), which the `msrv` step
/// builds with.
pub const MSRV: &str = "1.88";

/// Installs the [`MSRV`] toolchain (minimal profile) unless `cargo +MSRV --version` works.
fn ensure_msrv_toolchain(host: &Host) -> StepResult {
    if cargo_works(host, &[&format!("+{MSRV}"), "--version"]) {
        println!("toolchain {MSRV}: present");
        return Ok(());
    }
    let args = ["toolchain", "install", MSRV, "--profile", "minimal"];
    println!("toolchain {MSRV}: installing (minimal profile)");
    rustup(host, &args, &format!("the Rust {MSRV} toolchain"))
}

/// Runs `rustup args...` to get `what`; without rustup, the error says what to run.
fn rustup(host: &Host, args: &[&str], what: &str) -> StepResult {
    if host.find("rustup").is_none() {
        return Err(format!(
            "{what} is missing and rustup is not on PATH; install rustup (https://rustup.rs) \
             and run `rustup {}`",
            args.join(" ")
        ));
    }
    steps::run_command(host.command("rustup").args(args))
}

/// Adds the rustup targets from [`TARGETS`] that `rustup target list --installed` does not show.
fn ensure_targets(host: &Host) -> StepResult {
    let all_targets = || format!("rustup target add {}", TARGETS.join(" "));
    if host.find("rustup").is_none() {
        return Err(format!(
            "rustup is not on PATH, so the Rust targets cannot be checked; install rustup \
             (https://rustup.rs) and run `{}`",
            all_targets()
        ));
    }
    let out = host
        .command("rustup")
        .args(["target", "list", "--installed"])
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| {
            format!(
                "could not run `rustup target list --installed`: {e}; run `{}`",
                all_targets()
            )
        })?;
    if !out.status.success() {
        return Err(format!(
            "`rustup target list --installed` exited with {}; run `{}`",
            out.status,
            all_targets()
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
    steps::run_command(host.command("rustup").args(&args))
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

/// Whether `cargo args...` runs and succeeds on `host` (output discarded).
fn cargo_works(host: &Host, args: &[&str]) -> bool {
    host.command("cargo")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Adds rustup component `component` unless `cargo <subcommand> --version` already works.
fn ensure_component(host: &Host, component: &str, subcommand: &str) -> StepResult {
    if cargo_works(host, &[subcommand, "--version"]) {
        println!("component {component}: present");
        return Ok(());
    }
    println!("component {component}: `cargo {subcommand} --version` failed, installing");
    rustup(host, &["component", "add", component], component)
}

/// Installs Debian's `python3` and `python3-venv` unless `python3 -c "import venv, ensurepip"`
/// works: without ensurepip (Debian splits it off), `python3 -m venv` fails half-way.
fn ensure_python_venv(host: &Host) -> StepResult {
    let works = || {
        host.command("python3")
            .args(["-c", "import venv, ensurepip"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    ensure_apt(
        host,
        "python3 with venv",
        &["python3", "python3-venv"],
        &|| works().then(|| "`import venv, ensurepip` works".to_owned()),
    )
}

/// Installs `packages` with apt-get (via sudo when not root) unless every one of `binaries` is
/// on the host's PATH.
fn ensure_apt_tool(host: &Host, binaries: &[&str], packages: &[&str]) -> StepResult {
    let present = || {
        let found: Option<Vec<String>> = binaries
            .iter()
            .map(|b| host.find(b).map(|p| p.display().to_string()))
            .collect();
        found.map(|paths| paths.join(", "))
    };
    ensure_apt(host, &binaries.join(" and "), packages, &present)
}

/// Installs `packages` with apt-get unless `present` describes `what` as there; the error
/// says in one line what to install by hand.
fn ensure_apt(
    host: &Host,
    what: &str,
    packages: &[&str],
    present: &dyn Fn() -> Option<String>,
) -> StepResult {
    if let Some(found) = present() {
        println!("{what}: present ({found})");
        return Ok(());
    }
    let names = packages.join(" ");
    if host.find("apt-get").is_none() {
        return Err(format!(
            "{what}: not found, and apt-get is not available to install it; install {names} \
             (Debian package names) by hand"
        ));
    }
    let root = is_root(host);
    if !root && host.find("sudo").is_none() {
        return Err(format!(
            "{what}: not found; run `apt-get install -y {names}` as root (sudo is not \
             available)"
        ));
    }
    println!("{what}: not found, installing {names} with apt-get");
    apt_get(host, root, &["update"])?;
    apt_get(host, root, &[&["install", "-y"], packages].concat())?;
    match present() {
        Some(found) => {
            println!("{what}: installed ({found})");
            Ok(())
        }
        None => Err(format!(
            "apt-get installed {names} but {what} is still not found"
        )),
    }
}

/// Runs `apt-get args...` non-interactively, prefixed with `sudo env` when not root.
fn apt_get(host: &Host, root: bool, args: &[&str]) -> StepResult {
    let mut cmd = if root {
        let mut c = host.command("apt-get");
        c.env("DEBIAN_FRONTEND", "noninteractive");
        c
    } else {
        let mut c = host.command("sudo");
        c.args(["env", "DEBIAN_FRONTEND=noninteractive", "apt-get"]);
        c
    };
    cmd.args(args).stdin(Stdio::null());
    steps::run_command(&mut cmd)
}

/// Whether this process runs as uid 0 (per `id -u`; assumes not root if that fails).
fn is_root(host: &Host) -> bool {
    host.command("id")
        .arg("-u")
        .output()
        .map(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Finds an executable file named `name` in a directory of this process's PATH.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    Host::current().find(name)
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

    /// A fresh directory under the system's temporary directory.
    fn scratch(name: &str) -> PathBuf {
        let dir = env::temp_dir().join(format!("xtask-tools-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn each_command_needs_its_tools_and_ci_needs_them_all() {
        use Tool::*;
        assert_eq!(needs(Task::Firmware), [CrossTargets, Qemu, ArmGcc]);
        assert_eq!(needs(Task::Python), [PythonVenv]);
        assert_eq!(needs(Task::BenchPeerInstall), [PythonVenv]);
        assert!(needs(Task::Bench).is_empty() && needs(Task::BenchPeer).is_empty());
        assert_eq!(needs(Task::Slurm), [Slurm]);
        // CI runs every other command's work except the Slurm study.
        for task in [Task::Firmware, Task::Python, Task::BenchPeerInstall] {
            for tool in needs(task) {
                assert!(
                    needs(Task::Ci).contains(tool),
                    "ci lacks {tool:?} of {task:?}"
                );
            }
        }
        for tool in [Rustfmt, Clippy, MsrvToolchain] {
            assert!(needs(Task::Ci).contains(&tool), "ci lacks {tool:?}");
        }
    }

    #[test]
    fn a_missing_tool_says_in_one_line_what_to_run() {
        let empty = scratch("empty");
        let host = Host::with_path(&empty);
        let expect = [
            (
                Tool::CrossTargets,
                "rustup target add thumbv6m-none-eabi thumbv7em-none-eabihf thumbv7m-none-eabi",
            ),
            (Tool::Rustfmt, "rustup component add rustfmt"),
            (Tool::Clippy, "rustup component add clippy"),
            (
                Tool::MsrvToolchain,
                "rustup toolchain install 1.88 --profile minimal",
            ),
            (Tool::Qemu, "install qemu-system-arm"),
            (
                Tool::ArmGcc,
                "install gcc-arm-none-eabi libnewlib-arm-none-eabi",
            ),
            (Tool::PythonVenv, "install python3 python3-venv"),
            (Tool::Slurm, "install slurm-wlm munge"),
        ];
        for (tool, run) in expect {
            let err = ensure(tool, &host).unwrap_err();
            assert!(err.contains(run), "{tool:?}: {err}");
            assert!(!err.contains('\n'), "{tool:?}: not one line: {err}");
        }
        let _ = std::fs::remove_dir_all(&empty);
    }

    #[cfg(unix)]
    #[test]
    fn a_missing_target_is_added_or_named() {
        use std::os::unix::fs::PermissionsExt;
        // A rustup that has two of the three targets and cannot add any (offline).
        let dir = scratch("rustup");
        let fake = dir.join("rustup");
        std::fs::write(
            &fake,
            "#!/bin/sh\ncase \"$1 $2\" in\n\"target list\") printf 'thumbv6m-none-eabi\\nthumbv7em-none-eabihf\\n' ;;\n*) exit 1 ;;\nesac\n",
        )
        .unwrap();
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
        let err = ensure(Tool::CrossTargets, &Host::with_path(&dir)).unwrap_err();
        assert!(
            err.contains("rustup target add thumbv7m-none-eabi`"),
            "{err}"
        );
        assert!(!err.contains('\n'), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn path_lookup() {
        assert!(find_on_path("sh").is_some());
        assert!(find_on_path("definitely-not-a-real-tool-xyz").is_none());
    }
}
