//! Header floats of two fixtures set to extreme finite values: the reader refuses the file
//! with an error, or every accepted state gets finite Q-values.
#![no_main]

const MODELS: [&[u8]; 2] = [
    include_bytes!("../../fixtures/dqn-f32.wdrq"),
    include_bytes!("../../fixtures/dqn-i8.wdrq"),
];

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&pick, edits)) = data.split_first() else {
        return;
    };
    let _ = trainer::fuzz_harness::header_floats(MODELS[usize::from(pick) % MODELS.len()], edits);
});
