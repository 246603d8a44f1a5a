//! Answering one query about a state the way every server of a model does.
//!
//! The iceoryx2 server (`runtime-host`) and the C library (`policy-ffi`) both hand a caller's
//! state to [`Policy::answer`], so they accept the same states, refuse the same ones with the
//! same [`Refusal`] codes, and classify terminal states the same way.
//!
//! # Terminal states
//! The paper's policy takes the null action in terminal states (goal or collision). A policy
//! does not guess: by default a state is non-terminal and the answer is the best of the eight
//! movement actions. The caller either asserts a terminal state with [`TERMINAL`], or asks for
//! it to be classified with [`AUTO_TERMINAL`]: the robot position is tested against the model's
//! training scene (map bounds, goal radius, obstacle shapes) moved to the goal and obstacle
//! centres carried in the state, with the precedence of [`Scene::classify`].
//!
//! # Accepted states
//! Every coordinate must be finite and lie within the map box widened by half its size on
//! every side: room for a robot that stepped off the map, and far inside the Q16.16 range the
//! integer networks read.

use core::fmt;

use crate::model::{ModelError, ModelView};
use crate::network::{Answer, Network, INPUTS, OUTPUTS};
use crate::scene::{Region, Scene};
use crate::state::scene_of_state;

/// Query flag: the caller states that the robot is in a terminal state (null action).
pub const TERMINAL: u32 = 1 << 0;
/// Query flag: classify terminal states from the state and the model's scene.
pub const AUTO_TERMINAL: u32 = 1 << 1;
/// Every query flag this version understands.
pub const KNOWN_FLAGS: u32 = TERMINAL | AUTO_TERMINAL;

/// Reply flag: the state was treated as terminal, so the action is the null action.
pub const REPLY_TERMINAL: u32 = 1 << 0;
/// Reply flag: the robot position was classified as inside the goal.
pub const REPLY_GOAL: u32 = 1 << 1;
/// Reply flag: the robot position was classified as a collision (or off the map).
pub const REPLY_COLLISION: u32 = 1 << 2;

/// Why a query got no answer; the discriminant is the status code servers send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
#[repr(u32)]
pub enum Refusal {
    /// A state value is NaN or infinite.
    NonFiniteState = 1,
    /// A state value lies outside the range the model accepts ([`Policy::state_range`]).
    StateOutOfRange = 2,
    /// Unknown query flags are set.
    BadFlags = 3,
    /// [`AUTO_TERMINAL`] was asked for but the model's scene cannot classify this state.
    Unsupported = 4,
    /// The network's Q-values for this state are not finite (the model cannot answer it).
    NonFiniteOutput = 5,
}

impl Refusal {
    /// Every refusal, in code order.
    pub const ALL: [Self; 5] = [
        Self::NonFiniteState,
        Self::StateOutOfRange,
        Self::BadFlags,
        Self::Unsupported,
        Self::NonFiniteOutput,
    ];

    /// The status code (what the server's response and the C library return).
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// A short name of the refusal.
    pub const fn name(self) -> &'static str {
        match self {
            Self::NonFiniteState => "non-finite state",
            Self::StateOutOfRange => "state out of range",
            Self::BadFlags => "bad flags",
            Self::Unsupported => "unsupported",
            Self::NonFiniteOutput => "non-finite output",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl core::error::Error for Refusal {}

/// An answered query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reply {
    /// Q-values, action (the null action when terminal) and clamps.
    pub answer: Answer,
    /// [`REPLY_TERMINAL`], [`REPLY_GOAL`], [`REPLY_COLLISION`].
    pub flags: u32,
    /// An integer network's own outputs (the Q-values divided by the output scale); `None`
    /// for a float network.
    pub integers: Option<[i32; OUTPUTS]>,
}

/// A validated model ready to answer queries, borrowing its bytes.
#[derive(Debug, Clone)]
pub struct Policy<'a> {
    view: ModelView<'a>,
    network: Network<'a>,
}

impl<'a> Policy<'a> {
    /// Validates `bytes` ([`ModelView::from_bytes`]) and builds the policy.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        Self::from_view(ModelView::from_bytes(bytes)?)
    }

    /// The policy of a validated view.
    pub fn from_view(view: ModelView<'a>) -> Result<Self, ModelError> {
        let network = Network::from_view(&view)?;
        Ok(Self { view, network })
    }

    /// The validated model view.
    pub fn view(&self) -> &ModelView<'a> {
        &self.view
    }

    /// The network (the target's kernel where it has one).
    pub fn network(&self) -> &Network<'a> {
        &self.network
    }

    /// The model id (payload CRC-32).
    pub fn model_id(&self) -> u32 {
        self.view.model_id()
    }

    /// Inclusive bounds `(lo, hi)` every state coordinate must lie in: the map box widened by
    /// half its size on every side. Derived on each call (a few float operations) rather than
    /// at construction, so a caller that never checks a float state (an integer network on an
    /// FPU-less core) links no float arithmetic.
    pub fn state_range(&self) -> ([f32; INPUTS], [f32; INPUTS]) {
        let bounds = &self.view.header().scene.bounds;
        let mut lo = [0.0; INPUTS];
        let mut hi = [0.0; INPUTS];
        for i in 0..INPUTS {
            (lo[i], hi[i]) = bounds.accepted_range(i);
        }
        (lo, hi)
    }

    /// The training scene, when it has the two obstacles a state carries (what
    /// [`AUTO_TERMINAL`] needs). Copied out of the header on each call, so a caller that
    /// never classifies links no geometry.
    pub fn scene(&self) -> Option<Scene<2>> {
        Scene::<2>::try_from(&self.view.header().scene).ok()
    }

    /// Whether [`Policy::scene`] is a scene (the training scene has two obstacles).
    pub fn can_classify(&self) -> bool {
        self.view.header().scene.obstacles.len() == 2
    }

    /// Region of the robot position, with the training scene's shapes moved to the centres in
    /// the state; `None` when the scene does not have exactly two obstacles.
    pub fn classify(&self, s: &[f32; INPUTS]) -> Option<Region> {
        let scene = self.scene()?;
        let (robot, moved) = scene_of_state(s, &scene)?;
        Some(moved.classify(&robot))
    }

    /// Whether `s` is a state [`Policy::answer`] accepts: every coordinate finite and within
    /// [`Policy::state_range`].
    pub fn check_state(&self, s: &[f32; INPUTS]) -> Result<(), Refusal> {
        if s.iter().any(|v| !v.is_finite()) {
            return Err(Refusal::NonFiniteState);
        }
        let (lo, hi) = self.state_range();
        if (0..INPUTS).any(|i| s[i] < lo[i] || s[i] > hi[i]) {
            return Err(Refusal::StateOutOfRange);
        }
        Ok(())
    }

    /// The region [`AUTO_TERMINAL`] gives `s` in [`Policy::answer`], with the same refusals:
    /// the state is checked ([`Policy::check_state`]), then classified ([`Policy::classify`]).
    pub fn classify_state(&self, s: &[f32; INPUTS]) -> Result<Region, Refusal> {
        self.check_state(s)?;
        self.classify(s).ok_or(Refusal::Unsupported)
    }

    /// Answers one query with `flags` ([`TERMINAL`], [`AUTO_TERMINAL`]); never panics,
    /// whatever the state holds.
    pub fn answer(&self, s: &[f32; INPUTS], flags: u32) -> Result<Reply, Refusal> {
        if flags & !KNOWN_FLAGS != 0 {
            return Err(Refusal::BadFlags);
        }
        let mut reply_flags = 0;
        let mut terminal = flags & TERMINAL != 0;
        if flags & AUTO_TERMINAL != 0 {
            match self.classify_state(s)? {
                Region::Free => {}
                Region::Goal => {
                    terminal = true;
                    reply_flags |= REPLY_GOAL;
                }
                Region::Collision => {
                    terminal = true;
                    reply_flags |= REPLY_COLLISION;
                }
            }
        } else {
            self.check_state(s)?;
        }
        if terminal {
            reply_flags |= REPLY_TERMINAL;
        }
        let (answer, integers) = self.network.answer_with_integers(s, terminal);
        if answer.q.iter().any(|v| !v.is_finite()) {
            return Err(Refusal::NonFiniteOutput);
        }
        Ok(Reply {
            answer,
            flags: reply_flags,
            integers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const F32: &[u8] = include_bytes!("../../fixtures/dqn-f32.wdrq");

    /// `classify_state` is the rule `answer` applies with `AUTO_TERMINAL`: the same refusals,
    /// and its region is the one the reply's flags name.
    #[test]
    fn classify_state_is_the_auto_terminal_rule() {
        let policy = Policy::from_bytes(F32).unwrap();
        let (lo, hi) = policy.state_range();
        let on_goal = [6.0, 5.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
        // The robot on the first obstacle of the state, moved away from its training place.
        let on_moved_obstacle = [-7.0, -6.0, 6.0, 5.0, -7.0, -6.0, 3.5, 0.0];
        let free = [9.0, 9.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
        let mut far = free;
        far[4] = hi[4] + 1.0;
        let mut nan = free;
        nan[5] = f32::NAN;
        let mut low = free;
        low[0] = lo[0] - 1.0;
        let cases = [
            (on_goal, Ok(Region::Goal)),
            (on_moved_obstacle, Ok(Region::Collision)),
            (free, Ok(Region::Free)),
            (far, Err(Refusal::StateOutOfRange)),
            (low, Err(Refusal::StateOutOfRange)),
            (nan, Err(Refusal::NonFiniteState)),
        ];
        for (s, want) in cases {
            assert_eq!(policy.classify_state(&s), want, "{s:?}");
            let reply = policy.answer(&s, AUTO_TERMINAL);
            match want {
                Ok(region) => {
                    let flags = reply.unwrap().flags;
                    let named = match region {
                        Region::Free => 0,
                        Region::Goal => REPLY_GOAL | REPLY_TERMINAL,
                        Region::Collision => REPLY_COLLISION | REPLY_TERMINAL,
                    };
                    assert_eq!(flags, named, "{s:?}");
                }
                Err(refusal) => assert_eq!(reply.unwrap_err(), refusal, "{s:?}"),
            }
        }
    }
}
