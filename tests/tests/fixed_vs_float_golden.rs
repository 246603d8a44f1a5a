//! Golden states and the firmware's expected output: the host half of the MCU-vs-host check.
//!
//! `fixtures/golden/states.txt` lists the states the firmware runs, both as Q16.16 integers
//! (the integer paths' input) and as the exact `f32` values they were rounded from (the float
//! path's input). For every firmware binary, `fixtures/golden/<bin>.txt` is what that binary
//! must print on QEMU's stdout, computed here with policy-core's portable host inference:
//! `cargo xtask firmware` diffs the two, so the integer Q-values match bit for bit and the f32
//! ones within the ulp tolerance `firmware/qemu-runs.txt` declares (0: bit-exact).
//!
//! This test fails when a checked-in file no longer matches what the host computes (e.g. after
//! the fixtures were regenerated). Rewrite them all with
//! `WDRQ_BLESS=1 cargo test -p tests --test fixed_vs_float_golden`; blessing also redraws the
//! states from the scene generator. The models are the fixtures unless `WDRQ_MODEL_F32`,
//! `WDRQ_MODEL_I8`, `WDRQ_MODEL_I16` or `WDRQ_MODEL_I8A16O16` name others (the firmware build
//! reads the same variables). With `WDRQ_GOLDEN_OUT=DIR` the expected outputs for those models
//! are written to `DIR` instead of being compared (the checked-in states are kept): this is how
//! `cargo xtask firmware --model F` checks the images built around any model.

use std::env;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use policy_core::actions::policy_action;
use policy_core::fixed::{to_q16, FixedMlp, FixedScheme, Int16, Int8};
use policy_core::layout::envelope;
use policy_core::model::ModelView;
use policy_core::scene::Point;
use policy_core::state::assemble;
use trainer::env::{episode_rng, SceneGenerator, EVAL_LAMBDA};

/// Seed of the golden draw (episode `k` uses `episode_rng(SEED, k)`).
const SEED: u64 = 0x5744_5251_0006;
/// States drawn from the authors' scene generator; edge cases follow them.
const RANDOM_STATES: usize = 19;
/// The network shape the firmware is built for.
const ARCH: &str = "8-150-150-9";

struct Golden {
    name: String,
    q16: [i32; 8],
    f32: [f32; 8],
}

fn root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

fn golden_dir() -> PathBuf {
    root().join("fixtures/golden")
}

fn model_path(var: &str, default: &str) -> PathBuf {
    match env::var_os(var) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => root().join("fixtures").join(default),
    }
}

fn read_model(var: &str, default: &str) -> Vec<u8> {
    let path = model_path(var, default);
    fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn blessing() -> bool {
    env::var("WDRQ_BLESS").is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

fn state(name: String, f32: [f32; 8]) -> Golden {
    Golden {
        name,
        q16: f32.map(to_q16),
        f32,
    }
}

/// Draws the golden states: scenes and starts from the authors' generator, then edge cases
/// (map corners, the goal and obstacle centres, and a point far outside the map that saturates
/// the int8 input quantization).
fn draw_states() -> Vec<Golden> {
    let mut out = Vec::new();
    let mut first = None;
    for k in 0..RANDOM_STATES {
        let mut rng = episode_rng(SEED, k as u64);
        let (scene, start) = SceneGenerator::Authors
            .sample(&mut rng, EVAL_LAMBDA)
            .expect("authors generator");
        out.push(state(format!("s{k:02}"), assemble(&start, &scene)));
        first.get_or_insert(scene);
    }
    let scene = first.expect("at least one random state");
    let edges = [
        Point::new(-10.0, -10.0),
        Point::new(10.0, 10.0),
        scene.goal.center,
        scene.obstacles[0].center(),
        Point::new(-40.0, 40.0),
    ];
    for (i, p) in edges.iter().enumerate() {
        let name = format!("s{:02}", RANDOM_STATES + i);
        out.push(state(name, assemble(p, &scene)));
    }
    out
}

fn render_states(states: &[Golden]) -> String {
    let mut s = String::new();
    s.push_str(
        "# wdrq golden states for the firmware cross-checks, written by\n\
         # tests/tests/fixed_vs_float_golden.rs (WDRQ_BLESS=1 cargo test -p tests --test fixed_vs_float_golden).\n\
         # <name> q16 <8 x i32 = round(value * 65536)> f32 <8 x IEEE-754 bits, hex> # decimal values\n\
         # Layout: robot x y, goal x y, obstacle 1 x y, obstacle 2 x y (metres).\n",
    );
    for g in states {
        let q: Vec<String> = g.q16.iter().map(|v| v.to_string()).collect();
        let b: Vec<String> = g
            .f32
            .iter()
            .map(|v| format!("{:08x}", v.to_bits()))
            .collect();
        let d: Vec<String> = g.f32.iter().map(|v| v.to_string()).collect();
        writeln!(
            s,
            "{} q16 {} f32 {} # {}",
            g.name,
            q.join(" "),
            b.join(" "),
            d.join(" ")
        )
        .unwrap();
    }
    s
}

fn parse_states(text: &str) -> Vec<Golden> {
    let mut out = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        assert!(
            f.len() == 19 && f[1] == "q16" && f[10] == "f32",
            "states.txt line {}: expected `<name> q16 <8 ints> f32 <8 hex>`",
            n + 1
        );
        let q16: [i32; 8] = std::array::from_fn(|i| f[2 + i].parse().expect("q16 integer"));
        let f32: [f32; 8] = std::array::from_fn(|i| {
            f32::from_bits(u32::from_str_radix(f[11 + i], 16).expect("f32 bits"))
        });
        assert_eq!(
            q16,
            f32.map(to_q16),
            "states.txt line {}: q16 must be to_q16(f32)",
            n + 1
        );
        out.push(Golden {
            name: f[0].to_owned(),
            q16,
            f32,
        });
    }
    out
}

fn join<T: ToString>(values: &[T]) -> String {
    values
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// Exactly what `policy-f32` prints: every Q-value as `<bits>/<shortest decimal>`.
fn render_f32(bytes: &[u8], states: &[Golden]) -> String {
    let view = ModelView::from_bytes(bytes).expect("f32 model");
    let net = view
        .f32_mlp::<8, 150, 150, 9>()
        .expect("8-150-150-9 f32 model");
    let mut s = header("policy-f32", &view, states.len());
    for g in states {
        let q = net.q_values_portable(&g.f32);
        let qs: Vec<String> = q
            .iter()
            .map(|v| format!("{:08x}/{}", v.to_bits(), v))
            .collect();
        writeln!(
            s,
            "{} action={} q={}",
            g.name,
            policy_action(&q, false),
            qs.join(",")
        )
        .unwrap();
    }
    s.push_str("end\n");
    s
}

/// Exactly what `policy-i8` / `policy-i16` print: raw integer Q-values.
fn render_fixed<S: FixedScheme>(bin: &str, bytes: &[u8], states: &[Golden]) -> String {
    let view = ModelView::from_bytes(bytes).expect("integer model");
    let net = view
        .fixed_mlp::<S, 8, 150, 150, 9>()
        .expect("8-150-150-9 integer model");
    render_net(bin, &view, &net, states)
}

/// Exactly what `policy-i8o16` prints.
fn render_wide(bytes: &[u8], states: &[Golden]) -> String {
    let view = ModelView::from_bytes(bytes).expect("integer model");
    let net = view
        .wide_output_mlp::<8, 150, 150, 9>()
        .expect("8-150-150-9 int8 model with an int16 output layer");
    render_net("policy-i8o16", &view, &net, states)
}

fn render_net<S: FixedScheme, SO: FixedScheme>(
    bin: &str,
    view: &ModelView<'_>,
    net: &FixedMlp<'_, S, 8, 150, 150, 9, SO>,
    states: &[Golden],
) -> String {
    let mut s = header(bin, view, states.len());
    for g in states {
        let out = net.q_values_portable(&g.q16);
        // The dispatched host path (AVX2 where available) must agree bit for bit too.
        assert_eq!(net.q_values(&g.q16), out, "{bin} {}: dispatch", g.name);
        writeln!(
            s,
            "{} action={} clamps={} q={}",
            g.name,
            policy_action(&out.q, false),
            out.clamps,
            join(&out.q)
        )
        .unwrap();
    }
    s.push_str("end\n");
    s
}

fn header(bin: &str, view: &ModelView<'_>, states: usize) -> String {
    format!(
        "wdrq {bin} model={:08x} quant={} arch={ARCH} states={states}\n",
        view.model_id(),
        view.header().quant.name()
    )
}

/// The corruption `firmware/build.rs` applies for `corrupt-model`: flip bit 0 of the byte in
/// the middle of the payload. Returns the byte offset.
fn corrupt(bytes: &mut [u8]) -> usize {
    let at = envelope::payload_middle(bytes).expect("a whole model file");
    bytes[at] ^= 1;
    at
}

/// Exactly what `corrupt-model` prints before exiting with status 2.
fn render_corrupt(bytes: &[u8]) -> String {
    let mut bad = bytes.to_vec();
    let at = corrupt(&mut bad);
    let err = ModelView::from_bytes(&bad).expect_err("a flipped payload bit must be rejected");
    format!(
        "wdrq corrupt-model: int8 model with bit 0 of byte {at} flipped\nmodel rejected: {err}\n"
    )
}

fn check_or_bless(files: &[(&str, String)]) {
    if let Some(out) = env::var_os("WDRQ_GOLDEN_OUT").filter(|d| !d.is_empty()) {
        let out = PathBuf::from(out);
        fs::create_dir_all(&out).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
        for (name, text) in files {
            let path = out.join(name);
            fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            eprintln!("wrote {}", path.display());
        }
        return;
    }
    let dir = golden_dir();
    if blessing() {
        fs::create_dir_all(&dir).unwrap();
        for (name, text) in files {
            fs::write(dir.join(name), text).unwrap();
            eprintln!("blessed fixtures/golden/{name}");
        }
        return;
    }
    let mut stale = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        let on_disk = fs::read_to_string(&path).unwrap_or_default();
        if on_disk.replace("\r\n", "\n") != *text {
            let first = on_disk
                .lines()
                .zip(text.lines())
                .position(|(a, b)| a != b)
                .unwrap_or(on_disk.lines().count().min(text.lines().count()));
            stale.push(format!(
                "fixtures/golden/{name} (first difference at line {})",
                first + 1
            ));
        }
    }
    assert!(
        stale.is_empty(),
        "stale golden files: {}\nregenerate with: WDRQ_BLESS=1 cargo test -p tests --test fixed_vs_float_golden",
        stale.join(", ")
    );
}

#[test]
fn golden_states_and_expected_firmware_output() {
    let states_path = golden_dir().join("states.txt");
    let states_text = if blessing() {
        render_states(&draw_states())
    } else {
        fs::read_to_string(&states_path).unwrap_or_else(|e| {
            panic!(
                "{}: {e}; create it with WDRQ_BLESS=1 cargo test -p tests --test fixed_vs_float_golden",
                states_path.display()
            )
        })
    };
    let states = parse_states(&states_text);
    assert!(states.len() >= 16, "too few golden states");

    let f32_model = read_model("WDRQ_MODEL_F32", "placeholder-f32.wdrq");
    let i8_model = read_model("WDRQ_MODEL_I8", "placeholder-i8.wdrq");
    let i16_model = read_model("WDRQ_MODEL_I16", "placeholder-i16.wdrq");
    let wide_model = read_model("WDRQ_MODEL_I8A16O16", "placeholder-i8a16o16.wdrq");
    let files = [
        ("states.txt", states_text.clone()),
        ("policy-f32.txt", render_f32(&f32_model, &states)),
        (
            "policy-i8.txt",
            render_fixed::<Int8>("policy-i8", &i8_model, &states),
        ),
        (
            "policy-i16.txt",
            render_fixed::<Int16>("policy-i16", &i16_model, &states),
        ),
        ("policy-i8o16.txt", render_wide(&wide_model, &states)),
        ("corrupt-model.txt", render_corrupt(&i8_model)),
    ];
    check_or_bless(&files);
}

/// Ulp distance between two finite floats (0 when equal, including +0 vs -0).
fn ulp_distance(a: f32, b: f32) -> u32 {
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

/// The host's dispatched f32 path may use FMA; the firmware runs the portable (separate
/// multiply and add) path, which is what the expected file holds. This reports how far apart
/// the two host paths are, i.e. what tolerance a comparison against the FMA path would need.
#[test]
fn host_fma_path_vs_portable_ulps() {
    let states_path = golden_dir().join("states.txt");
    let Ok(text) = fs::read_to_string(&states_path) else {
        return; // the golden test above reports the missing file
    };
    let states = parse_states(&text);
    let bytes = read_model("WDRQ_MODEL_F32", "placeholder-f32.wdrq");
    let view = ModelView::from_bytes(&bytes).unwrap();
    let net = view.f32_mlp::<8, 150, 150, 9>().unwrap();
    let mut worst = 0;
    for g in &states {
        let a = net.q_values(&g.f32);
        let b = net.q_values_portable(&g.f32);
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max(ulp_distance(*x, *y));
        }
    }
    eprintln!(
        "host f32: dispatched vs portable path, max {worst} ulp over {} golden states",
        states.len()
    );
    assert_eq!(ulp_distance(1.0, 1.0), 0);
    assert_eq!(ulp_distance(0.0, -0.0), 0);
    assert_eq!(ulp_distance(1.0, f32::from_bits(1.0f32.to_bits() + 3)), 3);
    assert_eq!(
        ulp_distance(-f32::MIN_POSITIVE, f32::MIN_POSITIVE),
        2 * 0x0080_0000
    );
}
