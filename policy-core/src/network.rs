//! The network a validated model file holds, whatever its weight format.
//!
//! One place maps a file's [`Quantization`] to its inference path and applies the greedy
//! rule to that path's own outputs: for integer networks the argmax is taken over the
//! integers, because two close integers can round to one float once scaled and then tie (the
//! bug of commit c41b6b1, when a tool kept its own copy of this dispatch). The trainer's
//! evaluator, the host server, the C library, the fuzz harness and the tests all go through
//! [`Network`].
//!
//! On Cortex-M4 targets [`Network::from_view`] picks the [`crate::arm`] kernels (DSP int8,
//! FPU f32), which give the portable paths' results bit for bit; [`Network::portable`] is the
//! portable network over the same bytes, for cross-checks.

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

/// An integer network's answer in its own integers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegerAnswer {
    /// The output layer's integers (Q-values divided by `scale`).
    pub q: [i32; OUTPUTS],
    /// [`policy_action`] of `q`.
    pub action: usize,
    /// Values the inference clamped (inputs, activations, outputs).
    pub clamps: u32,
    /// The file's output scale: Q-value = integer x scale.
    pub scale: f32,
}

impl IntegerAnswer {
    /// The answer in the model's units (integers times the output scale).
    pub fn scaled(&self) -> Answer {
        Answer {
            q: self.q.map(|v| v as f32 * self.scale),
            action: self.action,
            clamps: self.clamps,
        }
    }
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
    /// Float weights run by the FPv4-SP kernel.
    #[cfg(wdrq_fpu)]
    F32Fpu(crate::arm::fpu::FastF32<'a>),
    /// int8 weights run by the DSP kernel, with the file's output scale.
    #[cfg(wdrq_dsp)]
    Int8Dsp(crate::arm::dsp::PaperDsp<'a>, f32),
    /// int8 hidden layers and an int16 output layer run by the DSP kernels, with the file's
    /// output scale.
    #[cfg(wdrq_dsp)]
    Int8WideDsp(crate::arm::dsp::PaperDspWide<'a>, f32),
}

// Both fit: the kernels are built for exactly these widths.
#[cfg(any(wdrq_dsp, wdrq_fpu))]
const _: () = assert!(INPUTS == 8 && HIDDEN == 150 && OUTPUTS == 9);

impl<'a> Network<'a> {
    /// The inference path of `view`'s weight format.
    pub fn from_view(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let portable = Self::portable_of(view)?;
        #[cfg(any(wdrq_dsp, wdrq_fpu))]
        return Self::kernel_of(view, portable);
        #[cfg(not(any(wdrq_dsp, wdrq_fpu)))]
        Ok(portable)
    }

    /// The portable inference path of `view`'s weight format.
    fn portable_of(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let scale = view.header().scales.output;
        Ok(match view.header().quant {
            Quantization::F32 => Self::F32(view.f32_mlp()?),
            Quantization::Int16 => Self::Int16(view.fixed_mlp()?, scale),
            Quantization::Int8 { .. } | Quantization::Int8WideOutput { .. } => {
                Self::Int8(view.int8_network()?, scale)
            }
        })
    }

    /// The target's kernel for a validated `portable` network over `view`'s bytes.
    #[cfg(any(wdrq_dsp, wdrq_fpu))]
    fn kernel_of(view: &ModelView<'a>, portable: Self) -> Result<Self, ModelError> {
        let layers = &view.body().layers;
        Ok(match portable {
            #[cfg(wdrq_fpu)]
            Self::F32(net) => Self::F32Fpu(crate::arm::fpu::FastF32::new(
                net,
                [0, 1, 2].map(|k| (layers[k].weights, layers[k].bias)),
            )),
            #[cfg(wdrq_dsp)]
            Self::Int8(net, scale) => {
                let fixed = [0, 1, 2].map(|k| crate::fixed::FixedLayer {
                    weights: layers[k].weights,
                    bias: layers[k].bias,
                    requant: layers[k].requant,
                });
                let bits = match view.header().quant {
                    Quantization::Int8 { activation_bits }
                    | Quantization::Int8WideOutput { activation_bits } => activation_bits,
                    _ => 0,
                };
                let input = view.body().input_quant;
                match net {
                    crate::fixed::Int8Network::Int8(_) => {
                        Self::Int8Dsp(crate::arm::dsp::DspInt8::new(input, fixed, bits)?, scale)
                    }
                    crate::fixed::Int8Network::WideOutput(_) => {
                        Self::Int8WideDsp(crate::arm::dsp::DspInt8::new(input, fixed, bits)?, scale)
                    }
                }
            }
            other => other,
        })
    }

    /// The portable network over the same bytes (itself when no kernel was picked).
    pub fn portable(&self) -> Self {
        match *self {
            #[cfg(wdrq_fpu)]
            Self::F32Fpu(ref net) => Self::F32(*net.portable()),
            #[cfg(wdrq_dsp)]
            Self::Int8Dsp(ref net, scale) => {
                Self::Int8(crate::fixed::Int8Network::Int8(*net.portable()), scale)
            }
            #[cfg(wdrq_dsp)]
            Self::Int8WideDsp(ref net, scale) => Self::Int8(
                crate::fixed::Int8Network::WideOutput(*net.portable()),
                scale,
            ),
            other => other,
        }
    }

    /// Validates `bytes` ([`ModelView::from_bytes`]) and borrows their network.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        Self::from_view(&ModelView::from_bytes(bytes)?)
    }

    /// Q-values, greedy action (the null action when `terminal`) and clamps of `state`.
    pub fn answer(&self, state: &[f32; INPUTS], terminal: bool) -> Answer {
        let float = |q: [f32; OUTPUTS]| Answer {
            q,
            action: policy_action(&q, terminal),
            clamps: 0,
        };
        match self {
            Self::F32(net) => float(net.q_values(state)),
            #[cfg(wdrq_fpu)]
            Self::F32Fpu(net) => float(net.q_values(state)),
            _ => match self.integer_answer(&state.map(to_q16), terminal) {
                Some(a) => a.scaled(),
                // Only the float variants answer `None`, and they are matched above.
                None => float([f32::NAN; OUTPUTS]),
            },
        }
    }

    /// [`Network::answer`] and, for an integer network, its own output integers (one
    /// inference either way).
    pub fn answer_with_integers(
        &self,
        state: &[f32; INPUTS],
        terminal: bool,
    ) -> (Answer, Option<[i32; OUTPUTS]>) {
        match self.integer_answer(&state.map(to_q16), terminal) {
            Some(int) => (int.scaled(), Some(int.q)),
            None => (self.answer(state, terminal), None),
        }
    }

    /// An integer network's own outputs for a Q16.16 state, with the greedy action over the
    /// integers (the null action when `terminal`); `None` for a float network. No floating
    /// point is used, so an FPU-less image links none.
    pub fn integer_answer(
        &self,
        state_q16: &[i32; INPUTS],
        terminal: bool,
    ) -> Option<IntegerAnswer> {
        let (out, scale) = match self {
            Self::F32(_) => return None,
            #[cfg(wdrq_fpu)]
            Self::F32Fpu(_) => return None,
            Self::Int16(net, scale) => (net.q_values(state_q16), *scale),
            Self::Int8(net, scale) => (net.q_values(state_q16), *scale),
            #[cfg(wdrq_dsp)]
            Self::Int8Dsp(net, scale) => (net.q_values(state_q16), *scale),
            #[cfg(wdrq_dsp)]
            Self::Int8WideDsp(net, scale) => (net.q_values(state_q16), *scale),
        };
        Some(IntegerAnswer {
            q: out.q,
            action: policy_action(&out.q, terminal),
            clamps: out.clamps,
            scale,
        })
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
