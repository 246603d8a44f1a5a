//! Conversion between the trainer's networks and policy-core model files.
//!
//! The trainer keeps row-major `outputs x inputs` weights (what its GEMMs want); model files
//! keep `f32` layers input-major (what policy-core's inference kernel wants). A dueling head is
//! folded into a plain last layer (through policy-core's fold), so inference never sees it.

use policy_core::dynamics::Dynamics;
use policy_core::model::{
    Algorithm, Architecture, ModelHeader, ModelView, OwnedModel, QuantScales, Quantization,
    TrainingMeta,
};
use policy_core::reward::RewardParams;
use policy_core::scene::SceneSpec;
use policy_core::state::InputNorm;

use crate::nn::mlp::{Head, Layer, Mlp};

/// Why a network and a model file cannot be converted.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ExportError {
    /// The network is not `inputs -> h1 -> h2 -> outputs`.
    Shape(String),
    /// The model file could not be built or read.
    Model(policy_core::model::ModelError),
    /// The label does not fit the header's 32 bytes.
    Label(String),
}

impl std::fmt::Display for ExportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Shape(m) => write!(f, "network shape: {m}"),
            Self::Model(e) => write!(f, "model file: {e}"),
            Self::Label(l) => write!(f, "label {l:?} is longer than 32 bytes"),
        }
    }
}

impl std::error::Error for ExportError {}

impl From<policy_core::model::ModelError> for ExportError {
    fn from(e: policy_core::model::ModelError) -> Self {
        Self::Model(e)
    }
}

/// What the header records about training.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportMeta {
    /// Learner.
    pub algorithm: Algorithm,
    /// Radius used in the DR target (0 for DQN).
    pub epsilon: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Seed.
    pub seed: u64,
    /// Steps trained.
    pub steps: u64,
    /// Free-form label (at most 32 bytes), e.g. the Lipschitz method.
    pub label: String,
    /// Scene stored in the header.
    pub scene: SceneSpec,
    /// Reward parameters used in training.
    pub reward: RewardParams,
    /// Dynamics used in training.
    pub dynamics: Dynamics,
}

fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}

/// A plain network equivalent to `net` (dueling heads folded by policy-core's fold).
pub fn plain_layers(net: &Mlp) -> Result<Vec<Layer>, ExportError> {
    if net.layers.len() != 3 {
        return Err(ExportError::Shape(format!(
            "expected 3 layers, found {}",
            net.layers.len()
        )));
    }
    Ok(match net.head {
        Head::Dueling => net.fold_dueling().layers,
        Head::Plain => net.layers.clone(),
    })
}

/// An `f32` model file for `net` trained on inputs normalised by `norm`.
pub fn to_model(
    net: &Mlp,
    norm: &InputNorm<8>,
    meta: &ExportMeta,
) -> Result<OwnedModel, ExportError> {
    let layers = plain_layers(net)?;
    let dims: Vec<usize> = std::iter::once(layers[0].inputs)
        .chain(layers.iter().map(|l| l.outputs))
        .collect();
    let narrow = |v: usize| {
        u16::try_from(v).map_err(|_| ExportError::Shape(format!("width {v} does not fit u16")))
    };
    let arch = Architecture {
        inputs: narrow(dims[0])?,
        hidden1: narrow(dims[1])?,
        hidden2: narrow(dims[2])?,
        outputs: narrow(dims[3])?,
    };
    let label = heapless::String::try_from(meta.label.as_str())
        .map_err(|_| ExportError::Label(meta.label.clone()))?;
    let header = ModelHeader {
        arch,
        quant: Quantization::F32,
        scales: QuantScales::UNIT,
        norm_offset: norm.offset.iter().copied().collect(),
        norm_scale: norm.scale.iter().copied().collect(),
        scene: meta.scene.clone(),
        reward: meta.reward,
        dynamics: meta.dynamics,
        training: TrainingMeta {
            algorithm: meta.algorithm,
            epsilon: meta.epsilon,
            gamma: meta.gamma,
            seed: meta.seed,
            steps: meta.steps,
            label,
        },
    };
    let input_major: Vec<Vec<f32>> = layers
        .iter()
        .map(|l| transpose(&l.w, l.outputs, l.inputs))
        .collect();
    let model = OwnedModel::from_f32(
        header,
        [0, 1, 2].map(|k| (input_major[k].as_slice(), layers[k].b.as_slice())),
    );
    // Refuse to hand out a file that would not read back.
    ModelView::from_bytes(&model.encode()?)?;
    Ok(model)
}

/// The trainer's plain network for an `f32` model file (for Lipschitz estimates of a file).
pub fn from_model(view: &ModelView<'_>) -> Result<Mlp, ExportError> {
    let h = view.header();
    if h.quant != Quantization::F32 {
        return Err(ExportError::Shape(format!(
            "{} weights cannot be turned back into a float network",
            h.quant.name()
        )));
    }
    let words = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let layers = view
        .body()
        .layers
        .iter()
        .zip(h.arch.layer_dims())
        .map(|(l, (n_in, n_out))| Layer {
            w: transpose(&words(l.weights), n_in, n_out),
            b: words(l.bias),
            inputs: n_in,
            outputs: n_out,
        })
        .collect();
    Ok(Mlp {
        layers,
        head: Head::Plain,
    })
}
