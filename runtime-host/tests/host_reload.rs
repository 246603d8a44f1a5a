//! Hot reload and shutdown of a real server: a corrupt file is rejected and the old model keeps
//! serving; a valid file (by SIGHUP or through the watched path) is swapped in; SIGTERM exits
//! cleanly.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{connect_when_ready, fixture, scratch_dir, unique_service, Reference, ServerProcess};
use runtime_host::client::PolicyClient;

const STATE: [f32; 8] = [-8.0, -8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];

fn model_id_of(quant: &str) -> u32 {
    let bytes = std::fs::read(fixture(quant)).expect("fixture");
    Reference::new(&bytes).model_id()
}

/// Replaces `path` atomically with `bytes` (write a sibling, then rename).
fn replace(path: &Path, bytes: &[u8]) {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).expect("write model");
    std::fs::rename(&tmp, path).expect("rename model");
}

/// Polls until the server answers with `model_id`.
fn wait_for_model(client: &mut PolicyClient, model_id: u32) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let a = client.act(STATE).expect("answer");
        if a.model_id == model_id {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "model {model_id:#x} never arrived"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn corrupt_reload_keeps_the_old_model_and_valid_reloads_swap() {
    let dir = scratch_dir("reload");
    let path = dir.join("model.wdrq");
    let f32_bytes = std::fs::read(fixture("f32")).expect("fixture");
    std::fs::write(&path, &f32_bytes).expect("copy model");
    let service = unique_service("reload");
    let mut server = ServerProcess::start(&path, &service, &["--wait", "event", "--watch"]);
    let mut client = connect_when_ready(&service, Duration::from_secs(60));
    let f32_answer = client.act(STATE).expect("answer");
    assert_eq!(f32_answer.model_id, model_id_of("f32"));

    // 1. A damaged copy (one flipped bit) via SIGHUP: rejected, the f32 model keeps serving.
    let mut damaged = f32_bytes.clone();
    damaged[f32_bytes.len() / 2] ^= 0x10;
    replace(&path, &damaged);
    server.signal("HUP");
    assert!(
        server.wait_for_log("reload rejected", Duration::from_secs(20)),
        "{}",
        server.log_text()
    );
    assert!(server.log_text().contains("checksum mismatch"));
    for _ in 0..50 {
        let a = client.act(STATE).expect("answer");
        assert_eq!(
            (a.model_id, a.index, a.q),
            (f32_answer.model_id, f32_answer.index, f32_answer.q)
        );
    }

    // 2. A truncated file through the watched path: rejected as well.
    replace(&path, &f32_bytes[..f32_bytes.len() - 100]);
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(
        client.act(STATE).expect("answer").model_id,
        model_id_of("f32")
    );
    assert!(server.is_alive());

    // 3. A valid int16 model via SIGHUP: swapped in.
    replace(&path, &std::fs::read(fixture("i16")).expect("fixture"));
    server.signal("HUP");
    wait_for_model(&mut client, model_id_of("i16"));

    // 4. A valid int8 model, noticed by the watcher alone.
    replace(&path, &std::fs::read(fixture("i8")).expect("fixture"));
    wait_for_model(&mut client, model_id_of("i8"));

    // 5. Clean shutdown on SIGTERM.
    server.signal("TERM");
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Ok(Some(status)) = server.child.try_wait() {
            break status;
        }
        assert!(Instant::now() < deadline, "no exit after SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "exit status {status:?}");
    let log = server.log_text();
    assert!(log.contains("server shut down"), "{log}");
    assert!(log.contains("reloads=2"), "{log}");
    let _ = std::fs::remove_dir_all(&dir);
}
