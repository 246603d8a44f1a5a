//! The constants and `repr(C)` structs of the C interface (what `include/wdrq.h` declares
//! besides the functions and the status codes).

use core::ffi::{c_char, CStr};
use core::mem::{align_of, size_of};

use policy_core::network::{HIDDEN, INPUTS, OUTPUTS};
use policy_core::query::{self, Policy};

/// Inputs of the network: robot, goal and two obstacle centres, `(x, y)` each, in metres.
pub const WDRQ_INPUTS: usize = 8;
/// Units of each hidden layer.
pub const WDRQ_HIDDEN: usize = 150;
/// Outputs of the network: one Q-value per action (eight moves, then the null action).
pub const WDRQ_OUTPUTS: usize = 9;
/// The null action (taken in terminal states).
pub const WDRQ_NULL_ACTION: u32 = 8;

/// Query flag of `wdrq_run`: the caller states that the robot is in a terminal state (the
/// answer is the null action).
pub const WDRQ_TERMINAL: u32 = 1;
/// Query flag of `wdrq_run`: classify the state as `wdrq_classify_state` does (the training
/// scene's shapes at the goal and obstacle centres the state carries) and treat the goal and
/// collision regions as terminal.
pub const WDRQ_AUTO_TERMINAL: u32 = 2;
/// Result flag: the state was treated as terminal.
pub const WDRQ_REPLY_TERMINAL: u32 = 1;
/// Result flag: the robot position was classified as inside the goal.
pub const WDRQ_REPLY_GOAL: u32 = 2;
/// Result flag: the robot position was classified as a collision (or off the map).
pub const WDRQ_REPLY_COLLISION: u32 = 4;

/// Weight format: f32.
pub const WDRQ_FORMAT_F32: u32 = 0;
/// Weight format: int16 weights and activations.
pub const WDRQ_FORMAT_I16: u32 = 1;
/// Weight format: int8 weights and activations.
pub const WDRQ_FORMAT_I8: u32 = 2;
/// Weight format: int8 weights, int16 activations.
pub const WDRQ_FORMAT_I8A16: u32 = 3;
/// Weight format: int8 hidden layers, int16 output layer.
pub const WDRQ_FORMAT_I8O16: u32 = 4;
/// Weight format: int8 hidden layers with int16 activations, int16 output layer.
pub const WDRQ_FORMAT_I8A16O16: u32 = 5;

/// The longest format name in `WdrqInfo.format_name`, in chars, without the terminating NUL
/// (`"i8a16o16"`): a buffer of `WDRQ_FORMAT_NAME_MAX + 1` chars holds any of them.
pub const WDRQ_FORMAT_NAME_MAX: usize = 8;

/// Region: free space, the only non-terminal region.
pub const WDRQ_REGION_FREE: u32 = 0;
/// Region: inside the goal disk.
pub const WDRQ_REGION_GOAL: u32 = 1;
/// Region: inside an obstacle or outside the map.
pub const WDRQ_REGION_COLLISION: u32 = 2;

/// Number of 64-bit words in a `WdrqModel`: room for the validated view on every supported
/// target.
pub const WDRQ_MODEL_WORDS: usize = 384;

/// Storage for one validated model, provided by the caller (static, automatic or allocated)
/// and filled by `wdrq_model_init`.
///
/// Opaque: only the init functions write it. It refers to the model bytes, not to itself, so
/// a byte copy of an initialised storage (`memcpy`, struct assignment) is an initialised
/// storage of the same model. Its `uint64_t` words give it the 8-byte alignment the library
/// requires; a storage at another address (inside a byte buffer, say) is refused with
/// `WDRQ_MISALIGNED`.
#[repr(C)]
pub struct WdrqModel {
    /// Opaque: written by `wdrq_model_init` and `wdrq_model_init_trusted` only.
    pub storage: [u64; WDRQ_MODEL_WORDS],
}

/// A model's format, sizes and training scene, filled by `wdrq_model_info`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct WdrqInfo {
    /// Payload CRC-32 (the id the server and the firmware print).
    pub model_id: u32,
    /// One of the `WDRQ_FORMAT_*` codes.
    pub format: u32,
    /// The format's name: `"f32"`, `"i16"`, `"i8"`, `"i8a16"`, `"i8o16"` or `"i8a16o16"`. A
    /// static, NUL-terminated string of at most `WDRQ_FORMAT_NAME_MAX` chars: it stays valid
    /// for the whole program, also after the storage is reused or the model bytes are freed.
    pub format_name: *const c_char,
    /// Bits of the hidden activations (32 for f32, 16 for i16, 8 or 16 for the int8 family).
    pub activation_bits: u32,
    /// `WDRQ_INPUTS`.
    pub inputs: u32,
    /// `WDRQ_HIDDEN`.
    pub hidden: u32,
    /// `WDRQ_OUTPUTS`.
    pub outputs: u32,
    /// Q-value of one output integer of an integer network (Q = integer x `output_scale`).
    pub output_scale: f32,
    /// Lower corner of the training map, metres.
    pub map_lo: [f32; 2],
    /// Upper corner of the training map, metres.
    pub map_hi: [f32; 2],
    /// Centre of the training goal, metres.
    pub goal: [f32; 2],
    /// Radius of the goal disk, metres.
    pub goal_radius: f32,
    /// Obstacles of the training scene.
    pub obstacles: u32,
    /// 1 when `WDRQ_AUTO_TERMINAL`, `wdrq_classify` and `wdrq_classify_state` work (the
    /// training scene has two obstacles), else 0.
    pub can_classify: u32,
}

/// The answer for one float state, filled by `wdrq_run` and `wdrq_q_values`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WdrqResult {
    /// Q-values in the model's units.
    pub q: [f32; WDRQ_OUTPUTS],
    /// An integer network's own outputs (`q` divided by `WdrqInfo.output_scale`); zeros for
    /// f32.
    pub q_int: [i32; WDRQ_OUTPUTS],
    /// The greedy action (integer argmax for integer networks); `WDRQ_NULL_ACTION` when
    /// terminal.
    pub action: u32,
    /// Values the integer inference clamped (inputs, activations, outputs); 0 for f32.
    pub clamps: u32,
    /// `WDRQ_REPLY_*` flags.
    pub flags: u32,
    /// 1 when `q_int` holds an integer network's outputs, else 0.
    pub integer: u32,
}

/// The answer of an integer network for one Q16.16 state, filled by `wdrq_run_q16`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WdrqIntResult {
    /// The network's output integers (Q-value = integer x `WdrqInfo.output_scale`).
    pub q: [i32; WDRQ_OUTPUTS],
    /// The greedy action over the integers; `WDRQ_NULL_ACTION` when terminal.
    pub action: u32,
    /// Values the inference clamped.
    pub clamps: u32,
    /// `WDRQ_REPLY_TERMINAL` when the state was treated as terminal.
    pub flags: u32,
}

/// What an initialised storage holds.
#[repr(C)]
pub(crate) struct Slot {
    /// `MAGIC` once `policy` is valid.
    pub(crate) magic: u64,
    /// The validated model.
    pub(crate) policy: Policy<'static>,
}

/// Marks an initialised storage ("WDRQMODL").
pub(crate) const MAGIC: u64 = 0x5744_5251_4d4f_444c;

/// The names of the formats, in `WDRQ_FORMAT_*` order (policy-core's `Quantization::ALL`).
pub(crate) const FORMAT_NAMES: [&CStr; 6] =
    [c"f32", c"i16", c"i8", c"i8a16", c"i8o16", c"i8a16o16"];

// cbindgen copies literals only, so policy-core's values are restated and checked here.
const _: () = {
    assert!(WDRQ_INPUTS == INPUTS && WDRQ_HIDDEN == HIDDEN && WDRQ_OUTPUTS == OUTPUTS);
    assert!(WDRQ_NULL_ACTION as usize == policy_core::actions::NULL_ACTION);
    assert!(WDRQ_TERMINAL == query::TERMINAL && WDRQ_AUTO_TERMINAL == query::AUTO_TERMINAL);
    assert!(WDRQ_REPLY_TERMINAL == query::REPLY_TERMINAL);
    assert!(WDRQ_REPLY_GOAL == query::REPLY_GOAL);
    assert!(WDRQ_REPLY_COLLISION == query::REPLY_COLLISION);
    assert!(size_of::<Slot>() <= size_of::<WdrqModel>());
    assert!(align_of::<Slot>() <= align_of::<WdrqModel>());
    // WDRQ_FORMAT_NAME_MAX is the longest name: every one fits, and one has that length.
    let mut longest = 0;
    let mut i = 0;
    while i < FORMAT_NAMES.len() {
        let len = FORMAT_NAMES[i].to_bytes().len();
        if len > longest {
            longest = len;
        }
        i += 1;
    }
    assert!(longest == WDRQ_FORMAT_NAME_MAX);
};

/// The header's thread-safety claim rests on this: a validated model holds no interior
/// mutability, so sharing one storage between threads that only read it is sound.
const _: fn() = || {
    fn shared_by_threads<T: Sync>() {}
    shared_by_threads::<Policy<'static>>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use policy_core::header::Quantization;

    #[test]
    fn format_names_are_policy_cores() {
        for (c, q) in FORMAT_NAMES.iter().zip(Quantization::ALL) {
            assert_eq!(c.to_str().unwrap(), q.name());
        }
        for (i, code) in [
            WDRQ_FORMAT_F32,
            WDRQ_FORMAT_I16,
            WDRQ_FORMAT_I8,
            WDRQ_FORMAT_I8A16,
            WDRQ_FORMAT_I8O16,
            WDRQ_FORMAT_I8A16O16,
        ]
        .into_iter()
        .enumerate()
        {
            assert_eq!(code as usize, i);
        }
    }
}
