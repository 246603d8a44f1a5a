//! Model files: `ModelView::from_bytes`, every accessor and the inference path of the format.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = trainer::fuzz_harness::model_bytes(data);
});
