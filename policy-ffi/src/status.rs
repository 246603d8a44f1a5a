//! Status codes: one per way a call can fail, each with a static message.
//!
//! Codes 1 to 5 are the server's response statuses (policy-core's `query::Refusal`), so a C
//! control loop and an iceoryx2 client read the same numbers. Codes from 16 are misuse of the
//! C interface; codes from 32 name why a model file was refused (policy-core's `ModelError`).

use policy_core::model::ModelError;
use policy_core::query::Refusal;

/// A status code: `WDRQ_OK` (0) or one of the `WDRQ_*` errors below; `wdrq_status_message`
/// gives its text.
pub type WdrqStatus = i32;

/// Success.
pub const WDRQ_OK: WdrqStatus = 0;
/// A state value is NaN or infinite.
pub const WDRQ_NON_FINITE_STATE: WdrqStatus = 1;
/// A state value lies outside the range the model accepts (see `wdrq_state_range`).
pub const WDRQ_STATE_OUT_OF_RANGE: WdrqStatus = 2;
/// Unknown query flags are set.
pub const WDRQ_BAD_FLAGS: WdrqStatus = 3;
/// Terminal classification was asked for, but the model's scene cannot classify states.
pub const WDRQ_UNSUPPORTED: WdrqStatus = 4;
/// The network's Q-values for this state are not finite.
pub const WDRQ_NON_FINITE_OUTPUT: WdrqStatus = 5;

/// A required pointer is null.
pub const WDRQ_NULL_POINTER: WdrqStatus = 16;
/// The model storage does not hold a model that `wdrq_model_init` accepted.
pub const WDRQ_NOT_INITIALISED: WdrqStatus = 18;
/// The model storage is not aligned to 8 bytes.
pub const WDRQ_MISALIGNED: WdrqStatus = 19;
/// An integer-only call was made on a float model.
pub const WDRQ_NOT_INTEGER: WdrqStatus = 20;

/// The model file ends before its envelope says it should.
pub const WDRQ_MODEL_TRUNCATED: WdrqStatus = 32;
/// The bytes are not a wdrq model file (bad magic number).
pub const WDRQ_MODEL_BAD_MAGIC: WdrqStatus = 33;
/// The file's format version is not one this build reads.
pub const WDRQ_MODEL_UNSUPPORTED_VERSION: WdrqStatus = 34;
/// An integer model in a layout this build no longer reads.
pub const WDRQ_MODEL_OBSOLETE_LAYOUT: WdrqStatus = 35;
/// Bytes follow the checksum.
pub const WDRQ_MODEL_TRAILING_BYTES: WdrqStatus = 36;
/// The payload does not match its CRC-32 (a flipped bit or a damaged copy).
pub const WDRQ_MODEL_CHECKSUM_MISMATCH: WdrqStatus = 37;
/// The checksum matched but the payload is not a valid model body.
pub const WDRQ_MODEL_MALFORMED: WdrqStatus = 38;
/// A dimension differs from the paper network's (8-150-150-9) or from the file's own.
pub const WDRQ_MODEL_SHAPE_MISMATCH: WdrqStatus = 39;
/// The weights are in another format than the one required.
pub const WDRQ_MODEL_WRONG_FORMAT: WdrqStatus = 40;
/// An input normalisation value is NaN, infinite or a zero scale, or the normalised input
/// could exceed 1e6 in magnitude over the accepted state range.
pub const WDRQ_MODEL_BAD_NORMALISATION: WdrqStatus = 41;
/// The header's scene is invalid.
pub const WDRQ_MODEL_BAD_SCENE: WdrqStatus = 42;
/// The header's reward constants are invalid.
pub const WDRQ_MODEL_BAD_REWARD: WdrqStatus = 43;
/// The header's dynamics are invalid.
pub const WDRQ_MODEL_BAD_DYNAMICS: WdrqStatus = 44;
/// The header's training record is out of range.
pub const WDRQ_MODEL_BAD_TRAINING: WdrqStatus = 45;
/// A float weight or bias is not finite or too large.
pub const WDRQ_MODEL_WEIGHT_OUT_OF_RANGE: WdrqStatus = 46;
/// A float layer is invalid.
pub const WDRQ_MODEL_BAD_FLOAT_LAYER: WdrqStatus = 47;
/// An integer layer is invalid (lengths, shifts, multipliers, exponents, overflow bound).
pub const WDRQ_MODEL_BAD_INTEGER_LAYER: WdrqStatus = 48;
/// The model is invalid for a reason this version has no code for.
pub const WDRQ_MODEL_INVALID: WdrqStatus = 49;
/// The model's weight format is valid but not built into this library (its `format-*`
/// feature was off when the library was built).
pub const WDRQ_MODEL_FORMAT_NOT_BUILT: WdrqStatus = 50;

// cbindgen copies literals only, so the server's codes are restated and checked here.
const _: () = {
    assert!(WDRQ_NON_FINITE_STATE == Refusal::NonFiniteState.code() as i32);
    assert!(WDRQ_STATE_OUT_OF_RANGE == Refusal::StateOutOfRange.code() as i32);
    assert!(WDRQ_BAD_FLAGS == Refusal::BadFlags.code() as i32);
    assert!(WDRQ_UNSUPPORTED == Refusal::Unsupported.code() as i32);
    assert!(WDRQ_NON_FINITE_OUTPUT == Refusal::NonFiniteOutput.code() as i32);
};

/// Every code with its message, in code order.
const MESSAGES: [(WdrqStatus, &core::ffi::CStr); 30] = [
    (WDRQ_OK, c"ok"),
    (WDRQ_NON_FINITE_STATE, c"non-finite state"),
    (WDRQ_STATE_OUT_OF_RANGE, c"state out of range"),
    (WDRQ_BAD_FLAGS, c"bad flags"),
    (
        WDRQ_UNSUPPORTED,
        c"unsupported: the model's scene cannot classify states",
    ),
    (WDRQ_NON_FINITE_OUTPUT, c"non-finite output"),
    (WDRQ_NULL_POINTER, c"null pointer"),
    (
        WDRQ_NOT_INITIALISED,
        c"model storage not initialised by wdrq_model_init",
    ),
    (WDRQ_MISALIGNED, c"model storage not aligned to 8 bytes"),
    (WDRQ_NOT_INTEGER, c"integer-only call on a float model"),
    (WDRQ_MODEL_TRUNCATED, c"model file truncated"),
    (
        WDRQ_MODEL_BAD_MAGIC,
        c"not a wdrq model file (bad magic number)",
    ),
    (
        WDRQ_MODEL_UNSUPPORTED_VERSION,
        c"unsupported model format version",
    ),
    (
        WDRQ_MODEL_OBSOLETE_LAYOUT,
        c"obsolete integer layout (re-export the model)",
    ),
    (WDRQ_MODEL_TRAILING_BYTES, c"bytes after the checksum"),
    (
        WDRQ_MODEL_CHECKSUM_MISMATCH,
        c"checksum mismatch (file is damaged)",
    ),
    (WDRQ_MODEL_MALFORMED, c"malformed model body"),
    (WDRQ_MODEL_SHAPE_MISMATCH, c"shape mismatch"),
    (WDRQ_MODEL_WRONG_FORMAT, c"wrong weight format"),
    (WDRQ_MODEL_BAD_NORMALISATION, c"invalid input normalisation"),
    (WDRQ_MODEL_BAD_SCENE, c"invalid scene"),
    (WDRQ_MODEL_BAD_REWARD, c"invalid reward constants"),
    (WDRQ_MODEL_BAD_DYNAMICS, c"invalid dynamics"),
    (WDRQ_MODEL_BAD_TRAINING, c"invalid training record"),
    (
        WDRQ_MODEL_WEIGHT_OUT_OF_RANGE,
        c"float weight not finite or out of range",
    ),
    (WDRQ_MODEL_BAD_FLOAT_LAYER, c"invalid float layer"),
    (WDRQ_MODEL_BAD_INTEGER_LAYER, c"invalid integer layer"),
    (WDRQ_MODEL_INVALID, c"invalid model"),
    (
        WDRQ_MODEL_FORMAT_NOT_BUILT,
        c"weight format not built into this library",
    ),
    (i32::MIN, c"unknown status"),
];

/// Every status code this version defines, in code order.
pub const ALL: [WdrqStatus; MESSAGES.len() - 1] = {
    let mut all = [0; MESSAGES.len() - 1];
    let mut i = 0;
    while i < all.len() {
        all[i] = MESSAGES[i].0;
        i += 1;
    }
    all
};

/// The static message of `code` (`"unknown status"` for codes this version does not define).
pub fn message(code: WdrqStatus) -> &'static core::ffi::CStr {
    MESSAGES
        .iter()
        .find(|(c, _)| *c == code)
        .map_or(MESSAGES[MESSAGES.len() - 1].1, |(_, m)| m)
}

/// The code of a query refusal.
pub fn of_refusal(r: Refusal) -> WdrqStatus {
    r.code() as i32
}

/// The code of a model-file error.
pub fn of_model_error(e: &ModelError) -> WdrqStatus {
    match e {
        ModelError::Truncated { .. } => WDRQ_MODEL_TRUNCATED,
        ModelError::BadMagic => WDRQ_MODEL_BAD_MAGIC,
        ModelError::UnsupportedVersion { .. } => WDRQ_MODEL_UNSUPPORTED_VERSION,
        ModelError::ObsoleteIntegerLayout { .. } => WDRQ_MODEL_OBSOLETE_LAYOUT,
        ModelError::TrailingBytes { .. } => WDRQ_MODEL_TRAILING_BYTES,
        ModelError::ChecksumMismatch { .. } => WDRQ_MODEL_CHECKSUM_MISMATCH,
        // The payload is not a valid model body: bytes follow the body inside it.
        ModelError::Malformed | ModelError::TrailingPayload { .. } => WDRQ_MODEL_MALFORMED,
        ModelError::ShapeMismatch { .. } => WDRQ_MODEL_SHAPE_MISMATCH,
        ModelError::WrongQuantization { .. } => WDRQ_MODEL_WRONG_FORMAT,
        ModelError::InvalidNormalisation { .. } | ModelError::NormalisationOutOfRange { .. } => {
            WDRQ_MODEL_BAD_NORMALISATION
        }
        ModelError::Scene(_) => WDRQ_MODEL_BAD_SCENE,
        ModelError::Reward(_) => WDRQ_MODEL_BAD_REWARD,
        ModelError::Dynamics(_) => WDRQ_MODEL_BAD_DYNAMICS,
        ModelError::InvalidTraining { .. } => WDRQ_MODEL_BAD_TRAINING,
        ModelError::WeightOutOfRange { .. } => WDRQ_MODEL_WEIGHT_OUT_OF_RANGE,
        ModelError::Float(_) => WDRQ_MODEL_BAD_FLOAT_LAYER,
        ModelError::Fixed(_) => WDRQ_MODEL_BAD_INTEGER_LAYER,
        ModelError::FormatNotBuilt { .. } => WDRQ_MODEL_FORMAT_NOT_BUILT,
        _ => WDRQ_MODEL_INVALID,
    }
}
