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

use crate::actions::policy_action;
use crate::fixed::{to_q16, FixedMlp, FixedOutput, Int16, Int8};
use crate::header::Quantization;
use crate::mlp::F32Mlp;
use crate::model::{ModelError, ModelView};

pub use crate::arch::{ARCH, HIDDEN, INPUTS, OUTPUTS};

/// The paper network with float weights.
pub type F32Net<'a> = F32Mlp<'a, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;
/// The paper network with int16 weights.
pub type Int16Net<'a> = FixedMlp<'a, Int16, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;
/// The paper network with every layer int8.
pub type Int8Net<'a> = FixedMlp<'a, Int8, INPUTS, HIDDEN, HIDDEN, OUTPUTS>;
/// The paper network with int8 hidden layers and an int16 output layer.
pub type Int8WideNet<'a> = FixedMlp<'a, Int8, INPUTS, HIDDEN, HIDDEN, OUTPUTS, Int16>;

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
///
/// Each weight format's variants exist only when its Cargo feature is on (`format-f32`,
/// `format-i16`, `format-i8` for `i8`/`i8a16`, `format-i8o16` for `i8o16`/`i8a16o16`; all by
/// default), so a firmware build that names one format links one inference path.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub enum Network<'a> {
    /// Float weights.
    #[cfg(feature = "format-f32")]
    F32(F32Net<'a>),
    /// int16 weights and activations, with the file's output scale.
    #[cfg(feature = "format-i16")]
    Int16(Int16Net<'a>, f32),
    /// Every layer int8, with the file's output scale.
    #[cfg(feature = "format-i8")]
    Int8(Int8Net<'a>, f32),
    /// int8 hidden layers and an int16 output layer, with the file's output scale.
    #[cfg(feature = "format-i8o16")]
    Int8Wide(Int8WideNet<'a>, f32),
    /// Float weights run by the FPv4-SP kernel.
    #[cfg(all(wdrq_fpu, feature = "format-f32"))]
    F32Fpu(crate::arm::fpu::FastF32<'a>),
    /// int8 weights run by the DSP kernel, with the file's output scale.
    #[cfg(all(wdrq_dsp, feature = "format-i8"))]
    Int8Dsp(crate::arm::dsp::PaperDsp<'a>, f32),
    /// int8 hidden layers and an int16 output layer run by the DSP kernels, with the file's
    /// output scale.
    #[cfg(all(wdrq_dsp, feature = "format-i8o16"))]
    Int8WideDsp(crate::arm::dsp::PaperDspWide<'a>, f32),
    /// No format is built in: no value of this variant exists.
    #[cfg(not(any(
        feature = "format-f32",
        feature = "format-i16",
        feature = "format-i8",
        feature = "format-i8o16"
    )))]
    #[doc(hidden)]
    Unbuilt(core::convert::Infallible, core::marker::PhantomData<&'a ()>),
}

// Both fit: the kernels are built for exactly these widths.
#[cfg(any(wdrq_dsp, wdrq_fpu))]
const _: () = assert!(INPUTS == 8 && HIDDEN == 150 && OUTPUTS == 9);

/// Whether this build carries the inference path of `quant` (its `format-*` feature is on).
pub const fn is_built(quant: Quantization) -> bool {
    match quant {
        Quantization::F32 => cfg!(feature = "format-f32"),
        Quantization::Int16 => cfg!(feature = "format-i16"),
        Quantization::Int8 { .. } => cfg!(feature = "format-i8"),
        Quantization::Int8WideOutput { .. } => cfg!(feature = "format-i8o16"),
    }
}

impl<'a> Network<'a> {
    /// The inference path of `view`'s weight format; [`ModelError::FormatNotBuilt`] when this
    /// build leaves that format out.
    pub fn from_view(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let portable = Self::portable_of(view)?;
        #[cfg(any(wdrq_dsp, wdrq_fpu))]
        return Self::kernel_of(view, portable);
        #[cfg(not(any(wdrq_dsp, wdrq_fpu)))]
        Ok(portable)
    }

    /// The portable inference path of `view`'s weight format.
    fn portable_of(view: &ModelView<'a>) -> Result<Self, ModelError> {
        let header = view.header();
        // Each arm exists only with its format's feature; the rest fall to the refusal.
        #[allow(unreachable_patterns)]
        match header.quant {
            #[cfg(feature = "format-f32")]
            Quantization::F32 => view.f32_mlp().map(Self::F32),
            #[cfg(feature = "format-i16")]
            Quantization::Int16 => view
                .fixed_mlp()
                .map(|net| Self::Int16(net, header.scales.output)),
            #[cfg(feature = "format-i8")]
            Quantization::Int8 { .. } => view
                .fixed_mlp()
                .map(|net| Self::Int8(net, header.scales.output)),
            #[cfg(feature = "format-i8o16")]
            Quantization::Int8WideOutput { .. } => view
                .wide_output_mlp()
                .map(|net| Self::Int8Wide(net, header.scales.output)),
            other => Err(ModelError::FormatNotBuilt {
                format: other.name(),
            }),
        }
    }

    /// The target's kernel for a validated `portable` network over `view`'s bytes.
    #[cfg(any(wdrq_dsp, wdrq_fpu))]
    #[cfg_attr(
        not(any(
            feature = "format-f32",
            feature = "format-i8",
            feature = "format-i8o16"
        )),
        allow(unused_variables)
    )]
    fn kernel_of(view: &ModelView<'a>, portable: Self) -> Result<Self, ModelError> {
        #[allow(unreachable_patterns)]
        Ok(match portable {
            #[cfg(all(wdrq_fpu, feature = "format-f32"))]
            Self::F32(net) => Self::F32Fpu(crate::arm::fpu::FastF32::from_view(view, net)),
            #[cfg(all(wdrq_dsp, feature = "format-i8"))]
            Self::Int8(_, scale) => {
                Self::Int8Dsp(crate::arm::dsp::DspInt8::from_view(view)?, scale)
            }
            #[cfg(all(wdrq_dsp, feature = "format-i8o16"))]
            Self::Int8Wide(_, scale) => {
                Self::Int8WideDsp(crate::arm::dsp::DspInt8::from_view(view)?, scale)
            }
            other => other,
        })
    }

    /// The portable network over the same bytes (itself when no kernel was picked).
    pub fn portable(&self) -> Self {
        #[allow(unreachable_patterns)]
        match *self {
            #[cfg(all(wdrq_fpu, feature = "format-f32"))]
            Self::F32Fpu(ref net) => Self::F32(*net.portable()),
            #[cfg(all(wdrq_dsp, feature = "format-i8"))]
            Self::Int8Dsp(ref net, scale) => Self::Int8(*net.portable(), scale),
            #[cfg(all(wdrq_dsp, feature = "format-i8o16"))]
            Self::Int8WideDsp(ref net, scale) => Self::Int8Wide(*net.portable(), scale),
            other => other,
        }
    }

    /// Validates `bytes` ([`ModelView::from_bytes`]) and borrows their network.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        Self::from_view(&ModelView::from_bytes(bytes)?)
    }

    /// Q-values, greedy action (the null action when `terminal`) and clamps of `state`.
    pub fn answer(&self, state: &[f32; INPUTS], terminal: bool) -> Answer {
        match self.float_q_values(state) {
            Some(q) => Answer {
                q,
                action: policy_action(&q, terminal),
                clamps: 0,
            },
            None => match self.integer_answer(&state.map(to_q16), terminal) {
                Some(a) => a.scaled(),
                // Every network is float or integer, so this arm is never taken.
                None => Answer {
                    q: [f32::NAN; OUTPUTS],
                    action: policy_action(&[f32::NAN; OUTPUTS], terminal),
                    clamps: 0,
                },
            },
        }
    }

    /// A float network's Q-values; `None` for an integer network.
    #[cfg_attr(not(feature = "format-f32"), allow(unused_variables))]
    fn float_q_values(&self, state: &[f32; INPUTS]) -> Option<[f32; OUTPUTS]> {
        #[allow(unreachable_patterns, unused_variables)]
        match self {
            #[cfg(feature = "format-f32")]
            Self::F32(net) => Some(net.q_values(state)),
            #[cfg(all(wdrq_fpu, feature = "format-f32"))]
            Self::F32Fpu(net) => Some(net.q_values(state)),
            _ => None,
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
        let (out, scale) = self.integer_outputs(state_q16)?;
        Some(IntegerAnswer {
            q: out.q,
            action: policy_action(&out.q, terminal),
            clamps: out.clamps,
            scale,
        })
    }

    /// An integer network's outputs and output scale; `None` for a float network.
    #[cfg_attr(
        not(any(
            feature = "format-i16",
            feature = "format-i8",
            feature = "format-i8o16"
        )),
        allow(unused_variables)
    )]
    fn integer_outputs(&self, state_q16: &[i32; INPUTS]) -> Option<(FixedOutput<OUTPUTS>, f32)> {
        #[allow(unreachable_patterns)]
        match self {
            #[cfg(feature = "format-i16")]
            Self::Int16(net, scale) => Some((net.q_values(state_q16), *scale)),
            #[cfg(feature = "format-i8")]
            Self::Int8(net, scale) => Some((net.q_values(state_q16), *scale)),
            #[cfg(feature = "format-i8o16")]
            Self::Int8Wide(net, scale) => Some((net.q_values(state_q16), *scale)),
            #[cfg(all(wdrq_dsp, feature = "format-i8"))]
            Self::Int8Dsp(net, scale) => Some((net.q_values(state_q16), *scale)),
            #[cfg(all(wdrq_dsp, feature = "format-i8o16"))]
            Self::Int8WideDsp(net, scale) => Some((net.q_values(state_q16), *scale)),
            _ => None,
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
