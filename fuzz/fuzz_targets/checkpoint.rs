//! Checkpoint bodies of both recipes behind a valid magic and checksum, then the resume.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = trainer::fuzz_harness::checkpoint_body(data);
});
