//! `wdrq-host --quant F` serves exactly the network `wdrq export --quant F` writes (issue 28):
//! for every integer format the bytes the host prepares from a float model are the exported
//! file's, and a real server's answers equal that file's, bit for bit.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::Parser as _;
use common::{connect_when_ready, random_states, scratch_dir, unique_service, ServerProcess};
use policy_core::model::{ModelView, Quantization};
use runtime_host::engine::{load_file, Engine, QuantChoice};
use runtime_host::wire::ActionRequest;
use trainer::cli::{Cli, Command};
use trainer::model_export::export_model;

/// The trained DQN network: a float model whose quantization depends on its calibration.
fn float_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/dqn-f32.wdrq")
}

/// What `wdrq export --model <model> --quant <quant> --out <dir>/<quant>.wdrq` writes, with
/// every other flag at its default, parsed by the CLI's own parser.
fn exported(model: &Path, quant: Quantization, dir: &Path) -> Vec<u8> {
    let out = dir.join(format!("{quant}.wdrq"));
    let argv: [&std::ffi::OsStr; 8] = [
        "wdrq".as_ref(),
        "export".as_ref(),
        "--model".as_ref(),
        model.as_os_str(),
        "--quant".as_ref(),
        quant.name().as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    let Command::Export(args) = Cli::try_parse_from(argv).expect("export flags").command else {
        panic!("the CLI parsed another command");
    };
    let file = std::fs::read(model).expect("float model");
    export_model(&file, &args).expect("export");
    std::fs::read(&out).expect("exported file")
}

fn integer_formats() -> impl Iterator<Item = Quantization> {
    Quantization::ALL
        .into_iter()
        .filter(|&q| q != Quantization::F32)
}

#[test]
fn every_integer_format_quantized_at_load_is_the_exported_file() {
    let dir = scratch_dir("quant-export");
    let model = float_model();
    let mut formats = 0u64;
    for quant in integer_formats() {
        let written = exported(&model, quant, &dir);
        let served = load_file(&model, QuantChoice::Format(quant)).expect("host --quant");
        assert_eq!(
            ModelView::from_bytes(&served).map(|v| v.header().quant),
            Ok(quant)
        );
        assert!(
            served == written,
            "{quant}: the host's model (id {:08x}) is not the exported file (id {:08x})",
            Engine::new(&served).map_or(0, |e| e.model_id()),
            Engine::new(&written).map_or(0, |e| e.model_id()),
        );
        let (host, export) = (
            Engine::new(&served).expect("host engine"),
            Engine::new(&written).expect("export engine"),
        );
        for (i, state) in random_states(2_000, 0x5eed + formats).iter().enumerate() {
            let req = ActionRequest::new(i as u64, *state);
            let (a, b) = (host.evaluate(&req), export.evaluate(&req));
            assert_eq!(
                (a.status, a.action),
                (b.status, b.action),
                "{quant} {state:?}"
            );
            assert_eq!(
                a.q.map(f32::to_bits),
                b.q.map(f32::to_bits),
                "{quant} {state:?}"
            );
        }
        formats += 1;
    }
    assert_eq!(formats, 5);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The issue's own check: a `wdrq-host serve --quant i8a16o16` process on the float model
/// answers as the exported `i8a16o16` file does.
#[test]
fn served_quantized_answers_equal_the_exported_model() {
    let dir = scratch_dir("quant-export-serve");
    let quant = Quantization::Int8WideOutput {
        activation_bits: 16,
    };
    let written = exported(&float_model(), quant, &dir);
    let reference = Engine::new(&written).expect("exported model");
    let service = unique_service("quant-export");
    let mut server = ServerProcess::start(&float_model(), &service, &["--quant", quant.name()]);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    for (i, state) in random_states(1_000, 29).iter().enumerate() {
        let req = ActionRequest::new(i as u64 + 1, *state);
        let r = client.request(&req).expect("answer");
        let want = reference.evaluate(&req);
        assert_eq!(r.model_id, want.model_id);
        assert_eq!(
            (r.status, r.action),
            (want.status, want.action),
            "{state:?}"
        );
        assert_eq!(r.q.map(f32::to_bits), want.q.map(f32::to_bits), "{state:?}");
    }
    assert!(server.is_alive());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `fixtures/dqn-i16.wdrq` is `wdrq export --quant i16` of `dqn-f32.wdrq` with the default
/// flags (fixtures/README.md): the host quantizes the float model into that very file.
#[test]
fn host_quant_i16_is_the_shipped_export() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/dqn-i16.wdrq");
    let shipped = std::fs::read(shipped).expect("fixture");
    let served = load_file(&float_model(), QuantChoice::Format(Quantization::Int16))
        .expect("host --quant i16");
    assert!(
        served == shipped,
        "host --quant i16 is not fixtures/dqn-i16.wdrq: if the quantizer or its calibration \
         changed on purpose, rewrite the fixture with the command in fixtures/README.md"
    );
}
