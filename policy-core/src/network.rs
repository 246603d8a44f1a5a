//! The network a validated model file holds, whatever its weight format.
//!
//! One place maps a file's [`Quantization`] to its inference path and applies the greedy
//! rule to that path's own outputs: for integer networks the argmax is taken over the
//! integers, because two close integers can round to one float once scaled and then tie (the
//! bug of commit c41b6b1, when a tool kept its own copy of this dispatch). The trainer's
//! evaluator, the host server, the fuzz harness and the tests all go through [`Network`].

use crate::actions::{policy_action, ACTION_COUNT};
use crate::fixed::{to_q16, FixedMlp, Int16, Int8Network};
use crate::header::Quantization;
use crate::mlp::F32Mlp;
use crate::model::{ModelError, ModelView};
use crate::state::state_len;

/// Inputs of the paper network: the state of a scene with two obstacles (robot, goal and
/// obstacle centres, as `state::assemble` lays them out).
pub const INPUTS: usize = state_len(2);
/// Units of each of the paper network's two hidden layers.
pub const HIDDEN: usize = 150;
/// Outputs of the paper network: one Q-value per action.
pub const OUTPUTS: usize = ACTION_COUNT;
/// Layer widths of the paper network, input first.
pub const ARCH: [usize; 4] = [INPUTS, HIDDEN, HIDDEN, OUTPUTS];

/// The paper network with float weights.
pub type F32Net<'a> = F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;
/// The paper network with int16 weights.
pub type Int16Net<'a> = FixedMlp<'a, Int16, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;
/// The paper network with int8 hidden layers.
pub type Int8Net<'a> = Int8Network<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;

/// One state's answer: Q-values in the model's units, the greedy action, and clamps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// Q-values (integer outputs times the file's output scale for integer networks).
    pub q: [f32; OUTPUTS],
    /// [`policy_action`] of the network's own outputs.
    pub action: usize,
    /// Values the integer inference clamped (inputs, activations, outputs); 0 for `f32`.
    pub clamps: u32,
}

/// The paper-shaped network of a validated file, borrowing its weights.
#[derive(Debug, Clone, Copy)]
pub enum Network<'a> {
    /// Float weights.
    F32(F32Net<'a>),
    /// int16 weights and activations, with the file's output scale.
    Int16(Int16Net<'a>, f32),
    /// int8 hidden layers (int8 or int16 output layer), with the file's output scale.
    Int8(Int8Net<'a>, f32),
}

impl<'a> Network<'a> {
    /// The inference path of `view`'s weight format.
    pub fn from_view(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let scale = view.header().scales.output;
        Ok(match view.header().quant {
            Quantization::F32 => Self::F32(view.f32_mlp()?),
            Quantization::Int16 => Self::Int16(view.fixed_mlp()?, scale),
            Quantization::Int8 { .. } | Quantization::Int8WideOutput { .. } => {
                Self::Int8(view.int8_network()?, scale)
            }
        })
    }

    /// Validates `bytes` ([`ModelView::from_bytes`]) and borrows their network.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        Self::from_view(&ModelView::from_bytes(bytes)?)
    }

    /// Q-values, greedy action (the null action when `terminal`) and clamps of `state`.
    pub fn answer(&self, state: &[f32; INPUTS], terminal: bool) -> Answer {
        let (out, scale) = match self {
            Self::F32(net) => {
                let q = net.q_values(state);
                return Answer {
                    q,
                    action: policy_action(&q, terminal),
                    clamps: 0,
                };
            }
            Self::Int16(net, scale) => (net.q_values(&state.map(to_q16)), *scale),
            Self::Int8(net, scale) => (net.q_values(&state.map(to_q16)), *scale),
        };
        Answer {
            q: out.q.map(|v| v as f32 * scale),
            action: policy_action(&out.q, terminal),
            clamps: out.clamps,
        }
    }

    /// Q-values of `state` in the model's units.
    pub fn q_values(&self, state: &[f32; INPUTS]) -> [f32; OUTPUTS] {
        self.answer(state, false).q
    }

    /// The greedy movement action of a non-terminal `state`.
    pub fn action(&self, state: &[f32; INPUTS]) -> usize {
        self.answer(state, false).action
    }
}
