//! The `cargo xtask ci` pipeline: the ordered list of CI steps.

use std::env;

use crate::firmware;
use crate::steps::{self, cargo, Context, Step, StepResult};
use crate::tools;

/// no_std targets that `policy-core` must build for.
pub const NO_STD_TARGETS: [&str; 2] = ["thumbv6m-none-eabi", "thumbv7em-none-eabihf"];

/// Every CI step, in run order.
pub fn steps() -> Vec<Step> {
    vec![
        Step {
            name: "ensure-tools",
            about: "install missing rustup targets/components, qemu-system-arm and arm-none-eabi-gcc; report free disk",
            run: |ctx| tools::ensure_all(&ctx.root),
        },
        Step {
            name: "fmt",
            about: "cargo fmt -- --check: the workspace and firmware/",
            run: fmt,
        },
        Step {
            name: "clippy",
            about: "clippy -D warnings: workspace, all targets; policy-core no_std and alloc-only; policy-core and policy-ffi and firmware/ for both boards",
            run: clippy,
        },
        Step {
            name: "msrv",
            about: "cargo +1.88 check: policy-core (every feature set) and the trainer at the declared MSRV",
            run: msrv,
        },
        Step {
            name: "doc",
            about: "cargo doc --workspace --no-deps with rustdoc warnings denied",
            run: doc,
        },
        Step {
            name: "test",
            about: "cargo test: workspace all targets (every benchmark built and run once as a test), then doc tests (WDRQ_TEST_RELEASE=1 for --release)",
            run: test,
        },
        Step {
            name: "python",
            about: "pip install ./python into a fresh venv (with stable-baselines3), then its pytest suite",
            run: |ctx| crate::python::check(&ctx.root, crate::python::Options::CI),
        },
        Step {
            name: "deploy",
            about: "deploy/: sh -n on the Slurm and Kubernetes scripts, kubernetes-validate --strict on the rendered manifests",
            run: |ctx| crate::deploy::check(&ctx.root),
        },
        Step {
            name: "no-std",
            about: "build policy-core --no-default-features for thumbv6m/thumbv7em (release); clippy on policy-ffi with no weight format; the format test in a one-format build",
            run: no_std,
        },
        Step {
            name: "firmware",
            about: "build firmware/ and firmware-c/ and check their QEMU runs against the golden files",
            run: firmware_step,
        },
    ]
}

fn fmt(ctx: &Context) -> StepResult {
    cargo(&ctx.root, &["fmt", "--all", "--", "--check"])?;
    match firmware::crate_dir(&ctx.root) {
        Some(dir) => cargo(&dir, &["fmt", "--", "--check"]),
        None => Ok(()),
    }
}

/// The MSRV check. runtime-host is left out: iceoryx2 0.10 needs 1.89, which its own
/// `rust-version` says; everything else builds with the workspace's 1.88.
fn msrv(ctx: &Context) -> StepResult {
    let toolchain = format!("+{}", tools::MSRV);
    let target_dir = ctx.root.join("target/msrv");
    let target_dir = target_dir.to_string_lossy();
    for features in [
        &["--no-default-features"][..],
        &["--no-default-features", "--features", "alloc"],
        &[],
    ] {
        let args = [
            &[
                toolchain.as_str(),
                "check",
                "-p",
                "policy-core",
                "--target-dir",
                &target_dir,
            ],
            features,
        ]
        .concat();
        cargo(&ctx.root, &args)?;
    }
    cargo(
        &ctx.root,
        &[
            &toolchain,
            "check",
            "-p",
            "trainer",
            "-p",
            "policy-ffi",
            "--lib",
            "--bins",
            "--target-dir",
            &target_dir,
        ],
    )
}

fn doc(ctx: &Context) -> StepResult {
    let mut cmd = std::process::Command::new("cargo");
    cmd.args(["doc", "--workspace", "--no-deps"])
        .current_dir(&ctx.root)
        .env("RUSTDOCFLAGS", "-D warnings");
    crate::steps::run_command(&mut cmd)
}

fn clippy(ctx: &Context) -> StepResult {
    cargo(
        &ctx.root,
        &[
            "clippy",
            "--workspace",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ],
    )?;
    for features in [
        &["--no-default-features"][..],
        &["--no-default-features", "--features", "alloc"],
    ] {
        let args = [
            &["clippy", "-p", "policy-core"],
            features,
            &["--", "-D", "warnings"],
        ]
        .concat();
        cargo(&ctx.root, &args)?;
    }
    // policy-core's Cortex-M kernels and the C library exist only on the boards' targets.
    for target in ["thumbv7em-none-eabihf", "thumbv7m-none-eabi"] {
        cargo(
            &ctx.root,
            &[
                "clippy",
                "-p",
                "policy-core",
                "-p",
                "policy-ffi",
                "--target",
                target,
                "--",
                "-D",
                "warnings",
            ],
        )?;
    }
    // The firmware is its own workspace for the boards' targets; its tests need `std`, so its
    // binaries and library are linted (what it ships).
    if let Some(dir) = firmware::crate_dir(&ctx.root) {
        for target in firmware::run_targets(&firmware::load_runs(&dir)?) {
            cargo(
                &dir,
                &[
                    "clippy",
                    "--release",
                    "--target",
                    target,
                    "--bins",
                    "--lib",
                    "--",
                    "-D",
                    "warnings",
                ],
            )?;
        }
    }
    Ok(())
}

/// Whether `WDRQ_TEST_RELEASE` asks for `--release` tests (`1` or `true`).
fn test_release() -> bool {
    env::var("WDRQ_TEST_RELEASE")
        .map(|v| v == "1" || v.eq_ignore_ascii_case("true"))
        .unwrap_or(false)
}

fn test(ctx: &Context) -> StepResult {
    let release: &[&str] = if test_release() { &["--release"] } else { &[] };
    let all_targets = [&["test", "--workspace", "--all-targets"], release].concat();
    cargo(&ctx.root, &all_targets)?;
    let doc = [&["test", "--workspace", "--doc"], release].concat();
    cargo(&ctx.root, &doc)
}

fn no_std(ctx: &Context) -> StepResult {
    // Release only: policy-core has no debug-assertion code, so a dev build of the same
    // library compiles the same source (the clippy step checks it too).
    for target in NO_STD_TARGETS {
        cargo(
            &ctx.root,
            &[
                "build",
                "-p",
                "policy-core",
                "--no-default-features",
                "--target",
                target,
                "--release",
            ],
        )?;
    }
    // The C firmware images build policy-ffi with one weight format each, warnings denied
    // (the firmware step); the build with no format at all is linted here.
    cargo(
        &ctx.root,
        &[
            "clippy",
            "-q",
            "-p",
            "policy-ffi",
            "--no-default-features",
            "--target",
            "thumbv7em-none-eabihf",
            "--",
            "-D",
            "warnings",
        ],
    )?;
    cargo(
        &ctx.root,
        &[
            "test",
            "-p",
            "policy-core",
            "--no-default-features",
            "--features",
            "std,format-i8",
            "--test",
            "format_features",
        ],
    )
}

fn firmware_step(ctx: &Context) -> StepResult {
    match firmware::crate_dir(&ctx.root) {
        Some(dir) => firmware::check(&dir, steps::DebugCli::AfterTests),
        None => {
            println!("firmware: skipped (no firmware/ crate yet)");
            Ok(())
        }
    }
}
