//! The wire contract shared by server and client: payload types, flags, status codes and the
//! names of the iceoryx2 services.
//!
//! Both payloads are `#[repr(C)]` with explicit padding fields, so their layout has no hidden
//! bytes and a client in another language can mirror them field by field (see the crate README
//! for the offset tables). The iceoryx2 type names carry a version suffix: a layout change gets a
//! new name, and iceoryx2 then refuses to connect mismatched peers instead of misreading bytes.

use iceoryx2::prelude::ZeroCopySend;
use policy_core::actions::{ACTION_COUNT, NULL_ACTION};
use policy_core::query;

/// Number of state values in a request (the paper's `n_S = 8`): the network's inputs, stated
/// once in policy-core.
pub use policy_core::network::INPUTS as STATE_LEN;
// The wire layout below is 8 floats whatever the network: a change there is a new contract.
const _: () = assert!(STATE_LEN == 8);
/// Number of Q-values in a response.
pub const Q_LEN: usize = ACTION_COUNT;

/// iceoryx2 type name of [`ActionRequest`].
pub const REQUEST_TYPE_NAME: &str = "wdrq::ActionRequest.v1";
/// iceoryx2 type name of [`ActionResponse`].
pub const RESPONSE_TYPE_NAME: &str = "wdrq::ActionResponse.v1";

/// Default request-response service name.
pub const DEFAULT_SERVICE: &str = "wdrq/policy";
/// Suffix appended to the service name to form the event service clients notify after sending.
pub const WAKE_SUFFIX: &str = "/wake";

/// Request flag: the caller states that the robot is in a terminal state (null action).
pub const FLAG_TERMINAL: u32 = query::TERMINAL;
/// Request flag: the server classifies terminal states from the state and the model's scene.
pub const FLAG_AUTO_TERMINAL: u32 = query::AUTO_TERMINAL;
/// All request flags this version understands.
pub const KNOWN_FLAGS: u32 = query::KNOWN_FLAGS;

/// Response flag: the state was treated as terminal, so the action is the null action.
pub const RESP_TERMINAL: u32 = query::REPLY_TERMINAL;
/// Response flag: the server classified the robot position as inside the goal.
pub const RESP_GOAL: u32 = query::REPLY_GOAL;
/// Response flag: the server classified the robot position as a collision (or off the map).
pub const RESP_COLLISION: u32 = query::REPLY_COLLISION;

/// Response status codes: 0, or policy-core's [`Refusal`](policy_core::query::Refusal) codes.
pub mod status {
    use policy_core::query::Refusal;

    /// The action and Q-values are valid.
    pub const OK: u32 = 0;
    /// A state value is NaN or infinite.
    pub const NON_FINITE_STATE: u32 = Refusal::NonFiniteState.code();
    /// A state value lies outside the range the model accepts (see the README).
    pub const STATE_OUT_OF_RANGE: u32 = Refusal::StateOutOfRange.code();
    /// Unknown request flags are set, or the reserved field is not zero.
    pub const BAD_FLAGS: u32 = Refusal::BadFlags.code();
    /// `FLAG_AUTO_TERMINAL` was requested but the model's scene cannot classify this state.
    pub const UNSUPPORTED: u32 = Refusal::Unsupported.code();
    /// The network's Q-values for this state are not finite (the model cannot answer it).
    pub const NON_FINITE_OUTPUT: u32 = Refusal::NonFiniteOutput.code();

    /// A short name of a status code, `"unknown"` for codes this version does not define.
    pub fn name(code: u32) -> &'static str {
        if code == OK {
            return "ok";
        }
        Refusal::ALL
            .iter()
            .find(|r| r.code() == code)
            .map_or("unknown", |r| r.name())
    }
}

/// A query: "state in", sent by the control process.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wdrq::ActionRequest.v1")]
pub struct ActionRequest {
    /// Caller-chosen number echoed in the response.
    pub sequence: u64,
    /// `(x, y, goal x, goal y, obstacle 1 x, obstacle 1 y, obstacle 2 x, obstacle 2 y)`.
    pub state: [f32; STATE_LEN],
    /// Bit set of `FLAG_*` values.
    pub flags: u32,
    /// Must be zero.
    pub reserved: u32,
}

/// An answer: "action out", sent by the server.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("wdrq::ActionResponse.v1")]
pub struct ActionResponse {
    /// The request's sequence number.
    pub sequence: u64,
    /// One of the [`status`] codes.
    pub status: u32,
    /// Chosen action index (0..=7 moves, 8 the null action; 8 on any error).
    pub action: u32,
    /// Displacement of the chosen action (zero on any error).
    pub action_vector: [f32; 2],
    /// Q-values in model units, dequantized for integer models (zero on any error).
    pub q: [f32; Q_LEN],
    /// CRC-32 of the serving model's payload (its model id).
    pub model_id: u32,
    /// Bit set of `RESP_*` values.
    pub flags: u32,
    /// Integer saturations during inference (always 0 for `f32` models).
    pub clamps: u32,
}

/// Bytes of an encoded [`ActionRequest`].
pub const REQUEST_BYTES: usize = core::mem::size_of::<ActionRequest>();
/// Bytes of an encoded [`ActionResponse`].
pub const RESPONSE_BYTES: usize = core::mem::size_of::<ActionResponse>();

const _: () = assert!(REQUEST_BYTES == 48 && core::mem::align_of::<ActionRequest>() == 8);
const _: () = assert!(RESPONSE_BYTES == 72 && core::mem::align_of::<ActionResponse>() == 8);

fn put(buf: &mut [u8], at: usize, bytes: [u8; 4]) {
    buf[at..at + 4].copy_from_slice(&bytes);
}

fn word(buf: &[u8], at: usize) -> [u8; 4] {
    [buf[at], buf[at + 1], buf[at + 2], buf[at + 3]]
}

fn u64_at(buf: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&buf[at..at + 8]);
    u64::from_le_bytes(b)
}

impl ActionRequest {
    /// A request with no flags.
    pub fn new(sequence: u64, state: [f32; STATE_LEN]) -> Self {
        Self {
            sequence,
            state,
            flags: 0,
            reserved: 0,
        }
    }

    /// The little-endian byte image (identical to the in-memory layout on little-endian hosts).
    pub fn to_bytes(&self) -> [u8; REQUEST_BYTES] {
        let mut b = [0u8; REQUEST_BYTES];
        b[..8].copy_from_slice(&self.sequence.to_le_bytes());
        for (i, v) in self.state.iter().enumerate() {
            put(&mut b, 8 + 4 * i, v.to_le_bytes());
        }
        put(&mut b, 40, self.flags.to_le_bytes());
        put(&mut b, 44, self.reserved.to_le_bytes());
        b
    }

    /// Decodes [`ActionRequest::to_bytes`].
    pub fn from_bytes(b: &[u8; REQUEST_BYTES]) -> Self {
        let mut state = [0.0; STATE_LEN];
        for (i, v) in state.iter_mut().enumerate() {
            *v = f32::from_le_bytes(word(b, 8 + 4 * i));
        }
        Self {
            sequence: u64_at(b, 0),
            state,
            flags: u32::from_le_bytes(word(b, 40)),
            reserved: u32::from_le_bytes(word(b, 44)),
        }
    }
}

impl ActionResponse {
    /// An error response: null action, zero vector and Q-values.
    pub fn rejected(sequence: u64, status: u32, model_id: u32) -> Self {
        Self {
            sequence,
            status,
            action: NULL_ACTION as u32,
            action_vector: [0.0; 2],
            q: [0.0; Q_LEN],
            model_id,
            flags: 0,
            clamps: 0,
        }
    }

    /// The little-endian byte image (identical to the in-memory layout on little-endian hosts).
    pub fn to_bytes(&self) -> [u8; RESPONSE_BYTES] {
        let mut b = [0u8; RESPONSE_BYTES];
        b[..8].copy_from_slice(&self.sequence.to_le_bytes());
        put(&mut b, 8, self.status.to_le_bytes());
        put(&mut b, 12, self.action.to_le_bytes());
        put(&mut b, 16, self.action_vector[0].to_le_bytes());
        put(&mut b, 20, self.action_vector[1].to_le_bytes());
        for (i, v) in self.q.iter().enumerate() {
            put(&mut b, 24 + 4 * i, v.to_le_bytes());
        }
        put(&mut b, 60, self.model_id.to_le_bytes());
        put(&mut b, 64, self.flags.to_le_bytes());
        put(&mut b, 68, self.clamps.to_le_bytes());
        b
    }

    /// Decodes [`ActionResponse::to_bytes`].
    pub fn from_bytes(b: &[u8; RESPONSE_BYTES]) -> Self {
        let mut q = [0.0; Q_LEN];
        for (i, v) in q.iter_mut().enumerate() {
            *v = f32::from_le_bytes(word(b, 24 + 4 * i));
        }
        Self {
            sequence: u64_at(b, 0),
            status: u32::from_le_bytes(word(b, 8)),
            action: u32::from_le_bytes(word(b, 12)),
            action_vector: [
                f32::from_le_bytes(word(b, 16)),
                f32::from_le_bytes(word(b, 20)),
            ],
            q,
            model_id: u32::from_le_bytes(word(b, 60)),
            flags: u32::from_le_bytes(word(b, 64)),
            clamps: u32::from_le_bytes(word(b, 68)),
        }
    }
}

/// The event service name belonging to a request-response service name.
pub fn wake_service_name(service: &str) -> String {
    format!("{service}{WAKE_SUFFIX}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::offset_of;

    #[test]
    fn layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(ActionRequest, sequence), 0);
        assert_eq!(offset_of!(ActionRequest, state), 8);
        assert_eq!(offset_of!(ActionRequest, flags), 40);
        assert_eq!(offset_of!(ActionRequest, reserved), 44);
        assert_eq!(offset_of!(ActionResponse, sequence), 0);
        assert_eq!(offset_of!(ActionResponse, status), 8);
        assert_eq!(offset_of!(ActionResponse, action), 12);
        assert_eq!(offset_of!(ActionResponse, action_vector), 16);
        assert_eq!(offset_of!(ActionResponse, q), 24);
        assert_eq!(offset_of!(ActionResponse, model_id), 60);
        assert_eq!(offset_of!(ActionResponse, flags), 64);
        assert_eq!(offset_of!(ActionResponse, clamps), 68);
    }

    #[test]
    #[allow(unsafe_code)]
    fn type_names_are_the_documented_ones() {
        // SAFETY: `type_name` is only `unsafe` to implement; calling it has no precondition.
        let (req, resp) = unsafe { (ActionRequest::type_name(), ActionResponse::type_name()) };
        assert_eq!(req, REQUEST_TYPE_NAME);
        assert_eq!(resp, RESPONSE_TYPE_NAME);
    }

    #[test]
    fn byte_images_round_trip() {
        let mut req = ActionRequest::new(
            0x0102_0304_0506_0708,
            [1.5, -2.0, 3.0, 4.0, 5.0, 6.0, 7.0, -8.25],
        );
        req.flags = FLAG_AUTO_TERMINAL;
        let bytes = req.to_bytes();
        assert_eq!(bytes[0], 0x08);
        assert_eq!(ActionRequest::from_bytes(&bytes), req);
        let mut resp = ActionResponse::rejected(9, status::BAD_FLAGS, 0xdead_beef);
        resp.q[8] = -1.0;
        resp.clamps = 3;
        assert_eq!(ActionResponse::from_bytes(&resp.to_bytes()), resp);
        assert_eq!(resp.action, 8);
    }

    #[test]
    fn status_names() {
        assert_eq!(status::name(status::OK), "ok");
        assert_eq!(status::name(99), "unknown");
    }
}
