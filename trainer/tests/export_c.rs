//! `wdrq export --format c`: the model file as a C array that a C compiler accepts, holding
//! exactly the bytes of the `.wdrq` export.

mod common;

use std::process::Command;

use common::{run, temp_dir, wdrq};

const F32: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/dqn-f32.wdrq");
const I8: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/dqn-i8.wdrq");

/// The bytes of the array in a generated `.c` file.
fn array_bytes(source: &str) -> Vec<u8> {
    source
        .split(['{', '}'])
        .nth(1)
        .unwrap()
        .split(',')
        .filter_map(|t| u8::from_str_radix(t.trim().trim_start_matches("0x"), 16).ok())
        .collect()
}

#[test]
fn an_integer_file_is_written_as_it_is() {
    let dir = temp_dir("export-c-as-is");
    let out = dir.join("policy_i8.c");
    let (ok, stdout, stderr) = run(wdrq()
        .args([
            "export",
            "--format",
            "c",
            "--c-symbol",
            "policy_i8",
            "--model",
            I8,
            "--out",
        ])
        .arg(&out));
    assert!(ok, "{stderr}");
    assert!(stdout.contains("policy_i8.h"), "{stdout}");
    let source = std::fs::read_to_string(&out).unwrap();
    assert_eq!(array_bytes(&source), std::fs::read(I8).unwrap());
    let header = std::fs::read_to_string(dir.join("policy_i8.h")).unwrap();
    assert!(
        header.contains("extern const uint8_t policy_i8[POLICY_I8_LEN];"),
        "{header}"
    );

    // A C compiler takes both, warnings as errors, and places the array in read-only data.
    if Command::new("cc").arg("--version").output().is_err() {
        eprintln!("skipping the compile check: no C compiler");
        return;
    }
    let obj = dir.join("policy_i8.o");
    let status = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c"])
        .arg(&out)
        .arg("-o")
        .arg(&obj)
        .status()
        .unwrap();
    assert!(status.success());
    let nm = Command::new("nm").arg(&obj).output().unwrap();
    let symbols = String::from_utf8_lossy(&nm.stdout);
    assert!(
        symbols.lines().any(|l| l.ends_with(" R policy_i8")),
        "policy_i8 is not read-only data: {symbols}"
    );
}

#[test]
fn quantizing_to_c_gives_the_bytes_of_the_wdrq_export() {
    let dir = temp_dir("export-c-quantized");
    let wdrq_out = dir.join("m.wdrq");
    let c_out = dir.join("m.c");
    let common_args = [
        "export",
        "--quant",
        "i8a16o16",
        "--calibration-states",
        "256",
        "--model",
        F32,
    ];
    let (ok, _, stderr) = run(wdrq().args(common_args).arg("--out").arg(&wdrq_out));
    assert!(ok, "{stderr}");
    let (ok, _, stderr) = run(wdrq()
        .args(common_args)
        .args(["--format", "c", "--out"])
        .arg(&c_out));
    assert!(ok, "{stderr}");
    let source = std::fs::read_to_string(&c_out).unwrap();
    assert_eq!(array_bytes(&source), std::fs::read(&wdrq_out).unwrap());
    assert!(source.contains("format i8a16o16,"));
}

#[test]
fn bad_symbols_and_names_are_refused_naming_the_flag() {
    let dir = temp_dir("export-c-refused");
    let (ok, _, stderr) = run(wdrq()
        .args([
            "export",
            "--format",
            "c",
            "--c-symbol",
            "9lives",
            "--model",
            I8,
            "--out",
        ])
        .arg(dir.join("m.c")));
    assert!(!ok);
    assert!(
        stderr.contains("--c-symbol") && stderr.contains("9lives"),
        "{stderr}"
    );
    // Identifiers C or C++ cannot declare (gcc rejects `const uint8_t int[...]`), refused
    // before anything is written, a float model's quantization included.
    for (taken, why) in [
        ("int", "keyword"),
        ("class", "keyword"),
        ("_model", "reserved"),
        ("a__b", "reserved"),
        ("size_t", "reserved"),
    ] {
        for (model, quant) in [(I8, None), (F32, Some("i8"))] {
            let mut cmd = wdrq();
            cmd.args([
                "export",
                "--format",
                "c",
                "--c-symbol",
                taken,
                "--model",
                model,
            ]);
            if let Some(q) = quant {
                cmd.args(["--quant", q]);
            }
            let (ok, _, stderr) = run(cmd.arg("--out").arg(dir.join("k.c")));
            assert!(!ok, "{taken}");
            assert!(
                stderr.contains("--c-symbol") && stderr.contains(taken) && stderr.contains(why),
                "{taken}: {stderr}"
            );
            assert!(!dir.join("k.c").exists() && !dir.join("k.h").exists());
        }
    }
    // A header name a directory stands in is refused before the source is written.
    std::fs::create_dir_all(dir.join("d.h")).unwrap();
    let (ok, _, stderr) = run(wdrq()
        .args(["export", "--format", "c", "--model", I8, "--out"])
        .arg(dir.join("d.c")));
    assert!(!ok);
    assert!(
        stderr.contains("d.h") && stderr.contains("is a directory"),
        "{stderr}"
    );
    assert!(!dir.join("d.c").exists());
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "temporaries left: {left:?}");
    let (ok, _, stderr) = run(wdrq()
        .args(["export", "--format", "c", "--model", I8, "--out"])
        .arg(dir.join("m.h")));
    assert!(!ok);
    assert!(stderr.contains("m.h"), "{stderr}");
    assert!(!dir.join("m.h").exists(), "nothing is written on error");
}
