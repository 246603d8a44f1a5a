/* wdrq: C interface to policy-core (validate a model file, run the 8-150-150-9 network,
 * classify positions). Generated from policy-ffi by cbindgen: do not edit; regenerate with
 * `WDRQ_BLESS=1 cargo test -p policy-ffi --test header`. C99, usable from C++. */

#ifndef WDRQ_H
#define WDRQ_H

#include <stddef.h>
#include <stdint.h>

// Inputs of the network: robot, goal and two obstacle centres, `(x, y)` each, in metres.
#define WDRQ_INPUTS 8

// Units of each hidden layer.
#define WDRQ_HIDDEN 150

// Outputs of the network: one Q-value per action (eight moves, then the null action).
#define WDRQ_OUTPUTS 9

// The null action (taken in terminal states).
#define WDRQ_NULL_ACTION 8

// Query flag: the caller states that the robot is in a terminal state (null action).
#define WDRQ_TERMINAL 1

// Query flag: classify terminal states from the state and the model's scene.
#define WDRQ_AUTO_TERMINAL 2

// Result flag: the state was treated as terminal.
#define WDRQ_REPLY_TERMINAL 1

// Result flag: the robot position was classified as inside the goal.
#define WDRQ_REPLY_GOAL 2

// Result flag: the robot position was classified as a collision (or off the map).
#define WDRQ_REPLY_COLLISION 4

// Weight format: f32.
#define WDRQ_FORMAT_F32 0

// Weight format: int16 weights and activations.
#define WDRQ_FORMAT_I16 1

// Weight format: int8 weights and activations.
#define WDRQ_FORMAT_I8 2

// Weight format: int8 weights, int16 activations.
#define WDRQ_FORMAT_I8A16 3

// Weight format: int8 hidden layers, int16 output layer.
#define WDRQ_FORMAT_I8O16 4

// Weight format: int8 hidden layers with int16 activations, int16 output layer.
#define WDRQ_FORMAT_I8A16O16 5

// Region: free space, the only non-terminal region.
#define WDRQ_REGION_FREE 0

// Region: inside the goal disk.
#define WDRQ_REGION_GOAL 1

// Region: inside an obstacle or outside the map.
#define WDRQ_REGION_COLLISION 2

// 64-bit words of a [`WdrqModel`]: room for the validated view on every supported target.
#define WDRQ_MODEL_WORDS 384

// A status code; [`WDRQ_OK`] or one of the `WDRQ_*` errors.
typedef int32_t WdrqStatus;

// Storage for one validated model, provided by the caller (static, stack or heap) and
// filled by [`wdrq_model_init`]. Opaque; it borrows the model bytes, not itself, so a copy of
// an initialised storage is an initialised storage. Its `uint64_t` words give it the
// 8-byte alignment the library checks.
typedef struct {
  // Opaque: written by [`wdrq_model_init`] only.
  uint64_t storage[WDRQ_MODEL_WORDS];
} WdrqModel;

// A model's format, sizes and scene.
typedef struct {
  // Payload CRC-32 (the id the server and the firmware print).
  uint32_t model_id;
  // One of the `WDRQ_FORMAT_*` codes.
  uint32_t format;
  // The format's name (`"f32"`, `"i16"`, `"i8"`, `"i8a16"`, `"i8o16"`, `"i8a16o16"`).
  const char *format_name;
  // Bits of the hidden activations (32 for f32, 16 for i16, 8 or 16 for the int8 family).
  uint32_t activation_bits;
  // [`WDRQ_INPUTS`].
  uint32_t inputs;
  // [`WDRQ_HIDDEN`].
  uint32_t hidden;
  // [`WDRQ_OUTPUTS`].
  uint32_t outputs;
  // Q-value of one output integer of an integer network (Q = integer x scale).
  float output_scale;
  // Lower corner of the training map, metres.
  float map_lo[2];
  // Upper corner of the training map, metres.
  float map_hi[2];
  // Centre of the training goal, metres.
  float goal[2];
  // Radius of the goal disk, metres.
  float goal_radius;
  // Obstacles of the training scene.
  uint32_t obstacles;
  // 1 when [`WDRQ_AUTO_TERMINAL`] and [`wdrq_classify`] work (two obstacles), else 0.
  uint32_t can_classify;
} WdrqInfo;

// The answer for one float state.
typedef struct {
  // Q-values in the model's units.
  float q[WDRQ_OUTPUTS];
  // An integer network's own outputs (`q / output_scale`); zeros for f32.
  int32_t q_int[WDRQ_OUTPUTS];
  // The greedy action (integer argmax for integer networks); [`WDRQ_NULL_ACTION`] when
  // terminal.
  uint32_t action;
  // Values the integer inference clamped (inputs, activations, outputs); 0 for f32.
  uint32_t clamps;
  // `WDRQ_REPLY_*` flags.
  uint32_t flags;
  // 1 when `q_int` holds an integer network's outputs, else 0.
  uint32_t integer;
} WdrqResult;

// The answer of an integer network for one Q16.16 state.
typedef struct {
  // The network's output integers (Q-value = integer x `WdrqInfo::output_scale`).
  int32_t q[WDRQ_OUTPUTS];
  // The greedy action over the integers; [`WDRQ_NULL_ACTION`] when terminal.
  uint32_t action;
  // Values the inference clamped.
  uint32_t clamps;
  // [`WDRQ_REPLY_TERMINAL`] when the state was treated as terminal.
  uint32_t flags;
} WdrqIntResult;

// Success.
#define WDRQ_OK 0

// A state value is NaN or infinite.
#define WDRQ_NON_FINITE_STATE 1

// A state value lies outside the range the model accepts (`wdrq_state_range`).
#define WDRQ_STATE_OUT_OF_RANGE 2

// Unknown query flags are set.
#define WDRQ_BAD_FLAGS 3

// Terminal classification was asked for, but the model's scene cannot classify states.
#define WDRQ_UNSUPPORTED 4

// The network's Q-values for this state are not finite.
#define WDRQ_NON_FINITE_OUTPUT 5

// A required pointer is null.
#define WDRQ_NULL_POINTER 16

// The model storage does not hold a model that `wdrq_model_init` accepted.
#define WDRQ_NOT_INITIALISED 18

// The model storage is not aligned to 8 bytes.
#define WDRQ_MISALIGNED 19

// An integer-only call was made on a float model.
#define WDRQ_NOT_INTEGER 20

// The model file ends before its envelope says it should.
#define WDRQ_MODEL_TRUNCATED 32

// The bytes are not a wdrq model file (bad magic number).
#define WDRQ_MODEL_BAD_MAGIC 33

// The file's format version is not one this build reads.
#define WDRQ_MODEL_UNSUPPORTED_VERSION 34

// An integer model in a layout this build no longer reads.
#define WDRQ_MODEL_OBSOLETE_LAYOUT 35

// Bytes follow the checksum.
#define WDRQ_MODEL_TRAILING_BYTES 36

// The payload does not match its CRC-32 (a flipped bit or a damaged copy).
#define WDRQ_MODEL_CHECKSUM_MISMATCH 37

// The checksum matched but the payload is not a valid model body.
#define WDRQ_MODEL_MALFORMED 38

// A dimension differs from the paper network's (8-150-150-9) or from the file's own.
#define WDRQ_MODEL_SHAPE_MISMATCH 39

// The weights are in another format than the one required.
#define WDRQ_MODEL_WRONG_FORMAT 40

// An input normalisation value is NaN, infinite or a zero scale.
#define WDRQ_MODEL_BAD_NORMALISATION 41

// The header's scene is invalid.
#define WDRQ_MODEL_BAD_SCENE 42

// The header's reward constants are invalid.
#define WDRQ_MODEL_BAD_REWARD 43

// The header's dynamics are invalid.
#define WDRQ_MODEL_BAD_DYNAMICS 44

// The header's training record is out of range.
#define WDRQ_MODEL_BAD_TRAINING 45

// A float weight or bias is not finite or too large.
#define WDRQ_MODEL_WEIGHT_OUT_OF_RANGE 46

// A float layer is invalid.
#define WDRQ_MODEL_BAD_FLOAT_LAYER 47

// An integer layer is invalid (lengths, shifts, multipliers, exponents, overflow bound).
#define WDRQ_MODEL_BAD_INTEGER_LAYER 48

// The model is invalid for a reason this version has no code for.
#define WDRQ_MODEL_INVALID 49

// The model's weight format is valid but not built into this library (its `format-*`
// feature was off when the library was built).
#define WDRQ_MODEL_FORMAT_NOT_BUILT 50

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

// Validates the model file `bytes[0..len]` and stores its validated view in `model`.
//
// On failure the storage is marked uninitialised, the status names the reason, and when
// `detail` is non-null up to `detail_len` bytes of a NUL-terminated message with the
// specifics (field, sizes, CRCs) are written to it.
//
// # Safety
// `model` is null or valid for writes of a [`WdrqModel`]; `bytes` is null or valid for reads
// of `len` bytes that stay valid and unchanged while `model` is used; `detail` is null or
// valid for writes of `detail_len` bytes.
WdrqStatus wdrq_model_init(WdrqModel *model,
                           const uint8_t *bytes,
                           size_t len,
                           char *detail,
                           size_t detail_len);

// [`wdrq_model_init`] for a model that was fully validated before it was put in flash
// (`wdrq export --format c` validates the file it converts): checks the envelope, the CRC-32
// and the structure (shapes, weight format, integer layers) but not the header's float fields
// (scene, reward, dynamics, f32 weight ranges), so the header validation and, on an FPU-less
// core, its soft-float routines are not linked. A damaged copy is still refused (CRC); a
// header the host never checked can make `wdrq_run` refuse states, never misbehave.
//
// # Safety
// As [`wdrq_model_init`].
WdrqStatus wdrq_model_init_trusted(WdrqModel *model,
                                   const uint8_t *bytes,
                                   size_t len,
                                   char *detail,
                                   size_t detail_len);

// Fills `info` with the model's format, sizes and scene (the accepted state range is
// [`wdrq_state_range`]'s).
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `info` is null or writable.
WdrqStatus wdrq_model_info(const WdrqModel *model, WdrqInfo *info);

// Fills `lo` and `hi` with the lowest and highest value [`wdrq_run`] accepts for each state
// coordinate (the map box widened by half its size on every side). Kept apart from
// [`wdrq_model_info`], which reads no floats, so an integer-only image links no float code.
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `lo` and `hi` are null or writable
// for [`WDRQ_INPUTS`] floats (any alignment).
WdrqStatus wdrq_state_range(const WdrqModel *model, float *lo, float *hi);

// Answers one state in metres, as the wdrq server does: `flags` are `WDRQ_TERMINAL` and
// `WDRQ_AUTO_TERMINAL`; a refused state returns codes 1 to 5 and leaves `out` unwritten.
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `state` is null or readable for
// [`WDRQ_INPUTS`] floats (any alignment); `out` is null or writable.
WdrqStatus wdrq_run(const WdrqModel *model, const float *state, uint32_t flags, WdrqResult *out);

// Runs the network on a state in metres with no checks on the state (the firmware's and the
// trainer's evaluator's call): no range check, no terminal handling, so a non-finite state
// gives non-finite Q-values rather than an error. `wdrq_run` is the checked query.
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `state` is null or readable for
// [`WDRQ_INPUTS`] floats (any alignment); `out` is null or writable.
WdrqStatus wdrq_q_values(const WdrqModel *model, const float *state, WdrqResult *out);

// Runs an integer network on a Q16.16 state (`round(metres * 65536)`) without floating
// point, as the integer firmware does; `flags` may hold `WDRQ_TERMINAL` only (classification
// needs float geometry: `WDRQ_AUTO_TERMINAL` returns `WDRQ_UNSUPPORTED`). Every Q16.16 state
// is accepted: out-of-range inputs are clamped and counted in `clamps`.
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `state_q16` is null or readable for
// [`WDRQ_INPUTS`] `int32_t` (any alignment); `out` is null or writable.
WdrqStatus wdrq_run_q16(const WdrqModel *model,
                        const int32_t *state_q16,
                        uint32_t flags,
                        WdrqIntResult *out);

// Classifies the position `(x, y)` in the model's training scene: `WDRQ_REGION_*` into
// `region` (a non-finite position is a collision).
//
// # Safety
// `model` is null or points to a readable [`WdrqModel`]; `region` is null or writable.
WdrqStatus wdrq_classify(const WdrqModel *model, float x, float y, uint32_t *region);

// The static, NUL-terminated message of a status code (`"unknown status"` for codes this
// version does not define); never null.
const char *wdrq_status_message(WdrqStatus code);

// Writes `value` as Rust prints it (the shortest decimal that reads back as the same float,
// the form of the firmware's golden lines) into `buf`, `snprintf`-style: NUL-terminated,
// truncated to `len - 1` bytes, and returns the full length without the NUL. `buf` may be
// null when `len` is 0, to ask for the length.
//
// # Safety
// `buf` is null or writable for `len` bytes.
size_t wdrq_format_f32(float value, char *buf, size_t len);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* WDRQ_H */
