//! The `extern "C"` functions and the structs they fill.

use core::ffi::{c_char, CStr};
use core::mem::{align_of, size_of};
use core::ptr;

use policy_core::header::Quantization;
use policy_core::model::{ModelError, ModelView};
use policy_core::network::{Answer, HIDDEN, INPUTS, OUTPUTS};
use policy_core::query::{self, Policy};
use policy_core::scene::{Point, Region};

use crate::status::{self, *};
use crate::text::{copy_into, write_into};

/// Inputs of the network: robot, goal and two obstacle centres, `(x, y)` each, in metres.
pub const WDRQ_INPUTS: usize = 8;
/// Units of each hidden layer.
pub const WDRQ_HIDDEN: usize = 150;
/// Outputs of the network: one Q-value per action (eight moves, then the null action).
pub const WDRQ_OUTPUTS: usize = 9;
/// The null action (taken in terminal states).
pub const WDRQ_NULL_ACTION: u32 = 8;

/// Query flag: the caller states that the robot is in a terminal state (null action).
pub const WDRQ_TERMINAL: u32 = 1;
/// Query flag: classify terminal states from the state and the model's scene.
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

/// Region: free space, the only non-terminal region.
pub const WDRQ_REGION_FREE: u32 = 0;
/// Region: inside the goal disk.
pub const WDRQ_REGION_GOAL: u32 = 1;
/// Region: inside an obstacle or outside the map.
pub const WDRQ_REGION_COLLISION: u32 = 2;

/// 64-bit words of a [`WdrqModel`]: room for the validated view on every supported target.
pub const WDRQ_MODEL_WORDS: usize = 384;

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
};

/// Storage for one validated model, provided by the caller (static, stack or heap) and
/// filled by [`wdrq_model_init`]. Opaque; it borrows the model bytes, not itself, so a copy of
/// an initialised storage is an initialised storage. Its `uint64_t` words give it the
/// 8-byte alignment the library checks.
#[repr(C)]
pub struct WdrqModel {
    /// Opaque: written by [`wdrq_model_init`] only.
    pub storage: [u64; WDRQ_MODEL_WORDS],
}

/// What an initialised storage holds.
struct Slot {
    magic: u64,
    policy: Policy<'static>,
}

/// Marks an initialised storage ("WDRQMODL").
const MAGIC: u64 = 0x5744_5251_4d4f_444c;

/// A model's format, sizes and scene.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct WdrqInfo {
    /// Payload CRC-32 (the id the server and the firmware print).
    pub model_id: u32,
    /// One of the `WDRQ_FORMAT_*` codes.
    pub format: u32,
    /// The format's name (`"f32"`, `"i16"`, `"i8"`, `"i8a16"`, `"i8o16"`, `"i8a16o16"`).
    pub format_name: *const c_char,
    /// Bits of the hidden activations (32 for f32, 16 for i16, 8 or 16 for the int8 family).
    pub activation_bits: u32,
    /// [`WDRQ_INPUTS`].
    pub inputs: u32,
    /// [`WDRQ_HIDDEN`].
    pub hidden: u32,
    /// [`WDRQ_OUTPUTS`].
    pub outputs: u32,
    /// Q-value of one output integer of an integer network (Q = integer x scale).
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
    /// 1 when [`WDRQ_AUTO_TERMINAL`] and [`wdrq_classify`] work (two obstacles), else 0.
    pub can_classify: u32,
}

/// The answer for one float state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WdrqResult {
    /// Q-values in the model's units.
    pub q: [f32; WDRQ_OUTPUTS],
    /// An integer network's own outputs (`q / output_scale`); zeros for f32.
    pub q_int: [i32; WDRQ_OUTPUTS],
    /// The greedy action (integer argmax for integer networks); [`WDRQ_NULL_ACTION`] when
    /// terminal.
    pub action: u32,
    /// Values the integer inference clamped (inputs, activations, outputs); 0 for f32.
    pub clamps: u32,
    /// `WDRQ_REPLY_*` flags.
    pub flags: u32,
    /// 1 when `q_int` holds an integer network's outputs, else 0.
    pub integer: u32,
}

/// The answer of an integer network for one Q16.16 state.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WdrqIntResult {
    /// The network's output integers (Q-value = integer x `WdrqInfo::output_scale`).
    pub q: [i32; WDRQ_OUTPUTS],
    /// The greedy action over the integers; [`WDRQ_NULL_ACTION`] when terminal.
    pub action: u32,
    /// Values the inference clamped.
    pub clamps: u32,
    /// [`WDRQ_REPLY_TERMINAL`] when the state was treated as terminal.
    pub flags: u32,
}

/// The names of the formats, in `WDRQ_FORMAT_*` order (policy-core's `Quantization::ALL`).
const FORMAT_NAMES: [&CStr; 6] = [c"f32", c"i16", c"i8", c"i8a16", c"i8o16", c"i8a16o16"];

/// `?` for the `extern "C"` functions: the value of an `Ok`, or the function returns the
/// status code of the `Err`.
macro_rules! status_of {
    ($result:expr) => {
        match $result {
            Ok(value) => value,
            Err(code) => return code,
        }
    };
}

/// The policy of an initialised storage.
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`] (zeroed or written by
/// [`wdrq_model_init`]).
unsafe fn policy<'a>(model: *const WdrqModel) -> Result<&'a Policy<'static>, WdrqStatus> {
    if model.is_null() {
        return Err(WDRQ_NULL_POINTER);
    }
    if !(model as usize).is_multiple_of(align_of::<WdrqModel>()) {
        return Err(WDRQ_MISALIGNED);
    }
    let slot = model.cast::<Slot>();
    // SAFETY: `model` is non-null, aligned (checked) and readable (the caller's contract), and
    // the magic is the first field of `Slot`, a `u64` at offset 0 of the 8-aligned storage.
    let magic = unsafe { ptr::addr_of!((*slot).magic).read() };
    if magic != MAGIC {
        return Err(WDRQ_NOT_INITIALISED);
    }
    // SAFETY: the magic is only written after a whole valid `Slot` was (see `wdrq_model_init`).
    Ok(unsafe { &(*slot).policy })
}

/// Writes `value` to `out` if it is non-null.
///
/// # Safety
/// `out` is null or valid for writes of a `T` (any alignment).
unsafe fn put<T>(out: *mut T, value: T) -> WdrqStatus {
    if out.is_null() {
        return WDRQ_NULL_POINTER;
    }
    // SAFETY: non-null and writable (the caller's contract); unaligned writes are allowed.
    unsafe { out.write_unaligned(value) };
    WDRQ_OK
}

/// Validates the model file `bytes[0..len]` and stores its validated view in `model`.
///
/// On failure the storage is marked uninitialised, the status names the reason, and when
/// `detail` is non-null up to `detail_len` bytes of a NUL-terminated message with the
/// specifics (field, sizes, CRCs) are written to it.
///
/// # Safety
/// `model` is null or valid for writes of a [`WdrqModel`]; `bytes` is null or valid for reads
/// of `len` bytes that stay valid and unchanged while `model` is used; `detail` is null or
/// valid for writes of `detail_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn wdrq_model_init(
    model: *mut WdrqModel,
    bytes: *const u8,
    len: usize,
    detail: *mut c_char,
    detail_len: usize,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    unsafe { init_with(ModelView::from_bytes, model, bytes, len, detail, detail_len) }
}

/// [`wdrq_model_init`] for a model that was fully validated before it was put in flash
/// (`wdrq export --format c` validates the file it converts): checks the envelope, the CRC-32
/// and the structure (shapes, weight format, integer layers) but not the header's float fields
/// (scene, reward, dynamics, f32 weight ranges), so the header validation and, on an FPU-less
/// core, its soft-float routines are not linked. A damaged copy is still refused (CRC); a
/// header the host never checked can make `wdrq_run` refuse states, never misbehave.
///
/// # Safety
/// As [`wdrq_model_init`].
#[no_mangle]
pub unsafe extern "C" fn wdrq_model_init_trusted(
    model: *mut WdrqModel,
    bytes: *const u8,
    len: usize,
    detail: *mut c_char,
    detail_len: usize,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    unsafe {
        init_with(
            ModelView::from_trusted_bytes,
            model,
            bytes,
            len,
            detail,
            detail_len,
        )
    }
}

/// The two inits, with `open` as the file check.
///
/// # Safety
/// As [`wdrq_model_init`].
unsafe fn init_with(
    open: fn(&'static [u8]) -> Result<ModelView<'static>, ModelError>,
    model: *mut WdrqModel,
    bytes: *const u8,
    len: usize,
    detail: *mut c_char,
    detail_len: usize,
) -> WdrqStatus {
    let detail: &mut [u8] = if detail.is_null() {
        &mut []
    } else {
        // SAFETY: non-null and writable for `detail_len` bytes (the caller's contract).
        unsafe { core::slice::from_raw_parts_mut(detail.cast::<u8>(), detail_len) }
    };
    let fail = |code: WdrqStatus, detail: &mut [u8]| {
        copy_into(detail, status::message(code));
        code
    };
    if model.is_null() || bytes.is_null() {
        return fail(WDRQ_NULL_POINTER, detail);
    }
    if !(model as usize).is_multiple_of(align_of::<WdrqModel>()) {
        return fail(WDRQ_MISALIGNED, detail);
    }
    let slot = model.cast::<Slot>();
    // SAFETY: `model` is non-null, aligned and writable (checked / the caller's contract).
    unsafe { ptr::addr_of_mut!((*slot).magic).write(0) };
    if len > isize::MAX as usize {
        return fail(WDRQ_MODEL_INVALID, detail);
    }
    // SAFETY: `bytes` is non-null and readable for `len <= isize::MAX` bytes that outlive every
    // use of `model` (the caller's contract), which is what the `'static` view relies on.
    let bytes: &'static [u8] = unsafe { core::slice::from_raw_parts(bytes, len) };
    match open(bytes).and_then(Policy::from_view) {
        Ok(policy) => {
            // SAFETY: as above; the policy first, then the magic that declares it valid.
            unsafe {
                ptr::addr_of_mut!((*slot).policy).write(policy);
                ptr::addr_of_mut!((*slot).magic).write(MAGIC);
            }
            copy_into(detail, c"ok");
            WDRQ_OK
        }
        Err(e) => {
            write_into(detail, format_args!("{e}"));
            status::of_model_error(&e)
        }
    }
}

/// Fills `info` with the model's format, sizes and scene (the accepted state range is
/// [`wdrq_state_range`]'s).
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `info` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn wdrq_model_info(
    model: *const WdrqModel,
    info: *mut WdrqInfo,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let policy = status_of!(unsafe { policy(model) });
    let header = policy.view().header();
    let quant = header.quant;
    let format = Quantization::ALL
        .iter()
        .position(|q| *q == quant)
        .unwrap_or(0);
    let activation_bits = u32::from(quant.activation_bits());
    let scene = &header.scene;
    let value = WdrqInfo {
        model_id: policy.model_id(),
        format: format as u32,
        format_name: FORMAT_NAMES[format].as_ptr(),
        activation_bits,
        inputs: WDRQ_INPUTS as u32,
        hidden: WDRQ_HIDDEN as u32,
        outputs: WDRQ_OUTPUTS as u32,
        output_scale: header.scales.output,
        map_lo: [scene.bounds.lo.x, scene.bounds.lo.y],
        map_hi: [scene.bounds.hi.x, scene.bounds.hi.y],
        goal: [scene.goal.center.x, scene.goal.center.y],
        goal_radius: scene.goal.radius,
        obstacles: scene.obstacles.len() as u32,
        can_classify: u32::from(policy.can_classify()),
    };
    // SAFETY: forwarded caller contract.
    unsafe { put(info, value) }
}

/// Fills `lo` and `hi` with the lowest and highest value [`wdrq_run`] accepts for each state
/// coordinate (the map box widened by half its size on every side). Kept apart from
/// [`wdrq_model_info`], which reads no floats, so an integer-only image links no float code.
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `lo` and `hi` are null or writable
/// for [`WDRQ_INPUTS`] floats (any alignment).
#[no_mangle]
pub unsafe extern "C" fn wdrq_state_range(
    model: *const WdrqModel,
    lo: *mut f32,
    hi: *mut f32,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let policy = status_of!(unsafe { policy(model) });
    if lo.is_null() || hi.is_null() {
        return WDRQ_NULL_POINTER;
    }
    let (l, h) = policy.state_range();
    // SAFETY: both non-null and writable for `WDRQ_INPUTS` floats (the caller's contract).
    unsafe {
        put(lo.cast::<[f32; WDRQ_INPUTS]>(), l);
        put(hi.cast::<[f32; WDRQ_INPUTS]>(), h)
    }
}

/// Answers one state in metres, as the wdrq server does: `flags` are `WDRQ_TERMINAL` and
/// `WDRQ_AUTO_TERMINAL`; a refused state returns codes 1 to 5 and leaves `out` unwritten.
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `state` is null or readable for
/// [`WDRQ_INPUTS`] floats (any alignment); `out` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn wdrq_run(
    model: *const WdrqModel,
    state: *const f32,
    flags: u32,
    out: *mut WdrqResult,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let (policy, s) = status_of!(unsafe { float_call(model, state, out) });
    match policy.answer(&s, flags) {
        // SAFETY: forwarded caller contract.
        Ok(reply) => unsafe { put(out, result(reply.answer, reply.integers, reply.flags)) },
        Err(refusal) => status::of_refusal(refusal),
    }
}

/// Runs the network on a state in metres with no checks on the state (the firmware's and the
/// trainer's evaluator's call): no range check, no terminal handling, so a non-finite state
/// gives non-finite Q-values rather than an error. `wdrq_run` is the checked query.
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `state` is null or readable for
/// [`WDRQ_INPUTS`] floats (any alignment); `out` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn wdrq_q_values(
    model: *const WdrqModel,
    state: *const f32,
    out: *mut WdrqResult,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let (policy, s) = status_of!(unsafe { float_call(model, state, out) });
    let (answer, integers) = policy.network().answer_with_integers(&s, false);
    // SAFETY: forwarded caller contract.
    unsafe { put(out, result(answer, integers, 0)) }
}

/// The policy and the state of a call on a float state, after the pointer checks.
///
/// # Safety
/// As [`wdrq_run`]'s arguments.
unsafe fn float_call<'a, T>(
    model: *const WdrqModel,
    state: *const f32,
    out: *mut T,
) -> Result<(&'a Policy<'static>, [f32; WDRQ_INPUTS]), WdrqStatus> {
    // SAFETY: forwarded caller contract.
    let policy = unsafe { policy(model) }?;
    if state.is_null() || out.is_null() {
        return Err(WDRQ_NULL_POINTER);
    }
    // SAFETY: non-null and readable for `WDRQ_INPUTS` floats (the caller's contract).
    Ok((policy, unsafe {
        state.cast::<[f32; WDRQ_INPUTS]>().read_unaligned()
    }))
}

/// The C struct of an answer.
fn result(answer: Answer, integers: Option<[i32; WDRQ_OUTPUTS]>, flags: u32) -> WdrqResult {
    WdrqResult {
        q: answer.q,
        q_int: integers.unwrap_or([0; WDRQ_OUTPUTS]),
        action: answer.action as u32,
        clamps: answer.clamps,
        flags,
        integer: u32::from(integers.is_some()),
    }
}

/// Runs an integer network on a Q16.16 state (`round(metres * 65536)`) without floating
/// point, as the integer firmware does; `flags` may hold `WDRQ_TERMINAL` only (classification
/// needs float geometry: `WDRQ_AUTO_TERMINAL` returns `WDRQ_UNSUPPORTED`). Every Q16.16 state
/// is accepted: out-of-range inputs are clamped and counted in `clamps`.
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `state_q16` is null or readable for
/// [`WDRQ_INPUTS`] `int32_t` (any alignment); `out` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn wdrq_run_q16(
    model: *const WdrqModel,
    state_q16: *const i32,
    flags: u32,
    out: *mut WdrqIntResult,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let policy = status_of!(unsafe { policy(model) });
    if state_q16.is_null() || out.is_null() {
        return WDRQ_NULL_POINTER;
    }
    if flags & !query::KNOWN_FLAGS != 0 {
        return WDRQ_BAD_FLAGS;
    }
    if flags & query::AUTO_TERMINAL != 0 {
        return WDRQ_UNSUPPORTED;
    }
    // SAFETY: non-null and readable for `WDRQ_INPUTS` integers (the caller's contract).
    let s = unsafe { state_q16.cast::<[i32; WDRQ_INPUTS]>().read_unaligned() };
    let terminal = flags & query::TERMINAL != 0;
    let Some(int) = policy.network().integer_answer(&s, terminal) else {
        return WDRQ_NOT_INTEGER;
    };
    let value = WdrqIntResult {
        q: int.q,
        action: int.action as u32,
        clamps: int.clamps,
        flags: if terminal { WDRQ_REPLY_TERMINAL } else { 0 },
    };
    // SAFETY: forwarded caller contract.
    unsafe { put(out, value) }
}

/// Classifies the position `(x, y)` in the model's training scene: `WDRQ_REGION_*` into
/// `region` (a non-finite position is a collision).
///
/// # Safety
/// `model` is null or points to a readable [`WdrqModel`]; `region` is null or writable.
#[no_mangle]
pub unsafe extern "C" fn wdrq_classify(
    model: *const WdrqModel,
    x: f32,
    y: f32,
    region: *mut u32,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let policy = status_of!(unsafe { policy(model) });
    let Some(scene) = policy.scene() else {
        return WDRQ_UNSUPPORTED;
    };
    let value = match scene.classify(&Point::new(x, y)) {
        Region::Free => WDRQ_REGION_FREE,
        Region::Goal => WDRQ_REGION_GOAL,
        Region::Collision => WDRQ_REGION_COLLISION,
    };
    // SAFETY: forwarded caller contract.
    unsafe { put(region, value) }
}

/// The static, NUL-terminated message of a status code (`"unknown status"` for codes this
/// version does not define); never null.
#[no_mangle]
pub extern "C" fn wdrq_status_message(code: WdrqStatus) -> *const c_char {
    status::message(code).as_ptr()
}

/// Writes `value` as Rust prints it (the shortest decimal that reads back as the same float,
/// the form of the firmware's golden lines) into `buf`, `snprintf`-style: NUL-terminated,
/// truncated to `len - 1` bytes, and returns the full length without the NUL. `buf` may be
/// null when `len` is 0, to ask for the length.
///
/// # Safety
/// `buf` is null or writable for `len` bytes.
#[no_mangle]
pub unsafe extern "C" fn wdrq_format_f32(value: f32, buf: *mut c_char, len: usize) -> usize {
    let buf: &mut [u8] = if buf.is_null() {
        &mut []
    } else {
        // SAFETY: non-null and writable for `len` bytes (the caller's contract).
        unsafe { core::slice::from_raw_parts_mut(buf.cast::<u8>(), len) }
    };
    write_into(buf, format_args!("{value}"))
}

#[cfg(test)]
mod tests {
    use super::*;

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
