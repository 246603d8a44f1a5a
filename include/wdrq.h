/* wdrq: C interface to policy-core (validate a model file, run the 8-150-150-9 network,
 * classify positions). Generated from policy-ffi by cbindgen: do not edit; regenerate with
 * `WDRQ_BLESS=1 cargo test -p policy-ffi --test header`. C99, usable from C++.
 *
 * Use: wdrq_model_init once per model (it validates the file and fills a WdrqModel), then
 * wdrq_run (or wdrq_run_q16, wdrq_q_values) as often as needed.
 *
 * Pointers: a NULL pointer argument is an error code (WDRQ_NULL_POINTER), never undefined
 * behaviour; a non-NULL one must point to the memory its function names. States and results
 * may have any alignment; a WdrqModel must be 8-byte aligned (its uint64_t words give it
 * that). The model file is passed as `const uint8_t *`: cast a `char` array,
 * `(const uint8_t *)buf`, since a `char *` draws -Wpointer-sign (in -Wall and -pedantic; an
 * error with -Werror) and does not convert at all in C++.
 * The library keeps a pointer to those bytes: they must stay valid and unchanged while the
 * WdrqModel initialised from them, or a copy of it, is used. The library allocates nothing.
 *
 * Thread safety: every function is reentrant (it works on its arguments, never on shared
 * state that another call could change). After wdrq_model_init (or wdrq_model_init_trusted)
 * returned WDRQ_OK, a WdrqModel is only read: any number of threads may call wdrq_run,
 * wdrq_q_values, wdrq_run_q16, wdrq_classify, wdrq_classify_state, wdrq_model_info and
 * wdrq_state_range on it at the same time, without a lock, and get the answers one thread
 * gets. The two init functions write
 * the WdrqModel: none of these calls may run on the same storage while an init does
 * (initialise before the threads start, or hold a lock); inits of different storages do not
 * interfere. wdrq_status_message and wdrq_format_f32 touch nothing but their arguments. */

#ifndef WDRQ_H
#define WDRQ_H

#include <stddef.h>
#include <stdint.h>

/**
 * Inputs of the network: robot, goal and two obstacle centres, `(x, y)` each, in metres.
 */
#define WDRQ_INPUTS 8

/**
 * Units of each hidden layer.
 */
#define WDRQ_HIDDEN 150

/**
 * Outputs of the network: one Q-value per action (eight moves, then the null action).
 */
#define WDRQ_OUTPUTS 9

/**
 * The null action (taken in terminal states).
 */
#define WDRQ_NULL_ACTION 8

/**
 * Query flag of `wdrq_run`: the caller states that the robot is in a terminal state (the
 * answer is the null action).
 */
#define WDRQ_TERMINAL 1

/**
 * Query flag of `wdrq_run`: classify the state as `wdrq_classify_state` does (the training
 * scene's shapes at the goal and obstacle centres the state carries) and treat the goal and
 * collision regions as terminal.
 */
#define WDRQ_AUTO_TERMINAL 2

/**
 * Result flag: the state was treated as terminal.
 */
#define WDRQ_REPLY_TERMINAL 1

/**
 * Result flag: the robot position was classified as inside the goal.
 */
#define WDRQ_REPLY_GOAL 2

/**
 * Result flag: the robot position was classified as a collision (or off the map).
 */
#define WDRQ_REPLY_COLLISION 4

/**
 * Weight format: f32.
 */
#define WDRQ_FORMAT_F32 0

/**
 * Weight format: int16 weights and activations.
 */
#define WDRQ_FORMAT_I16 1

/**
 * Weight format: int8 weights and activations.
 */
#define WDRQ_FORMAT_I8 2

/**
 * Weight format: int8 weights, int16 activations.
 */
#define WDRQ_FORMAT_I8A16 3

/**
 * Weight format: int8 hidden layers, int16 output layer.
 */
#define WDRQ_FORMAT_I8O16 4

/**
 * Weight format: int8 hidden layers with int16 activations, int16 output layer.
 */
#define WDRQ_FORMAT_I8A16O16 5

/**
 * The longest format name in `WdrqInfo.format_name`, in chars, without the terminating NUL
 * (`"i8a16o16"`): a buffer of `WDRQ_FORMAT_NAME_MAX + 1` chars holds any of them.
 */
#define WDRQ_FORMAT_NAME_MAX 8

/**
 * Region: free space, the only non-terminal region.
 */
#define WDRQ_REGION_FREE 0

/**
 * Region: inside the goal disk.
 */
#define WDRQ_REGION_GOAL 1

/**
 * Region: inside an obstacle or outside the map.
 */
#define WDRQ_REGION_COLLISION 2

/**
 * Number of 64-bit words in a `WdrqModel`: room for the validated view on every supported
 * target.
 */
#define WDRQ_MODEL_WORDS 384

/**
 * A status code: `WDRQ_OK` (0) or one of the `WDRQ_*` errors below; `wdrq_status_message`
 * gives its text.
 */
typedef int32_t WdrqStatus;

/**
 * Storage for one validated model, provided by the caller (static, automatic or allocated)
 * and filled by `wdrq_model_init`.
 *
 * Opaque: only the init functions write it. It refers to the model bytes, not to itself, so
 * a byte copy of an initialised storage (`memcpy`, struct assignment) is an initialised
 * storage of the same model. Its `uint64_t` words give it the 8-byte alignment the library
 * requires; a storage at another address (inside a byte buffer, say) is refused with
 * `WDRQ_MISALIGNED`.
 */
typedef struct {
  /**
   * Opaque: written by `wdrq_model_init` and `wdrq_model_init_trusted` only.
   */
  uint64_t storage[WDRQ_MODEL_WORDS];
} WdrqModel;

/**
 * A model's format, sizes and training scene, filled by `wdrq_model_info`.
 */
typedef struct {
  /**
   * Payload CRC-32 (the id the server and the firmware print).
   */
  uint32_t model_id;
  /**
   * One of the `WDRQ_FORMAT_*` codes.
   */
  uint32_t format;
  /**
   * The format's name: `"f32"`, `"i16"`, `"i8"`, `"i8a16"`, `"i8o16"` or `"i8a16o16"`. A
   * static, NUL-terminated string of at most `WDRQ_FORMAT_NAME_MAX` chars: it stays valid
   * for the whole program, also after the storage is reused or the model bytes are freed.
   */
  const char *format_name;
  /**
   * Bits of the hidden activations (32 for f32, 16 for i16, 8 or 16 for the int8 family).
   */
  uint32_t activation_bits;
  /**
   * `WDRQ_INPUTS`.
   */
  uint32_t inputs;
  /**
   * `WDRQ_HIDDEN`.
   */
  uint32_t hidden;
  /**
   * `WDRQ_OUTPUTS`.
   */
  uint32_t outputs;
  /**
   * Q-value of one output integer of an integer network (Q = integer x `output_scale`).
   */
  float output_scale;
  /**
   * Lower corner of the training map, metres.
   */
  float map_lo[2];
  /**
   * Upper corner of the training map, metres.
   */
  float map_hi[2];
  /**
   * Centre of the training goal, metres.
   */
  float goal[2];
  /**
   * Radius of the goal disk, metres.
   */
  float goal_radius;
  /**
   * Obstacles of the training scene.
   */
  uint32_t obstacles;
  /**
   * 1 when `WDRQ_AUTO_TERMINAL`, `wdrq_classify` and `wdrq_classify_state` work (the
   * training scene has two obstacles), else 0.
   */
  uint32_t can_classify;
} WdrqInfo;

/**
 * The answer for one float state, filled by `wdrq_run` and `wdrq_q_values`.
 */
typedef struct {
  /**
   * Q-values in the model's units.
   */
  float q[WDRQ_OUTPUTS];
  /**
   * An integer network's own outputs (`q` divided by `WdrqInfo.output_scale`); zeros for
   * f32.
   */
  int32_t q_int[WDRQ_OUTPUTS];
  /**
   * The greedy action (integer argmax for integer networks); `WDRQ_NULL_ACTION` when
   * terminal.
   */
  uint32_t action;
  /**
   * Values the integer inference clamped (inputs, activations, outputs); 0 for f32.
   */
  uint32_t clamps;
  /**
   * `WDRQ_REPLY_*` flags.
   */
  uint32_t flags;
  /**
   * 1 when `q_int` holds an integer network's outputs, else 0.
   */
  uint32_t integer;
} WdrqResult;

/**
 * The answer of an integer network for one Q16.16 state, filled by `wdrq_run_q16`.
 */
typedef struct {
  /**
   * The network's output integers (Q-value = integer x `WdrqInfo.output_scale`).
   */
  int32_t q[WDRQ_OUTPUTS];
  /**
   * The greedy action over the integers; `WDRQ_NULL_ACTION` when terminal.
   */
  uint32_t action;
  /**
   * Values the inference clamped.
   */
  uint32_t clamps;
  /**
   * `WDRQ_REPLY_TERMINAL` when the state was treated as terminal.
   */
  uint32_t flags;
} WdrqIntResult;

/**
 * Success.
 */
#define WDRQ_OK 0

/**
 * A state value is NaN or infinite.
 */
#define WDRQ_NON_FINITE_STATE 1

/**
 * A state value lies outside the range the model accepts (see `wdrq_state_range`).
 */
#define WDRQ_STATE_OUT_OF_RANGE 2

/**
 * Unknown query flags are set.
 */
#define WDRQ_BAD_FLAGS 3

/**
 * Terminal classification was asked for, but the model's scene cannot classify states.
 */
#define WDRQ_UNSUPPORTED 4

/**
 * The network's Q-values for this state are not finite.
 */
#define WDRQ_NON_FINITE_OUTPUT 5

/**
 * A required pointer is null.
 */
#define WDRQ_NULL_POINTER 16

/**
 * The model storage does not hold a model that `wdrq_model_init` accepted.
 */
#define WDRQ_NOT_INITIALISED 18

/**
 * The model storage is not aligned to 8 bytes.
 */
#define WDRQ_MISALIGNED 19

/**
 * An integer-only call was made on a float model.
 */
#define WDRQ_NOT_INTEGER 20

/**
 * The model file ends before its envelope says it should.
 */
#define WDRQ_MODEL_TRUNCATED 32

/**
 * The bytes are not a wdrq model file (bad magic number).
 */
#define WDRQ_MODEL_BAD_MAGIC 33

/**
 * The file's format version is not one this build reads.
 */
#define WDRQ_MODEL_UNSUPPORTED_VERSION 34

/**
 * An integer model in a layout this build no longer reads.
 */
#define WDRQ_MODEL_OBSOLETE_LAYOUT 35

/**
 * Bytes follow the checksum.
 */
#define WDRQ_MODEL_TRAILING_BYTES 36

/**
 * The payload does not match its CRC-32 (a flipped bit or a damaged copy).
 */
#define WDRQ_MODEL_CHECKSUM_MISMATCH 37

/**
 * The checksum matched but the payload is not a valid model body.
 */
#define WDRQ_MODEL_MALFORMED 38

/**
 * A dimension differs from the paper network's (8-150-150-9) or from the file's own.
 */
#define WDRQ_MODEL_SHAPE_MISMATCH 39

/**
 * The weights are in another format than the one required.
 */
#define WDRQ_MODEL_WRONG_FORMAT 40

/**
 * An input normalisation value is NaN, infinite or a zero scale, or the normalised input
 * could exceed 1e6 in magnitude over the accepted state range.
 */
#define WDRQ_MODEL_BAD_NORMALISATION 41

/**
 * The header's scene is invalid.
 */
#define WDRQ_MODEL_BAD_SCENE 42

/**
 * The header's reward constants are invalid.
 */
#define WDRQ_MODEL_BAD_REWARD 43

/**
 * The header's dynamics are invalid.
 */
#define WDRQ_MODEL_BAD_DYNAMICS 44

/**
 * The header's training record is out of range.
 */
#define WDRQ_MODEL_BAD_TRAINING 45

/**
 * A float weight or bias is not finite or too large.
 */
#define WDRQ_MODEL_WEIGHT_OUT_OF_RANGE 46

/**
 * A float layer is invalid.
 */
#define WDRQ_MODEL_BAD_FLOAT_LAYER 47

/**
 * An integer layer is invalid (lengths, shifts, multipliers, exponents, overflow bound).
 */
#define WDRQ_MODEL_BAD_INTEGER_LAYER 48

/**
 * The model is invalid for a reason this version has no code for.
 */
#define WDRQ_MODEL_INVALID 49

/**
 * The model's weight format is valid but not built into this library (its `format-*`
 * feature was off when the library was built).
 */
#define WDRQ_MODEL_FORMAT_NOT_BUILT 50

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

/**
 * Validates a model file and stores its validated view in the caller's storage.
 *
 * Reads the whole file (envelope, payload, CRC-32) from the `len` bytes at `bytes` and checks
 * everything: the checksum, the shapes, the weight format and every header field. On success
 * `*model` holds the view and later calls read the weights from `bytes` in place (nothing is
 * copied). On failure `*model` is marked uninitialised (even if it held a model before), the
 * status names the reason, and when `detail` is not NULL a NUL-terminated message with the
 * specifics (field, sizes, CRCs) is written to it, truncated to `detail_len - 1` chars.
 *
 * Preconditions: `model` is NULL or points to a writable `WdrqModel` (8-byte aligned, else
 * `WDRQ_MISALIGNED`). `bytes` is NULL or points to `len` readable bytes, which must stay valid
 * and unchanged as long as `*model`, or any copy of it, is used. The parameter is
 * `const uint8_t *`: a model held in a `char` array needs a cast, `(const uint8_t *)buf`,
 * else the call draws `-Wpointer-sign` (part of `-Wall` and `-pedantic`; an error with
 * `-Werror`). `detail` is NULL or points to `detail_len` writable chars.
 *
 * Returns `WDRQ_OK`, `WDRQ_NULL_POINTER` (`model` or `bytes` NULL), `WDRQ_MISALIGNED`, or a
 * `WDRQ_MODEL_*` code naming why the file was refused.
 *
 * Thread safety: writes `*model`, so no other call may use the same storage while it runs
 * (initialise once, before the threads that run the model start). Inits of different storages
 * may run at the same time.
 */
WdrqStatus wdrq_model_init(WdrqModel *model,
                           const uint8_t *bytes,
                           size_t len,
                           char *detail,
                           size_t detail_len);

/**
 * Like `wdrq_model_init`, for a model that was fully validated before it was put in flash
 * (`wdrq export --format c` validates the file it converts).
 *
 * Checks the envelope, the CRC-32 and the structure (shapes, weight format, integer layers)
 * but not the header's float fields (scene, reward, dynamics, f32 weight ranges), so the header
 * validation and, on an FPU-less core, its soft-float routines are not linked. A damaged copy
 * is still refused (CRC); a header the host never checked can make `wdrq_run` refuse states,
 * never misbehave.
 *
 * Preconditions, return values and thread safety: as `wdrq_model_init`.
 */
WdrqStatus wdrq_model_init_trusted(WdrqModel *model,
                                   const uint8_t *bytes,
                                   size_t len,
                                   char *detail,
                                   size_t detail_len);

/**
 * Fills `*info` with the model's format, sizes and training scene (the accepted state range
 * is `wdrq_state_range`'s).
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `info` is NULL or points
 * to a writable `WdrqInfo` (any alignment).
 *
 * Returns `WDRQ_OK`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model`; any number of threads may call it, and the other
 * read-only functions, on one initialised model at the same time.
 */
WdrqStatus wdrq_model_info(const WdrqModel *model, WdrqInfo *info);

/**
 * Fills `lo` and `hi` with the lowest and highest value `wdrq_run` accepts for each of the
 * `WDRQ_INPUTS` state coordinates (the map box widened by half its size on every side).
 *
 * Kept apart from `wdrq_model_info`, which reads no floats, so an integer-only image links no
 * float code.
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `lo` and `hi` are NULL
 * or each point to `WDRQ_INPUTS` writable floats (any alignment).
 *
 * Returns `WDRQ_OK`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model` (as `wdrq_model_info`).
 */
WdrqStatus wdrq_state_range(const WdrqModel *model, float *lo, float *hi);

/**
 * Answers one state in metres as the wdrq server does: the checked query.
 *
 * The state must be finite and within `wdrq_state_range`. `flags` may hold `WDRQ_TERMINAL`
 * (the caller says the state is terminal: the action is `WDRQ_NULL_ACTION`) and
 * `WDRQ_AUTO_TERMINAL` (the state is classified as `wdrq_classify_state` does; a goal or
 * collision region is terminal and named in `out->flags`).
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state` is NULL or points
 * to `WDRQ_INPUTS` readable floats (any alignment): robot, goal, obstacle 1, obstacle 2, `x`
 * then `y` each; `out` is NULL or points to a writable `WdrqResult` (any alignment).
 *
 * Returns `WDRQ_OK` with `*out` written, or leaves `*out` unwritten and returns one of the
 * server's refusals (`WDRQ_NON_FINITE_STATE` for a NaN or infinite coordinate,
 * `WDRQ_STATE_OUT_OF_RANGE`, `WDRQ_BAD_FLAGS`, `WDRQ_UNSUPPORTED` when `WDRQ_AUTO_TERMINAL` is
 * set and the model cannot classify, `WDRQ_NON_FINITE_OUTPUT`) or `WDRQ_NULL_POINTER`,
 * `WDRQ_MISALIGNED`, `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model`; any number of threads may run one initialised model at
 * the same time, each with its own `state` and `out`, and get the answers a single thread
 * gets.
 */
WdrqStatus wdrq_run(const WdrqModel *model, const float *state, uint32_t flags, WdrqResult *out);

/**
 * Runs the network on a state in metres without checking the state (the firmware's and the
 * trainer's evaluator's call).
 *
 * No finiteness check, no range check, no terminal handling: the action is the best of the
 * eight moves and `out->flags` is 0. For an integer model the state is first converted to
 * Q16.16 (`round(metres * 65536)`, saturated to the `int32_t` range, NaN read as 0), so the
 * answer is `wdrq_run_q16`'s on that state, out-of-range inputs clamped and counted in
 * `out->clamps`. A NaN or infinite coordinate is therefore no error and never undefined
 * behaviour, but what comes out does not mean anything: for an integer model it is the answer
 * for the converted state above; for a float model the Q-values are unspecified (they are
 * often finite, since the hidden layers' ReLU turns NaN into 0, and may be infinite or NaN).
 * Check with `wdrq_run`, which refuses such a state with `WDRQ_NON_FINITE_STATE`, when the
 * state may not be finite.
 *
 * Preconditions: as `wdrq_run`.
 *
 * Returns `WDRQ_OK` with `*out` written, whatever the state holds, or `WDRQ_NULL_POINTER`,
 * `WDRQ_MISALIGNED`, `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model` (as `wdrq_run`).
 */
WdrqStatus wdrq_q_values(const WdrqModel *model, const float *state, WdrqResult *out);

/**
 * Runs an integer network on a Q16.16 state (`round(metres * 65536)`) without floating
 * point, as the integer firmware does.
 *
 * `flags` may hold `WDRQ_TERMINAL` only (classification needs float geometry:
 * `WDRQ_AUTO_TERMINAL` returns `WDRQ_UNSUPPORTED`). Every Q16.16 state is accepted: inputs out
 * of the network's range are clamped and counted in `out->clamps`.
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state_q16` is NULL or
 * points to `WDRQ_INPUTS` readable `int32_t` (any alignment); `out` is NULL or points to a
 * writable `WdrqIntResult` (any alignment).
 *
 * Returns `WDRQ_OK` with `*out` written, or `WDRQ_NOT_INTEGER` (a float model),
 * `WDRQ_BAD_FLAGS`, `WDRQ_UNSUPPORTED`, `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED`,
 * `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model` (as `wdrq_run`).
 */
WdrqStatus wdrq_run_q16(const WdrqModel *model,
                        const int32_t *state_q16,
                        uint32_t flags,
                        WdrqIntResult *out);

/**
 * Classifies the position `(x, y)` in the model's training scene: the goal and obstacles
 * where they were in training, not where a state puts them.
 *
 * Writes a `WDRQ_REGION_*` code to `*region` (a non-finite position is a collision). This is
 * not the rule of `WDRQ_AUTO_TERMINAL`, which moves the scene's shapes to the goal and obstacle
 * centres in the state: with the robot on an obstacle the state moved, `wdrq_run` says
 * collision and this function may say free. Use `wdrq_classify_state` for the region
 * `wdrq_run` acts on.
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `region` is NULL or
 * points to a writable `uint32_t` (any alignment).
 *
 * Returns `WDRQ_OK`, `WDRQ_UNSUPPORTED` (the training scene does not have two obstacles),
 * `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or `WDRQ_NOT_INITIALISED`.
 *
 * Thread safety: only reads `*model` (as `wdrq_run`).
 */
WdrqStatus wdrq_classify(const WdrqModel *model, float x, float y, uint32_t *region);

/**
 * Classifies a state as `WDRQ_AUTO_TERMINAL` does in `wdrq_run`: the training scene's shapes
 * (map, goal radius, obstacle shapes) moved to the goal and obstacle centres the state
 * carries, and the robot position tested against them.
 *
 * Writes a `WDRQ_REGION_*` code to `*region`. It runs no network, but checks the state as
 * `wdrq_run` does before it runs one, so for every state either both return the same
 * refusal, or this returns `WDRQ_OK` and `wdrq_run(model, state, WDRQ_AUTO_TERMINAL, &r)`
 * answers with `r.flags` naming this region (`WDRQ_REPLY_GOAL` for `WDRQ_REGION_GOAL`,
 * `WDRQ_REPLY_COLLISION` for `WDRQ_REGION_COLLISION`, neither for `WDRQ_REGION_FREE`) or
 * refuses the network's output with `WDRQ_NON_FINITE_OUTPUT`.
 *
 * Preconditions: `model` is NULL or points to a readable `WdrqModel`; `state` is NULL or points
 * to `WDRQ_INPUTS` readable floats (any alignment); `region` is NULL or points to a writable
 * `uint32_t` (any alignment).
 *
 * Returns `WDRQ_OK`, `WDRQ_NON_FINITE_STATE`, `WDRQ_STATE_OUT_OF_RANGE`, `WDRQ_UNSUPPORTED`
 * (the training scene does not have two obstacles), `WDRQ_NULL_POINTER`, `WDRQ_MISALIGNED` or
 * `WDRQ_NOT_INITIALISED`; `*region` is written only with `WDRQ_OK`.
 *
 * Thread safety: only reads `*model` (as `wdrq_run`).
 */
WdrqStatus wdrq_classify_state(const WdrqModel *model, const float *state, uint32_t *region);

/**
 * The message of a status code: a static, NUL-terminated string, valid for the whole
 * program and never NULL (`"unknown status"` for codes this version does not define).
 *
 * Thread safety: reads nothing but its argument; callable from any thread at any time.
 */
const char *wdrq_status_message(WdrqStatus code);

/**
 * Writes `value` as Rust prints it (the shortest decimal that reads back as the same float,
 * the form of the firmware's golden lines) into `buf`, `snprintf`-style.
 *
 * The text is NUL-terminated and truncated to `len - 1` chars; the return value is the full
 * length without the NUL, so a return value of `len` or more means the text was cut. `buf`
 * may be NULL when `len` is 0, to ask for the length.
 *
 * Preconditions: `buf` is NULL or points to `len` writable chars.
 *
 * Thread safety: touches nothing but its arguments; callable from any thread at any time.
 */
size_t wdrq_format_f32(float value, char *buf, size_t len);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* WDRQ_H */
