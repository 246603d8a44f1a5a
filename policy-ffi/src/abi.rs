//! The `extern "C"` functions.
//!
//! Their docs are the C header's (cbindgen copies them), so they are written for a C reader:
//! each states its preconditions on pointers, lengths and alignment in a `Preconditions:`
//! paragraph rather than a rustdoc `# Safety` section.
#![allow(clippy::missing_safety_doc)]

use core::ffi::c_char;
use core::mem::align_of;
use core::ptr;

use policy_core::header::Quantization;
use policy_core::model::{ModelError, ModelView};
use policy_core::network::Answer;
use policy_core::query::{self, Policy};
use policy_core::scene::{Point, Region};

use crate::status::{self, *};
use crate::text::{copy_into, write_into};
use crate::types::*;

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

/// Validates a model file and stores its validated view in the caller's storage.
///
/// Reads the whole file (envelope, payload, CRC-32) from the `len` bytes at `bytes` and checks
/// everything: the checksum, the shapes, the weight format and every header field. On success
/// `*model` holds the view and later calls read the weights from `bytes` in place (nothing is
/// copied). On failure `*model` is marked uninitialised (even if it held a model before), the
/// status names the reason, and when `detail` is not NULL a NUL-terminated message with the
/// specifics (field, sizes, CRCs) is written to it, truncated to `detail_len - 1` chars.
///
/// Preconditions: `model` is NULL or points to a writable `WdrqModel` (8-byte aligned, else
/// `WDRQ_MISALIGNED`). `bytes` is NULL or points to `len` readable bytes, which must stay valid
/// and unchanged as long as `*model`, or any copy of it, is used. The parameter is
/// `const uint8_t *`: a model held in a `char` array needs a cast, `(const uint8_t *)buf`,
/// else the call draws `-Wpointer-sign` (part of `-Wall` and `-pedantic`; an error with
/// `-Werror`). `detail` is NULL or points to `detail_len` writable chars.
///
/// Returns `WDRQ_OK`, `WDRQ_NULL_POINTER` (`model` or `bytes` NULL), `WDRQ_MISALIGNED`, or a
/// `WDRQ_MODEL_*` code naming why the file was refused.
///
/// Thread safety: writes `*model`, so no other call may use the same storage while it runs
/// (initialise once, before the threads that run the model start). Inits of different storages
/// may run at the same time.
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

/// Like `wdrq_model_init`, for a model that was fully validated before it was put in flash
/// (`wdrq export --format c` validates the file it converts).
///
/// Checks the envelope, the CRC-32 and the structure (shapes, weight format, integer layers)
/// but not the header's float fields (scene, reward, dynamics, f32 weight ranges), so the header
/// validation and, on an FPU-less core, its soft-float routines are not linked. A damaged copy
/// is still refused (CRC); a header the host never checked can make `wdrq_run` refuse states,
/// never misbehave.
///
/// Preconditions, return values and thread safety: as `wdrq_model_init`.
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

/// Fills `*info` with the model's format, sizes and training scene (the accepted state range
/// is `wdrq_state_range`'s).
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `info` is NULL or points
/// to a writable `WdrqInfo` (any alignment).
///
/// Returns `WDRQ_OK`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model`; any number of threads may call it, and the other
/// read-only functions, on one initialised model at the same time.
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

/// Fills `lo` and `hi` with the lowest and highest value `wdrq_run` accepts for each of the
/// `WDRQ_INPUTS` state coordinates (the map box widened by half its size on every side).
///
/// Kept apart from `wdrq_model_info`, which reads no floats, so an integer-only image links no
/// float code.
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `lo` and `hi` are NULL
/// or each point to `WDRQ_INPUTS` writable floats (any alignment).
///
/// Returns `WDRQ_OK`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model` (as `wdrq_model_info`).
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

/// Answers one state in metres as the wdrq server does: the checked query.
///
/// The state must be finite and within `wdrq_state_range`. `flags` may hold `WDRQ_TERMINAL`
/// (the caller says the state is terminal: the action is `WDRQ_NULL_ACTION`) and
/// `WDRQ_AUTO_TERMINAL` (the state is classified as `wdrq_classify_state` does; a goal or
/// collision region is terminal and named in `out->flags`).
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state` is NULL or points
/// to `WDRQ_INPUTS` readable floats (any alignment): robot, goal, obstacle 1, obstacle 2, `x`
/// then `y` each; `out` is NULL or points to a writable `WdrqResult` (any alignment).
///
/// Returns `WDRQ_OK` with `*out` written, or leaves `*out` unwritten and returns one of the
/// server's refusals (`WDRQ_NON_FINITE_STATE` for a NaN or infinite coordinate,
/// `WDRQ_STATE_OUT_OF_RANGE`, `WDRQ_BAD_FLAGS`, `WDRQ_UNSUPPORTED` when `WDRQ_AUTO_TERMINAL` is
/// set and the model cannot classify, `WDRQ_NON_FINITE_OUTPUT`) or `WDRQ_NULL_POINTER`,
/// `WDRQ_MISALIGNED`, `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model`; any number of threads may run one initialised model at
/// the same time, each with its own `state` and `out`, and get the answers a single thread
/// gets.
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

/// Runs the network on a state in metres without checking the state (the firmware's and the
/// trainer's evaluator's call).
///
/// No finiteness check, no range check, no terminal handling: the action is the best of the
/// eight moves and `out->flags` is 0. For an integer model the state is first converted to
/// Q16.16 (`round(metres * 65536)`, saturated to the `int32_t` range, NaN read as 0), so the
/// answer is `wdrq_run_q16`'s on that state, out-of-range inputs clamped and counted in
/// `out->clamps`. A NaN or infinite coordinate is therefore no error and never undefined
/// behaviour, but what comes out does not mean anything: for an integer model it is the answer
/// for the converted state above; for a float model the Q-values are unspecified (they are
/// often finite, since the hidden layers' ReLU turns NaN into 0, and may be infinite or NaN).
/// Check with `wdrq_run`, which refuses such a state with `WDRQ_NON_FINITE_STATE`, when the
/// state may not be finite.
///
/// Preconditions: as `wdrq_run`.
///
/// Returns `WDRQ_OK` with `*out` written, whatever the state holds, or `WDRQ_NULL_POINTER`,
/// `WDRQ_MISALIGNED`, `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model` (as `wdrq_run`).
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
/// point, as the integer firmware does.
///
/// `flags` may hold `WDRQ_TERMINAL` only (classification needs float geometry:
/// `WDRQ_AUTO_TERMINAL` returns `WDRQ_UNSUPPORTED`). Every Q16.16 state is accepted: inputs out
/// of the network's range are clamped and counted in `out->clamps`.
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state_q16` is NULL or
/// points to `WDRQ_INPUTS` readable `int32_t` (any alignment); `out` is NULL or points to a
/// writable `WdrqIntResult` (any alignment).
///
/// Returns `WDRQ_OK` with `*out` written, or `WDRQ_NOT_INTEGER` (a float model),
/// `WDRQ_BAD_FLAGS`, `WDRQ_UNSUPPORTED`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED`,
/// `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model` (as `wdrq_run`).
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

/// Classifies the position `(x, y)` in the model's training scene: the goal and obstacles
/// where they were in training, not where a state puts them.
///
/// Writes a `WDRQ_REGION_*` code to `*region` (a non-finite position is a collision). This is
/// not the rule of `WDRQ_AUTO_TERMINAL`, which moves the scene's shapes to the goal and obstacle
/// centres in the state: with the robot on an obstacle the state moved, `wdrq_run` says
/// collision and this function may say free. Use `wdrq_classify_state` for the region
/// `wdrq_run` acts on.
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `region` is NULL or
/// points to a writable `uint32_t` (any alignment).
///
/// Returns `WDRQ_OK`, `WDRQ_UNSUPPORTED` (the training scene does not have two obstacles),
/// `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
///
/// Thread safety: only reads `*model` (as `wdrq_run`).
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
    // SAFETY: forwarded caller contract.
    unsafe { put(region, region_code(scene.classify(&Point::new(x, y)))) }
}

/// Classifies a state as `WDRQ_AUTO_TERMINAL` does in `wdrq_run`: the training scene's shapes
/// (map, goal radius, obstacle shapes) moved to the goal and obstacle centres the state
/// carries, and the robot position tested against them.
///
/// Writes a `WDRQ_REGION_*` code to `*region`. It runs no network, but checks the state as
/// `wdrq_run` does before it runs one, so for every state either both return the same
/// refusal, or this returns `WDRQ_OK` and `wdrq_run(model, state, WDRQ_AUTO_TERMINAL, &r)`
/// answers with `r.flags` naming this region (`WDRQ_REPLY_GOAL` for `WDRQ_REGION_GOAL`,
/// `WDRQ_REPLY_COLLISION` for `WDRQ_REGION_COLLISION`, neither for `WDRQ_REGION_FREE`) or
/// refuses the network's output with `WDRQ_NON_FINITE_OUTPUT`.
///
/// Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state` is NULL or points
/// to `WDRQ_INPUTS` readable floats (any alignment); `region` is NULL or points to a writable
/// `uint32_t` (any alignment).
///
/// Returns `WDRQ_OK`, `WDRQ_NON_FINITE_STATE`, `WDRQ_STATE_OUT_OF_RANGE`, `WDRQ_UNSUPPORTED`
/// (the training scene does not have two obstacles), `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or
/// `WDRQ_NOT_INITIALISED`; `*region` is written only with `WDRQ_OK`.
///
/// Thread safety: only reads `*model` (as `wdrq_run`).
#[no_mangle]
pub unsafe extern "C" fn wdrq_classify_state(
    model: *const WdrqModel,
    state: *const f32,
    region: *mut u32,
) -> WdrqStatus {
    // SAFETY: forwarded caller contract.
    let (policy, s) = status_of!(unsafe { float_call(model, state, region) });
    match policy.classify_state(&s) {
        // SAFETY: forwarded caller contract.
        Ok(r) => unsafe { put(region, region_code(r)) },
        Err(refusal) => status::of_refusal(refusal),
    }
}

/// The `WDRQ_REGION_*` code of a region.
fn region_code(region: Region) -> u32 {
    match region {
        Region::Free => WDRQ_REGION_FREE,
        Region::Goal => WDRQ_REGION_GOAL,
        Region::Collision => WDRQ_REGION_COLLISION,
    }
}

/// The message of a status code: a static, NUL-terminated string, valid for the whole
/// program and never NULL (`"unknown status"` for codes this version does not define).
///
/// Thread safety: reads nothing but its argument; callable from any thread at any time.
#[no_mangle]
pub extern "C" fn wdrq_status_message(code: WdrqStatus) -> *const c_char {
    status::message(code).as_ptr()
}

/// Writes `value` as Rust prints it (the shortest decimal that reads back as the same float,
/// the form of the firmware's golden lines) into `buf`, `snprintf`-style.
///
/// The text is NUL-terminated and truncated to `len - 1` chars; the return value is the full
/// length without the NUL, so a return value of `len` or more means the text was cut. `buf`
/// may be NULL when `len` is 0, to ask for the length.
///
/// Preconditions: `buf` is NULL or points to `len` writable chars.
///
/// Thread safety: touches nothing but its arguments; callable from any thread at any time.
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
