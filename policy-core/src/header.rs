//! The metadata half of a `.wdrq` model: architecture, weight format, normalisation, and how
//! and for what the policy was trained. [`crate::model`] frames it with the weight blobs.

use heapless::Vec as HVec;
use serde::{Deserialize, Serialize};

use crate::dynamics::Dynamics;
use crate::reward::RewardParams;
use crate::scene::SceneSpec;

/// Most network inputs a model may declare.
pub const MAX_INPUTS: usize = 32;

/// Layer widths of the network `inputs -> hidden1 -> hidden2 -> outputs`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Architecture {
    /// State dimension `n_S`.
    pub inputs: u16,
    /// First hidden layer width.
    pub hidden1: u16,
    /// Second hidden layer width.
    pub hidden2: u16,
    /// Number of Q-values (actions).
    pub outputs: u16,
}

impl Architecture {
    /// The paper's 8 -> 150 -> 150 -> 9 network.
    pub const PAPER: Self = Self {
        inputs: 8,
        hidden1: 150,
        hidden2: 150,
        outputs: 9,
    };

    /// `(inputs, outputs)` of each of the three layers.
    pub fn layer_dims(&self) -> [(usize, usize); 3] {
        let [i, h1, h2, o] =
            [self.inputs, self.hidden1, self.hidden2, self.outputs].map(usize::from);
        [(i, h1), (h1, h2), (h2, o)]
    }

    /// Multiply-accumulates per inference.
    pub fn macs(&self) -> usize {
        self.layer_dims().iter().map(|(a, b)| a * b).sum()
    }
}

/// How the weights are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Quantization {
    /// Little-endian `f32` weights and biases.
    F32,
    /// int8 per-channel weights, int8 or int16 activations, `i32` accumulators.
    Int8 {
        /// 8 or 16.
        activation_bits: u8,
    },
    /// int16 per-channel weights, int16 activations, `i64` accumulators.
    Int16,
    /// Hidden layers as [`Quantization::Int8`], output layer as [`Quantization::Int16`]
    /// (int16 weights, `i64` biases and accumulators).
    ///
    /// The output rows carry the value every action shares, so one int8 step of a row is
    /// coarse against the differences that pick the action; their 1,350 weights cost 1,350
    /// more bytes at 16 bits, and the 23,700 hidden weights stay int8.
    Int8WideOutput {
        /// 8 or 16.
        activation_bits: u8,
    },
}

impl Quantization {
    /// Bytes per weight of layer `layer` (0, 1 or 2 for the paper's three layers): 4 for
    /// `f32`, 1 for an int8 layer, 2 for an int16 one.
    pub fn weight_bytes(&self, layer: usize) -> usize {
        match self {
            Self::F32 => 4,
            Self::Int16 => 2,
            Self::Int8WideOutput { .. } if layer == 2 => 2,
            Self::Int8 { .. } | Self::Int8WideOutput { .. } => 1,
        }
    }

    /// A short name: `f32`, `i8`, `i8a16`, `i16`, `i8o16` or `i8a16o16`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::Int8 {
                activation_bits: 16,
            } => "i8a16",
            Self::Int8 { .. } => "i8",
            Self::Int16 => "i16",
            Self::Int8WideOutput {
                activation_bits: 16,
            } => "i8a16o16",
            Self::Int8WideOutput { .. } => "i8o16",
        }
    }

    /// Bits of the hidden activations: 32 for `f32`, 16 for `i16`, the file's 8 or 16 for the
    /// int8 family.
    pub const fn activation_bits(&self) -> u8 {
        match *self {
            Self::F32 => 32,
            Self::Int16 => 16,
            Self::Int8 { activation_bits } | Self::Int8WideOutput { activation_bits } => {
                activation_bits
            }
        }
    }
}

impl Quantization {
    /// Every weight format, in the order the tools list them.
    pub const ALL: [Quantization; 6] = [
        Self::F32,
        Self::Int16,
        Self::Int8 { activation_bits: 8 },
        Self::Int8 {
            activation_bits: 16,
        },
        Self::Int8WideOutput { activation_bits: 8 },
        Self::Int8WideOutput {
            activation_bits: 16,
        },
    ];

    /// The names of [`Quantization::ALL`], as [`Quantization::name`] spells them.
    pub const NAMES: [&'static str; 6] = ["f32", "i16", "i8", "i8a16", "i8o16", "i8a16o16"];
}

impl core::fmt::Display for Quantization {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is none of [`Quantization::NAMES`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownQuantization;

impl core::fmt::Display for UnknownQuantization {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown weight format (use f32, i16, i8, i8a16, i8o16 or i8a16o16)")
    }
}

impl core::error::Error for UnknownQuantization {}

impl core::str::FromStr for Quantization {
    type Err = UnknownQuantization;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|q| q.name() == s)
            .ok_or(UnknownQuantization)
    }
}

/// Real value of one integer unit at each stage (1.0 everywhere for `f32` models).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QuantScales {
    /// First-layer input activations.
    pub input: f32,
    /// First hidden layer activations.
    pub hidden1: f32,
    /// Second hidden layer activations.
    pub hidden2: f32,
    /// Q-values.
    pub output: f32,
}

impl QuantScales {
    /// Scales of a float model.
    pub const UNIT: Self = Self {
        input: 1.0,
        hidden1: 1.0,
        hidden2: 1.0,
        output: 1.0,
    };
}

/// Which learner produced the weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Algorithm {
    /// Deep Q-learning (the baseline).
    Dqn,
    /// Lipschitz-approximated Wasserstein distributionally robust DQN.
    DrDqn,
    /// Untrained weights, for fixtures and tests.
    Placeholder,
}

/// How the model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingMeta {
    /// The learner.
    pub algorithm: Algorithm,
    /// Wasserstein radius used in the target (0 for DQN).
    pub epsilon: f32,
    /// Discount factor.
    pub gamma: f32,
    /// RNG seed of the run.
    pub seed: u64,
    /// Environment steps trained.
    pub steps: u64,
    /// Free-form label, e.g. the Lipschitz method (`naive-position`).
    pub label: heapless::String<32>,
}

/// Everything in a model file except the weight blobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelHeader {
    /// Layer widths.
    pub arch: Architecture,
    /// Weight format.
    pub quant: Quantization,
    /// Integer unit sizes.
    pub scales: QuantScales,
    /// Input normalisation offsets: `x = (s - offset) * scale`.
    pub norm_offset: HVec<f32, MAX_INPUTS>,
    /// Input normalisation scales.
    pub norm_scale: HVec<f32, MAX_INPUTS>,
    /// The scene the policy was trained for (geometry of the default scene generator).
    pub scene: SceneSpec,
    /// Reward parameters used in training.
    pub reward: RewardParams,
    /// Robot dynamics used in training.
    pub dynamics: Dynamics,
    /// Training metadata.
    pub training: TrainingMeta,
}
