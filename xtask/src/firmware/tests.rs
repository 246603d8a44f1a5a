//! Unit tests of the firmware check.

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
    let err = parse_snapshot("a b flash=1\n").unwrap_err();
    assert!(
        err.contains("line 1: expected `<bin> <target> flash="),
        "{err}"
    );
    let err = parse_snapshot("a b flash=x ram=1\n").unwrap_err();
    assert!(
        err.contains("expected `flash=<bytes>`, got `flash=x`"),
        "{err}"
    );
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
    assert_eq!(
        elf::Elf::parse(b"\x7fELF\x02\x01").err().as_deref(),
        Some("not a 32-bit little-endian ELF file")
    );
    assert_eq!(
        elf::Elf::parse(b"MZ").err().as_deref(),
        Some("not an ELF file")
    );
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
