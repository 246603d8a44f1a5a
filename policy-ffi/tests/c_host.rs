//! The C interface from C: `tests/c/host_test.c`, compiled with the system `cc` against the
//! committed `include/wdrq.h` and the static library the README's command builds, answers
//! 10,000 states per fixture bit-identically to policy-core, and every status code is provoked
//! from C. The header's claims are tested from C too: one model run from several threads at
//! once, non-finite states, the format names' length and lifetime, `wdrq_classify_state`
//! against `WDRQ_AUTO_TERMINAL`, the README's snippet and the `char` buffer cast.
//!
//! The test skips with a message when no C compiler is installed.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use policy_core::fixed::to_q16;
use policy_core::model::{f32_bytes, ModelView, OwnedModel, ENVELOPE_HEAD};
use policy_core::network::INPUTS;
use policy_core::query::{Policy, AUTO_TERMINAL, TERMINAL};
use policy_core::scene::{Point, Region};
use policy_ffi::status::{self, *};
use policy_ffi::{
    WDRQ_NULL_ACTION, WDRQ_REGION_COLLISION, WDRQ_REGION_FREE, WDRQ_REGION_GOAL,
    WDRQ_REPLY_COLLISION, WDRQ_REPLY_GOAL, WDRQ_REPLY_TERMINAL,
};

const STATES: usize = 10_000;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn fixture(name: &str) -> PathBuf {
    repo().join("fixtures").join(name)
}

/// The archive the README's "From C" section tells a host user to build, in its own cargo
/// invocation: built beside this test, it would get policy-core's `std` feature from this
/// crate's dev-dependencies (feature unification), which no user's build has. Its own target
/// directory keeps it off the lock of the build running this test (cargo would wait forever)
/// and persists, so reruns are incremental.
fn static_lib() -> PathBuf {
    const USER_BUILD: [&str; 4] = ["build", "--release", "-p", "policy-ffi"];
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let from_c = readme
        .split("\n## From C")
        .nth(1)
        .expect("a `## From C` section");
    let from_c = from_c.split("\n## ").next().unwrap_or_default();
    let command = format!("cargo {}", USER_BUILD.join(" "));
    assert!(
        from_c
            .lines()
            .any(|line| line.split('#').next().unwrap_or_default().trim() == command),
        "README's `## From C` no longer says `{command}`: build the archive as it says"
    );
    let target_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c-host-archive");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .args(USER_BUILD)
        .arg("--target-dir")
        .arg(&target_dir)
        .current_dir(repo())
        .output()
        .expect("running cargo");
    assert!(
        out.status.success(),
        "`{command}` failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    target_dir.join("release").join("libpolicy_ffi.a")
}

/// The compiled C test (built once for all tests), or `None` when there is no C compiler.
fn compile() -> Option<PathBuf> {
    static EXE: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    EXE.get_or_init(compile_once).clone()
}

/// The compiler `$var` names (or `default`), if it runs; says why a test skips otherwise.
fn compiler(var: &str, default: &str) -> Option<String> {
    let cc = std::env::var(var).unwrap_or_else(|_| default.into());
    if Command::new(&cc).arg("--version").output().is_err() {
        eprintln!("skipping: no compiler `{cc}` (${var}) on this machine");
        return None;
    }
    Some(cc)
}

fn compile_once() -> Option<PathBuf> {
    let cc = compiler("CC", "cc")?;
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("wdrq-host-test");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/c/host_test.c");
    let status = Command::new(&cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O1",
            "-I",
        ])
        .arg(repo().join("include"))
        .arg(&src)
        .arg(static_lib())
        .args(["-lpthread", "-ldl", "-lm", "-lrt", "-o"])
        .arg(&out)
        .status()
        .expect("running the C compiler");
    assert!(status.success(), "compiling {}", src.display());
    Some(out)
}

fn run(exe: &Path, args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(exe)
        .args(args)
        .output()
        .expect("running host_test");
    assert!(
        out.status.success(),
        "host_test {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

fn ints(v: &[i32]) -> String {
    v.iter().map(i32::to_string).collect::<Vec<_>>().join(",")
}

/// States inside the accepted range, on its edges, outside it and non-finite, with flags.
fn states(policy: &Policy<'_>) -> Vec<([f32; INPUTS], [i32; INPUTS], u32)> {
    let (lo, hi) = policy.state_range();
    let mut x = 0x1234_5678_u32;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x
    };
    (0..STATES)
        .map(|k| {
            let mut s = [0.0f32; INPUTS];
            for i in 0..INPUTS {
                let u = next() as f32 / u32::MAX as f32;
                s[i] = lo[i] + (hi[i] - lo[i]) * u;
            }
            match k % 50 {
                0 => s[k % INPUTS] = f32::NAN,
                1 => s[k % INPUTS] = hi[k % INPUTS] * 1.5,
                2 => s[k % INPUTS] = lo[k % INPUTS],
                3 => s = [0.0; INPUTS],
                _ => {}
            }
            // Q16.16 states over the full integer range now and then (clamped inputs).
            let q16 = if k % 7 == 0 {
                [(); INPUTS].map(|()| next() as i32)
            } else {
                s.map(to_q16)
            };
            let flags = match k % 5 {
                0 => TERMINAL,
                1 => AUTO_TERMINAL,
                2 => TERMINAL | AUTO_TERMINAL,
                _ => 0,
            };
            (s, q16, flags)
        })
        .collect()
}

/// The line `host_test run` prints for one state, from policy-core directly.
fn expected_line(
    policy: &Policy<'_>,
    s: &[f32; INPUTS],
    q16: &[i32; INPUTS],
    flags: u32,
) -> String {
    let mut line = String::new();
    match policy.answer(s, flags) {
        Ok(reply) => {
            let q: Vec<String> = reply
                .answer
                .q
                .iter()
                .map(|v| format!("{:08x}", v.to_bits()))
                .collect();
            write!(
                line,
                "run 0 a={} c={} f={} i={} q={} qi={}",
                reply.answer.action,
                reply.answer.clamps,
                reply.flags,
                u32::from(reply.integers.is_some()),
                q.join(","),
                ints(&reply.integers.unwrap_or([0; 9]))
            )
            .unwrap();
        }
        Err(refusal) => write!(line, "run {}", refusal.code()).unwrap(),
    }
    let terminal = flags & TERMINAL != 0;
    match policy.network().integer_answer(q16, terminal) {
        Some(int) => write!(
            line,
            " | q16 0 a={} c={} f={} qi={}",
            int.action,
            int.clamps,
            u32::from(terminal),
            ints(&int.q)
        )
        .unwrap(),
        None => write!(line, " | q16 {WDRQ_NOT_INTEGER}").unwrap(),
    }
    match policy.scene() {
        Some(scene) => {
            let region = match scene.classify(&Point::new(s[0], s[1])) {
                Region::Free => 0,
                Region::Goal => 1,
                Region::Collision => 2,
            };
            write!(line, " | region 0 {region}").unwrap();
        }
        None => write!(line, " | region {WDRQ_UNSUPPORTED} 99").unwrap(),
    }
    match policy.classify_state(s) {
        Ok(region) => write!(line, " | state-region 0 {}", region_code(region)).unwrap(),
        Err(refusal) => write!(line, " | state-region {} 99", refusal.code()).unwrap(),
    }
    line
}

/// Every model file in `fixtures/`, by name.
fn model_fixtures() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(repo().join("fixtures"))
        .expect("reading fixtures/")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".wdrq"))
        .collect();
    names.sort();
    assert!(names.iter().any(|n| n.contains("f32")), "{names:?}");
    names
}

fn region_code(region: Region) -> u32 {
    match region {
        Region::Free => WDRQ_REGION_FREE,
        Region::Goal => WDRQ_REGION_GOAL,
        Region::Collision => WDRQ_REGION_COLLISION,
    }
}

/// One fixture of every weight format, in `WDRQ_FORMAT_*` order.
const EVERY_FORMAT: [&str; 6] = [
    "dqn-f32.wdrq",
    "dqn-i16.wdrq",
    "dqn-i8.wdrq",
    "dqn-i8a16.wdrq",
    "placeholder-i8o16.wdrq",
    "dqn-i8a16o16.wdrq",
];

/// Writes `states` in the input format of `host_test run` and `threads`.
fn write_states(path: &Path, states: &[([f32; INPUTS], [i32; INPUTS], u32)]) {
    let mut input = String::new();
    for (s, q16, flags) in states {
        for v in s {
            write!(input, "{:08x} ", v.to_bits()).unwrap();
        }
        for v in q16 {
            write!(input, "{v} ").unwrap();
        }
        writeln!(input, "{flags}").unwrap();
    }
    std::fs::write(path, input).unwrap();
}

#[test]
fn c_answers_every_fixture_like_policy_core() {
    let Some(exe) = compile() else { return };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for name in &model_fixtures() {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let policy = Policy::from_bytes(&bytes).unwrap();
        let states = states(&policy);
        let mut expected = vec![format!(
            "info id={:08x} format={} name={} bits={} classify={}",
            policy.model_id(),
            policy_core::model::Quantization::ALL
                .iter()
                .position(|q| *q == policy.view().header().quant)
                .unwrap(),
            policy.view().header().quant.name(),
            match policy.view().header().quant {
                policy_core::model::Quantization::F32 => 32,
                policy_core::model::Quantization::Int16 => 16,
                policy_core::model::Quantization::Int8 { activation_bits }
                | policy_core::model::Quantization::Int8WideOutput { activation_bits } => {
                    u32::from(activation_bits)
                }
                _ => 0,
            },
            u32::from(policy.scene().is_some())
        )];
        let (lo, hi) = policy.state_range();
        let mut range = String::from("range");
        for (l, h) in lo.iter().zip(&hi) {
            write!(range, " {:08x}:{:08x}", l.to_bits(), h.to_bits()).unwrap();
        }
        expected.push(range);
        for (s, q16, flags) in &states {
            expected.push(expected_line(&policy, s, q16, *flags));
        }
        let states_file = dir.join(format!("{name}.states"));
        write_states(&states_file, &states);
        let got = run(
            &exe,
            &[
                "run".as_ref(),
                fixture(name).as_os_str(),
                states_file.as_os_str(),
            ],
        );
        let got: Vec<&str> = got.lines().collect();
        assert_eq!(got.len(), expected.len(), "{name}: line count");
        for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(g, e, "{name}: line {k}");
        }
        let answered = got.iter().filter(|l| l.starts_with("run 0 ")).count();
        assert!(
            answered > STATES / 2,
            "{name}: only {answered} states answered"
        );
        // The header's promise of wdrq_classify_state: with WDRQ_AUTO_TERMINAL, wdrq_run
        // refuses what it refuses, or acts on the region it gives.
        let mut classified = [0usize; 3];
        for (line, (_, _, flags)) in got[2..].iter().zip(&states) {
            if flags & AUTO_TERMINAL == 0 {
                continue;
            }
            let field = |key: &str| line.split(key).nth(1).unwrap().split([' ', '|']).next();
            let run_code: i32 = line[4..].split(' ').next().unwrap().parse().unwrap();
            let mut region = line.split(" | state-region ").nth(1).unwrap().split(' ');
            let (code, region): (i32, u32) = (
                region.next().unwrap().parse().unwrap(),
                region.next().unwrap().parse().unwrap(),
            );
            match run_code {
                WDRQ_OK => {
                    let reply: u32 = field(" f=").unwrap().parse().unwrap();
                    let named = match region {
                        WDRQ_REGION_GOAL => WDRQ_REPLY_GOAL,
                        WDRQ_REGION_COLLISION => WDRQ_REPLY_COLLISION,
                        _ => 0,
                    };
                    assert_eq!(code, WDRQ_OK, "{name}: {line}");
                    assert_eq!(reply & !WDRQ_REPLY_TERMINAL, named, "{name}: {line}");
                    classified[region as usize] += 1;
                }
                WDRQ_NON_FINITE_OUTPUT => assert_eq!(code, WDRQ_OK, "{name}: {line}"),
                refusal => assert_eq!(code, refusal, "{name}: {line}"),
            }
        }
        if policy.can_classify() {
            assert!(
                classified.iter().all(|&n| n > 0),
                "{name}: free, goal, collision answered {classified:?} times"
            );
        }
    }
}

/// The header's thread-safety claim: one initialised model, run from several threads at
/// once (`wdrq_run`, `wdrq_q_values`, `wdrq_run_q16`, `wdrq_classify_state` on every state),
/// gives each thread the answers one thread gets, for every weight format.
#[test]
fn one_model_answers_several_threads_at_once_like_one() {
    let Some(exe) = compile() else { return };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for name in EVERY_FORMAT {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let policy = Policy::from_bytes(&bytes).unwrap();
        let states_file = dir.join(format!("{name}.thread-states"));
        write_states(&states_file, &states(&policy)[..2_000]);
        let out = run(
            &exe,
            &[
                "threads".as_ref(),
                fixture(name).as_os_str(),
                states_file.as_os_str(),
                "4".as_ref(),
            ],
        );
        assert_eq!(
            out.trim(),
            "threads 4 states 2000 mismatches 0",
            "{name}: {out}"
        );
    }
}

/// The header's non-finite claims: `wdrq_run` and `wdrq_classify_state` refuse every NaN or
/// infinite state with `WDRQ_NON_FINITE_STATE` and leave the result unwritten;
/// `wdrq_q_values` answers it with `WDRQ_OK`, an integer model as `wdrq_run_q16` on the
/// header's Q16.16 conversion (NaN read as 0, infinities saturated), a float model with
/// whatever policy-core gives (unspecified, but the same bits).
#[test]
fn non_finite_states_are_refused_by_run_and_answered_by_q_values_as_documented() {
    let Some(exe) = compile() else { return };
    let base = [9.0f32, 9.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
    let mut states = Vec::new();
    for at in 0..=INPUTS {
        for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            states.push(std::array::from_fn::<f32, INPUTS, _>(|i| {
                if at == INPUTS || i == at {
                    v
                } else {
                    base[i]
                }
            }));
        }
    }
    for name in EVERY_FORMAT {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let policy = Policy::from_bytes(&bytes).unwrap();
        let out = run(&exe, &["nonfinite".as_ref(), fixture(name).as_os_str()]);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), states.len(), "{name}: {out}");
        let mut finite = 0;
        for (k, (line, s)) in lines.iter().zip(&states).enumerate() {
            let refused = format!(
                "nonfinite {k} run {WDRQ_NON_FINITE_STATE} untouched 1 state-region \
                 {WDRQ_NON_FINITE_STATE} 99 q_values 0 "
            );
            assert!(line.starts_with(&refused), "{name}: {line}");
            let (answer, integers) = policy.network().answer_with_integers(s, false);
            let q: Vec<String> = answer
                .q
                .iter()
                .map(|v| format!("{:08x}", v.to_bits()))
                .collect();
            let want = format!(
                "a={} c={} f=0 i={} q={}",
                answer.action,
                answer.clamps,
                u32::from(integers.is_some()),
                q.join(",")
            );
            assert!(line.contains(&want), "{name}: {line} (want {want})");
            if integers.is_some() {
                assert!(line.ends_with(" q16 same"), "{name}: {line}");
            }
            if line.contains(" finite 1 ") {
                finite += 1;
            }
        }
        eprintln!(
            "{name}: wdrq_q_values gave finite Q-values for {finite} of {} non-finite states",
            states.len()
        );
    }
}

/// `WdrqInfo.format_name` is one of the six names, at most `WDRQ_FORMAT_NAME_MAX` chars
/// (the longest has exactly that many), and static: it outlives the storage and the bytes.
#[test]
fn format_names_are_short_and_static() {
    let Some(exe) = compile() else { return };
    let mut args: Vec<std::ffi::OsString> = vec!["names".into()];
    args.extend(EVERY_FORMAT.map(|name| fixture(name).into_os_string()));
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = run(&exe, &args);
    let names: Vec<String> = policy_core::model::Quantization::ALL
        .iter()
        .map(|q| q.name().to_string())
        .collect();
    let longest = names.iter().map(String::len).max().unwrap();
    assert_eq!(longest, policy_ffi::WDRQ_FORMAT_NAME_MAX);
    let want: Vec<String> = names
        .iter()
        .map(|n| format!("name {n} len {} max {longest} kept", n.len()))
        .collect();
    assert_eq!(out.lines().collect::<Vec<_>>(), want, "{out}");
}

/// A valid model file with its payload replaced (and the CRC fixed up).
fn with_payload(bytes: &[u8], payload: &[u8]) -> Vec<u8> {
    let mut out = bytes[..6].to_vec();
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&policy_core::model::crc32(payload).to_le_bytes());
    out
}

/// A valid 8-16-16-9 float model: a file of another shape than the paper network's.
fn narrow_network(f32: &[u8]) -> Vec<u8> {
    let mut header = ModelView::from_bytes(f32).unwrap().header().clone();
    header.arch.hidden1 = 16;
    header.arch.hidden2 = 16;
    let w = |n: usize| vec![0.01f32; n];
    let (w0, w1, w2) = (w(8 * 16), w(16 * 16), w(16 * 9));
    let (b0, b1, b2) = (w(16), w(16), w(9));
    OwnedModel::from_f32(header, [(&w0, &b0), (&w1, &b1), (&w2, &b2)])
        .encode()
        .unwrap()
}

/// Damaged and invalid model files, each with the code it must be refused with.
fn bad_models() -> Vec<(&'static str, Vec<u8>, WdrqStatus)> {
    let f32 = std::fs::read(fixture("dqn-f32.wdrq")).unwrap();
    let i8 = std::fs::read(fixture("dqn-i8.wdrq")).unwrap();
    // policy-core's writer refuses invalid models, so the edited body is encoded here with
    // postcard and wrapped in a valid envelope: each edit reaches the reader.
    let edit = |bytes: &[u8], change: &dyn Fn(&mut OwnedModel)| {
        let mut m = OwnedModel::from_view(&ModelView::from_bytes(bytes).unwrap());
        change(&mut m);
        with_payload(bytes, &postcard::to_allocvec(&m.body()).unwrap())
    };
    let mut flipped = f32.clone();
    flipped[100] ^= 1;
    let mut magic = f32.clone();
    magic[0] = b'X';
    let mut version = f32.clone();
    version[4] = 99;
    let mut obsolete = i8.clone();
    obsolete[4] = 1;
    let mut trailing = f32.clone();
    trailing.push(0);
    let payload_len = f32.len() - 14;
    let mut long_payload = f32[ENVELOPE_HEAD..f32.len() - 4].to_vec();
    long_payload.push(0);
    vec![
        (
            "truncated",
            f32[..f32.len() - 1].to_vec(),
            WDRQ_MODEL_TRUNCATED,
        ),
        ("magic", magic, WDRQ_MODEL_BAD_MAGIC),
        ("version", version, WDRQ_MODEL_UNSUPPORTED_VERSION),
        ("obsolete", obsolete, WDRQ_MODEL_OBSOLETE_LAYOUT),
        ("trailing", trailing, WDRQ_MODEL_TRAILING_BYTES),
        ("flipped", flipped, WDRQ_MODEL_CHECKSUM_MISMATCH),
        (
            "malformed",
            with_payload(&f32, &vec![0xff; payload_len]),
            WDRQ_MODEL_MALFORMED,
        ),
        (
            "trailing-payload",
            with_payload(&f32, &long_payload),
            WDRQ_MODEL_MALFORMED,
        ),
        ("shape", narrow_network(&f32), WDRQ_MODEL_SHAPE_MISMATCH),
        (
            "normalisation",
            edit(&f32, &|m| m.header.norm_scale[0] = 0.0),
            WDRQ_MODEL_BAD_NORMALISATION,
        ),
        (
            "scene",
            edit(&f32, &|m| m.header.scene.goal.radius = -1.0),
            WDRQ_MODEL_BAD_SCENE,
        ),
        (
            "reward",
            edit(&f32, &|m| m.header.reward.r_goal = f32::NAN),
            WDRQ_MODEL_BAD_REWARD,
        ),
        (
            "dynamics",
            edit(&f32, &|m| m.header.dynamics.a[(0, 0)] = f32::INFINITY),
            WDRQ_MODEL_BAD_DYNAMICS,
        ),
        (
            "training",
            edit(&f32, &|m| m.header.training.gamma = 2.0),
            WDRQ_MODEL_BAD_TRAINING,
        ),
        (
            "norm-reach",
            edit(&f32, &|m| m.header.norm_scale[3] = 3e38),
            WDRQ_MODEL_BAD_NORMALISATION,
        ),
        (
            "scales",
            edit(&f32, &|m| m.header.scales.output = f32::NAN),
            WDRQ_MODEL_INVALID,
        ),
        (
            "weight",
            edit(&f32, &|m| {
                let n = m.layers[1][0].len() / 4;
                m.layers[1][0] = f32_bytes(&vec![f32::NAN; n]);
            }),
            WDRQ_MODEL_WEIGHT_OUT_OF_RANGE,
        ),
        (
            "integer-layer",
            edit(&i8, &|m| {
                // The first layer's requant shift (the blob's last byte): 0 is outside 1..=62.
                let rec = &mut m.layers[0][2];
                let last = rec.len() - 1;
                rec[last] = 0;
            }),
            WDRQ_MODEL_BAD_INTEGER_LAYER,
        ),
    ]
}

#[test]
fn every_status_code_is_provoked_from_c() {
    let Some(exe) = compile() else { return };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bad-models");
    std::fs::create_dir_all(&dir).unwrap();
    let mut provoked = BTreeSet::new();

    let out = run(
        &exe,
        &[
            "misuse".as_ref(),
            fixture("dqn-f32.wdrq").as_os_str(),
            fixture("dqn-i8.wdrq").as_os_str(),
        ],
    );
    assert!(!out.contains("MISMATCH"), "{out}");
    for line in out.lines() {
        if let Some(rest) = line.strip_prefix("code ") {
            provoked.insert(rest.split(' ').next().unwrap().parse::<i32>().unwrap());
        }
    }
    assert!(
        out.contains("detail truncated to \"model f\" (7 bytes)"),
        "{out}"
    );
    assert!(out.contains("format_f32 needs 10, wrote \"-0.\""), "{out}");
    assert!(out.contains("unknown status: unknown status"), "{out}");
    // The robot on an obstacle the state moved: run and classify_state say collision, the
    // training-scene classify says free (as the header documents).
    let terminal_collision = WDRQ_REPLY_TERMINAL | WDRQ_REPLY_COLLISION;
    assert!(
        out.contains(&format!(
            "on the state's obstacle: run flags {terminal_collision} action {WDRQ_NULL_ACTION}\n\
             code 0 classify_state on the state's obstacle: ok\n\
             on the state's obstacle: classify_state {WDRQ_REGION_COLLISION}\n\
             code 0 classify on the state's obstacle: ok\n\
             on the state's obstacle: classify {WDRQ_REGION_FREE}\n"
        )),
        "{out}"
    );

    let bad = bad_models();
    let mut args: Vec<std::ffi::OsString> = vec!["load".into()];
    for (name, bytes, _) in &bad {
        let path = dir.join(format!("{name}.wdrq"));
        std::fs::write(&path, bytes).unwrap();
        args.push(path.into());
    }
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = run(&exe, &args);
    for ((name, _, want), line) in bad.iter().zip(out.lines()) {
        let code: i32 = line.split(' ').nth(2).unwrap().parse().unwrap();
        assert_eq!(code, *want, "{name}: {line}");
        assert!(
            line.contains(status::message(code).to_str().unwrap()),
            "{line}"
        );
        provoked.insert(code);
    }

    // NON_FINITE_OUTPUT needs a model whose products overflow: the largest weights a file
    // may hold and a huge input scale. The full init refuses that normalisation (above), so
    // only the trusted init, which leaves the header's floats to the host, runs it.
    let f32 = std::fs::read(fixture("dqn-f32.wdrq")).unwrap();
    let mut m = OwnedModel::from_view(&ModelView::from_bytes(&f32).unwrap());
    for layer in m.layers.iter_mut() {
        let n = layer[0].len() / 4;
        layer[0] = f32_bytes(&vec![policy_core::model::MAX_F32_WEIGHT; n]);
    }
    for s in m.header.norm_scale.iter_mut() {
        *s = 1e30;
    }
    let huge = dir.join("huge.wdrq");
    std::fs::write(
        &huge,
        with_payload(&f32, &postcard::to_allocvec(&m.body()).unwrap()),
    )
    .unwrap();
    let out = run(&exe, &["trusted".as_ref(), huge.as_os_str()]);
    assert!(
        out.trim_end()
            .ends_with(&format!(" | run {WDRQ_NON_FINITE_OUTPUT}")),
        "{out}"
    );
    provoked.insert(WDRQ_NON_FINITE_OUTPUT);

    // A NaN weight is refused by the full init's range check (46); the trusted init leaves
    // that check to the host, and the float layer's own finiteness check refuses it (47).
    let weight = bad.iter().find(|(name, ..)| *name == "weight").unwrap();
    let path = dir.join("weight-trusted.wdrq");
    std::fs::write(&path, &weight.1).unwrap();
    let out = run(&exe, &["trusted".as_ref(), path.as_os_str()]);
    assert!(
        out.starts_with(&format!(
            "load {} {WDRQ_MODEL_BAD_FLOAT_LAYER} ",
            path.display()
        )),
        "{out}"
    );
    provoked.insert(WDRQ_MODEL_BAD_FLOAT_LAYER);

    // Codes no file can produce in this version: a format mismatch (every file is read in its
    // own format). The catch-all (49) answers model errors without a code of their own (the
    // quantization scales above). A format
    // left out of the build needs a one-format library: policy-core's network tests and the
    // C firmware images (built with one format each) cover it, not this all-formats host one.
    let unreachable = [WDRQ_MODEL_WRONG_FORMAT, WDRQ_MODEL_FORMAT_NOT_BUILT];
    let missing: Vec<i32> = status::ALL
        .iter()
        .copied()
        .filter(|c| !provoked.contains(c) && !unreachable.contains(c))
        .collect();
    assert!(
        missing.is_empty(),
        "codes never provoked from C: {missing:?}"
    );
}

#[test]
fn trusted_init_checks_envelope_and_structure_and_answers_like_policy_core() {
    let Some(exe) = compile() else { return };
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("trusted-models");
    std::fs::create_dir_all(&dir).unwrap();
    let mut files = bad_models();
    files.push((
        "good",
        std::fs::read(fixture("dqn-f32.wdrq")).unwrap(),
        WDRQ_OK,
    ));
    let mut args: Vec<std::ffi::OsString> = vec!["trusted".into()];
    for (name, bytes, _) in &files {
        let path = dir.join(format!("{name}.wdrq"));
        std::fs::write(&path, bytes).unwrap();
        args.push(path.into());
    }
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = run(&exe, &args);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), files.len(), "{out}");
    let s = [9.0f32, 9.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
    let mut accepted = Vec::new();
    for ((name, bytes, full_code), line) in files.iter().zip(&lines) {
        let code: i32 = line.split(' ').nth(2).unwrap().parse().unwrap();
        // The trusted init is policy-core's from_trusted_bytes: what it refuses, the C call
        // refuses with the full init's code; what it accepts is answered like policy-core.
        match ModelView::from_trusted_bytes(bytes).and_then(Policy::from_view) {
            Err(e) => {
                assert_eq!(code, status::of_model_error(&e), "{name}: {line}");
                assert_ne!(*full_code, WDRQ_OK, "{name}: {line}");
            }
            Ok(policy) => {
                assert_eq!(code, WDRQ_OK, "{name}: {line}");
                accepted.push(*name);
                let want = match policy.answer(&s, 0) {
                    Ok(reply) => format!(
                        " | run 0 a={} q={}",
                        reply.answer.action,
                        reply
                            .answer
                            .q
                            .iter()
                            .map(|v| format!("{:08x}", v.to_bits()))
                            .collect::<Vec<_>>()
                            .join(",")
                    ),
                    Err(refusal) => format!(" | run {}", refusal.code()),
                };
                assert!(line.ends_with(&want), "{name}: {line} (want ...{want})");
            }
        }
    }
    // The header's float fields are what the trusted init leaves to the host.
    assert_eq!(
        accepted,
        [
            "scene",
            "reward",
            "dynamics",
            "training",
            "norm-reach",
            "scales",
            "good"
        ],
        "{out}"
    );
}

#[test]
fn the_header_compiles_as_cpp() {
    let Some(cxx) = compiler("CXX", "c++") else {
        return;
    };
    let src = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("wdrq_header_check.cpp");
    std::fs::write(
        &src,
        "#include \"wdrq.h\"\n\
         static_assert(sizeof(WdrqModel) == 8 * WDRQ_MODEL_WORDS, \"storage size\");\n\
         int main() { static WdrqModel m; WdrqResult r; float s[WDRQ_INPUTS] = {0};\n\
         return wdrq_run(&m, s, 0, &r) == WDRQ_NOT_INITIALISED ? 0 : 1; }\n",
    )
    .unwrap();
    let status = Command::new(&cxx)
        .args([
            "-std=c++11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-fsyntax-only",
            "-I",
        ])
        .arg(repo().join("include"))
        .arg(&src)
        .status()
        .expect("running the C++ compiler");
    assert!(status.success(), "include/wdrq.h does not compile as C++11");
}

/// The header of `wdrq export --format c` a C file includes, as `trainer::c_array` writes it
/// for the default symbol (declarations only).
fn write_model_h(dir: &Path) {
    std::fs::write(
        dir.join("model.h"),
        "#include <stddef.h>\n#include <stdint.h>\n#define WDRQ_MODEL_LEN 28025u\n\
         extern const uint8_t wdrq_model[WDRQ_MODEL_LEN];\nextern const size_t wdrq_model_len;\n",
    )
    .unwrap();
}

/// Compiles `source` (to an object, so warnings are errors) as a user would, with every
/// warning the README names; the compiler's stderr on failure.
fn compile_user_c(cc: &str, name: &str, source: &str) -> Result<(), String> {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::create_dir_all(&dir).unwrap();
    write_model_h(&dir);
    let src = dir.join(format!("{name}.c"));
    std::fs::write(&src, source).unwrap();
    let out = Command::new(cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Wpointer-sign",
            "-pedantic",
            "-Werror",
            "-c",
            "-o",
        ])
        .arg(dir.join(format!("{name}.o")))
        .arg("-I")
        .arg(repo().join("include"))
        .arg("-I")
        .arg(&dir)
        .arg(&src)
        .output()
        .unwrap();
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

#[test]
fn the_readme_c_example_compiles() {
    let Some(cc) = compiler("CC", "cc") else {
        return;
    };
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let section = readme
        .split("## From C")
        .nth(1)
        .expect("README has a `## From C` section");
    let block = section
        .split("```c\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .expect("a ```c block in `## From C`");
    // The block is a whole file: init once, then a step function.
    assert!(block.contains("policy_init(void)") && block.contains("policy_step("));
    if let Err(stderr) = compile_user_c(&cc, "readme-c", block) {
        panic!("the README's C example does not compile:\n{block}\n{stderr}");
    }
}

/// The header's note on the model pointer: a `char` array passes with the cast it names and
/// draws `-Wpointer-sign` without it.
#[test]
fn a_char_model_buffer_needs_the_cast_the_header_names() {
    let Some(cc) = compiler("CC", "cc") else {
        return;
    };
    let source = |arg: &str| {
        format!(
            "#include \"wdrq.h\"\n\
             extern const char model_text[];\nextern const size_t model_text_len;\n\
             int init(WdrqModel *m) {{\n\
             return wdrq_model_init(m, {arg}, model_text_len, NULL, 0) == WDRQ_OK;\n}}\n"
        )
    };
    compile_user_c(&cc, "char-cast", &source("(const uint8_t *)model_text"))
        .unwrap_or_else(|e| panic!("the cast the header names does not compile: {e}"));
    let err = compile_user_c(&cc, "char-plain", &source("model_text"))
        .expect_err("a char array without the cast compiled under -Werror");
    assert!(err.contains("pointer-sign"), "{err}");
}
