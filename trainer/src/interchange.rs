//! Networks trained elsewhere: safetensors in, a policy-core model out, and back.
//!
//! A safetensors file holds tensors by name and a free-text metadata map, and nothing about
//! what its numbers mean. [`ImportSpec`] says what the file does not: the names of the three
//! `Linear` layers (PyTorch's `[out, in]` weights, `y = W x + b`, ReLU between), an optional
//! dueling head (`value` and `adv` rows, folded by policy-core's fold exactly as a trained
//! dueling net is), which output is which of our actions, and whether the inputs are raw
//! metres (the normalisation is then folded into the first layer, so the file takes
//! policy-core's normalised state like every trained model).
//!
//! [`to_safetensors`] writes a float model the other way round, with metadata naming the
//! conventions and the full header, so importing an export rebuilds the same file.

use std::collections::{BTreeMap, HashMap};

use policy_core::actions::{ACTION_COUNT, MOVE_ACTIONS, NULL_ACTION};
use policy_core::model::{ModelHeader, ModelView};
use policy_core::state::InputNorm;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::export::{from_model, to_model, ExportError, ExportMeta};
use crate::nn::mlp::{Head, Layer, Mlp};

/// Inputs of the paper's network.
pub const INPUTS: usize = 8;
/// Hidden widths of the paper's network.
pub const HIDDEN: usize = 150;
/// Metadata key of an exported file's full model header (JSON).
pub const HEADER_KEY: &str = "wdrq_header";
/// Metadata key naming an exported file's conventions.
pub const FORMAT_KEY: &str = "format";
/// Value of [`FORMAT_KEY`] in files this module writes.
pub const FORMAT_VALUE: &str = "wdrq-f32";

/// Why a safetensors file cannot become a model (or a model a safetensors file).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum InterchangeError {
    /// The bytes are not a safetensors file.
    NotSafetensors(String),
    /// A tensor the conventions need is absent.
    MissingTensor(String),
    /// Tensors the conventions do not use (nothing is dropped silently).
    ExtraTensors(Vec<String>),
    /// A tensor has the wrong shape.
    Shape {
        /// Tensor name.
        name: String,
        /// The shape the conventions need.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A tensor is not `F32`.
    Dtype {
        /// Tensor name.
        name: String,
        /// Its data type.
        dtype: String,
    },
    /// A weight or bias is NaN or infinite.
    NonFinite {
        /// Tensor name.
        name: String,
        /// Flat index of the first bad value.
        index: usize,
    },
    /// The output order is not a permutation of our actions.
    OutputOrder(String),
    /// The metadata of an exported file is damaged.
    Metadata(String),
    /// The network could not become a model file (or be read from one).
    Model(ExportError),
}

impl std::fmt::Display for InterchangeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotSafetensors(m) => write!(f, "not a safetensors file: {m}"),
            Self::MissingTensor(n) => write!(f, "tensor {n:?} is missing"),
            Self::ExtraTensors(n) => write!(
                f,
                "tensors {n:?} are not used by these conventions (check --layers / --dueling)"
            ),
            Self::Shape {
                name,
                expected,
                found,
            } => write!(
                f,
                "tensor {name:?} has shape {found:?}, expected {expected:?}"
            ),
            Self::Dtype { name, dtype } => {
                write!(f, "tensor {name:?} is {dtype}; only F32 is read")
            }
            Self::NonFinite { name, index } => {
                write!(f, "tensor {name:?} value {index} is not finite")
            }
            Self::OutputOrder(m) => write!(f, "output order: {m}"),
            Self::Metadata(m) => write!(f, "metadata: {m}"),
            Self::Model(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for InterchangeError {}

impl From<ExportError> for InterchangeError {
    fn from(e: ExportError) -> Self {
        Self::Model(e)
    }
}

/// What a safetensors file does not say about its network.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSpec {
    /// Names of the three `Linear` layers; their tensors are `NAME.weight` and `NAME.bias`.
    /// With a dueling head the third name is unused.
    pub layers: [String; 3],
    /// Value and advantage layer names of a dueling head (`Q = V + A - mean A`).
    pub dueling: Option<[String; 2]>,
    /// Our action index (0..9, 8 the null action) of each of the file's outputs, in order.
    /// Eight entries leave the null output at zero (the policy never ranks it).
    pub output_order: Vec<usize>,
    /// The network reads raw metres; otherwise policy-core's normalised state.
    pub raw_inputs: bool,
}

impl ImportSpec {
    /// The paper authors' published networks (`../shared/authors-weights/README.md`):
    /// `fc1..fc3` (or `value`/`adv` for the DQN), output `i < 8` the move at angle
    /// `pi/2 + i pi/4`, output 8 the null action, raw inputs in metres.
    pub fn authors(dueling: bool) -> Self {
        let moves = (0..MOVE_ACTIONS).map(|i| (i + 2) % MOVE_ACTIONS);
        Self {
            layers: ["fc1".into(), "fc2".into(), "fc3".into()],
            dueling: dueling.then(|| ["value".into(), "adv".into()]),
            output_order: if dueling {
                moves.collect()
            } else {
                moves.chain([NULL_ACTION]).collect()
            },
            raw_inputs: true,
        }
    }

    /// The conventions [`to_safetensors`] writes: our order, normalised inputs.
    pub fn wdrq() -> Self {
        Self {
            layers: ["fc1".into(), "fc2".into(), "fc3".into()],
            dueling: None,
            output_order: (0..ACTION_COUNT).collect(),
            raw_inputs: false,
        }
    }
}

/// Parses an output order given as our indices (`2,3,4,5,6,7,0,1,8`) or as angles in
/// degrees counter-clockwise from +x with `null` for the null action
/// (`90,135,180,225,270,315,0,45,null`).
pub fn parse_output_order(text: &str, angles: bool) -> Result<Vec<usize>, InterchangeError> {
    let bad = |m: String| InterchangeError::OutputOrder(m);
    let order = text
        .split(',')
        .map(str::trim)
        .enumerate()
        .map(|(i, t)| {
            if angles {
                if t.eq_ignore_ascii_case("null") {
                    return Ok(NULL_ACTION);
                }
                let deg: f64 = t
                    .parse()
                    .map_err(|_| bad(format!("entry {i} {t:?} is not an angle or null")))?;
                let steps = deg / 45.0;
                if !deg.is_finite() || (steps - steps.round()).abs() > 1e-9 {
                    return Err(bad(format!(
                        "entry {i}: {t} degrees is not a multiple of 45"
                    )));
                }
                Ok((steps.round() as i64).rem_euclid(MOVE_ACTIONS as i64) as usize)
            } else {
                t.parse::<usize>()
                    .map_err(|_| bad(format!("entry {i} {t:?} is not an action index")))
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    check_order(&order)?;
    Ok(order)
}

/// An order must name each of the eight moves once, and the null action at most once.
fn check_order(order: &[usize]) -> Result<(), InterchangeError> {
    let bad = |m: String| Err(InterchangeError::OutputOrder(m));
    if order.len() != MOVE_ACTIONS && order.len() != ACTION_COUNT {
        return bad(format!(
            "{} entries; need {MOVE_ACTIONS} (moves) or {ACTION_COUNT} (moves and null)",
            order.len()
        ));
    }
    let mut seen = [false; ACTION_COUNT];
    for (i, &a) in order.iter().enumerate() {
        if a >= ACTION_COUNT {
            return bad(format!("entry {i} is {a}; actions are 0..{ACTION_COUNT}"));
        }
        if std::mem::replace(&mut seen[a], true) {
            return bad(format!("action {a} appears twice: not a permutation"));
        }
    }
    if let Some(a) = (0..MOVE_ACTIONS).find(|&a| !seen[a]) {
        return bad(format!("move {a} has no output: not a permutation"));
    }
    Ok(())
}

/// The file's tensors, read once and checked as they are used.
struct Tensors<'a> {
    file: SafeTensors<'a>,
    used: Vec<String>,
}

impl<'a> Tensors<'a> {
    fn get(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>, InterchangeError> {
        let view: TensorView<'a> = self
            .file
            .tensor(name)
            .map_err(|_| InterchangeError::MissingTensor(name.into()))?;
        self.used.push(name.into());
        if view.shape() != shape {
            return Err(InterchangeError::Shape {
                name: name.into(),
                expected: shape.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        if view.dtype() != Dtype::F32 {
            return Err(InterchangeError::Dtype {
                name: name.into(),
                dtype: format!("{:?}", view.dtype()),
            });
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(InterchangeError::NonFinite {
                name: name.into(),
                index,
            });
        }
        Ok(values)
    }

    fn linear(
        &mut self,
        name: &str,
        inputs: usize,
        outputs: usize,
    ) -> Result<Layer, InterchangeError> {
        let w = self.get(&format!("{name}.weight"), &[outputs, inputs])?;
        let b = self.get(&format!("{name}.bias"), &[outputs])?;
        Ok(Layer {
            w,
            b,
            inputs,
            outputs,
        })
    }
}

/// The plain 8-150-150-9 network (trainer layout, on policy-core's normalised state `norm`)
/// in a safetensors file read under `spec`.
pub fn import(
    bytes: &[u8],
    spec: &ImportSpec,
    norm: &InputNorm<INPUTS>,
) -> Result<Mlp, InterchangeError> {
    check_order(&spec.output_order)?;
    let file = SafeTensors::deserialize(bytes)
        .map_err(|e| InterchangeError::NotSafetensors(e.to_string()))?;
    let mut t = Tensors {
        file,
        used: Vec::new(),
    };
    let outs = spec.output_order.len();
    let mut first = t.linear(&spec.layers[0], INPUTS, HIDDEN)?;
    let second = t.linear(&spec.layers[1], HIDDEN, HIDDEN)?;
    let last = match &spec.dueling {
        None => t.linear(&spec.layers[2], HIDDEN, outs)?,
        Some([value, adv]) => {
            let v = t.linear(value, HIDDEN, 1)?;
            let a = t.linear(adv, HIDDEN, outs)?;
            // Our dueling layout: row 0 the value, rows 1.. the advantages.
            let net = Mlp {
                layers: vec![Layer {
                    w: [v.w, a.w].concat(),
                    b: [v.b, a.b].concat(),
                    inputs: HIDDEN,
                    outputs: outs + 1,
                }],
                head: Head::Dueling,
            };
            net.fold_dueling().layers.remove(0)
        }
    };
    let mut extra: Vec<String> = t
        .file
        .names()
        .into_iter()
        .filter(|n| !t.used.iter().any(|u| u == n))
        .map(String::from)
        .collect();
    if !extra.is_empty() {
        extra.sort();
        return Err(InterchangeError::ExtraTensors(extra));
    }
    if spec.raw_inputs {
        fold_normalisation(&mut first, norm);
    }
    let mut out = Layer {
        w: vec![0.0; ACTION_COUNT * HIDDEN],
        b: vec![0.0; ACTION_COUNT],
        inputs: HIDDEN,
        outputs: ACTION_COUNT,
    };
    for (row, &a) in spec.output_order.iter().enumerate() {
        out.w[a * HIDDEN..(a + 1) * HIDDEN]
            .copy_from_slice(&last.w[row * HIDDEN..(row + 1) * HIDDEN]);
        out.b[a] = last.b[row];
    }
    let net = Mlp {
        layers: vec![first, second, out],
        head: Head::Plain,
    };
    net.validate()
        .map_err(|e| InterchangeError::Model(ExportError::Shape(e.to_string())))?;
    Ok(net)
}

/// The model file (bytes) of the network [`import`] reads, with `meta` in its header.
pub fn import_model(
    bytes: &[u8],
    spec: &ImportSpec,
    norm: &InputNorm<INPUTS>,
    meta: &ExportMeta,
) -> Result<Vec<u8>, InterchangeError> {
    let net = import(bytes, spec, norm)?;
    let model = to_model(&net, norm, meta)?;
    model
        .encode()
        .map_err(|e| InterchangeError::Model(e.into()))
}

/// A first layer on raw metres `s` rewritten for `n = (s - offset) * scale`:
/// `W s + b = (W / scale) n + (b + W offset)`, in f64 and rounded once.
fn fold_normalisation(layer: &mut Layer, norm: &InputNorm<INPUTS>) {
    for (row, b) in layer.w.chunks_exact_mut(INPUTS).zip(layer.b.iter_mut()) {
        let shift: f64 = row
            .iter()
            .zip(&norm.offset)
            .map(|(&w, &o)| w as f64 * o as f64)
            .sum();
        *b = (*b as f64 + shift) as f32;
        for (w, &k) in row.iter_mut().zip(&norm.scale) {
            *w = (*w as f64 / k as f64) as f32;
        }
    }
}

/// The header an exported file carries in its metadata, if it is one of ours.
pub fn exported_header(bytes: &[u8]) -> Result<Option<ModelHeader>, InterchangeError> {
    let meta = metadata(bytes)?;
    if meta.get(FORMAT_KEY).map(String::as_str) != Some(FORMAT_VALUE) {
        return Ok(None);
    }
    let text = meta
        .get(HEADER_KEY)
        .ok_or_else(|| InterchangeError::Metadata(format!("{HEADER_KEY} is missing")))?;
    serde_json::from_str(text)
        .map(Some)
        .map_err(|e| InterchangeError::Metadata(format!("{HEADER_KEY}: {e}")))
}

/// The file's metadata map (empty when it has none).
pub fn metadata(bytes: &[u8]) -> Result<HashMap<String, String>, InterchangeError> {
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| InterchangeError::NotSafetensors(e.to_string()))?;
    Ok(meta.metadata().clone().unwrap_or_default())
}

/// A float model file as safetensors: `fc1..fc3` in PyTorch's `[out, in]` layout on
/// policy-core's normalised state, our action order, and metadata saying so.
pub fn to_safetensors(model: &[u8]) -> Result<Vec<u8>, InterchangeError> {
    let view = ModelView::from_bytes(model).map_err(|e| InterchangeError::Model(e.into()))?;
    let net = from_model(&view)?;
    let header = view.header();
    let bytes_of = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let mut blobs: BTreeMap<String, (Vec<usize>, Vec<u8>)> = BTreeMap::new();
    for (k, l) in net.layers.iter().enumerate() {
        let name = format!("fc{}", k + 1);
        blobs.insert(
            format!("{name}.weight"),
            (vec![l.outputs, l.inputs], bytes_of(&l.w)),
        );
        blobs.insert(format!("{name}.bias"), (vec![l.outputs], bytes_of(&l.b)));
    }
    let views = blobs
        .iter()
        .map(|(n, (shape, data))| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|v| (n.clone(), v))
                .map_err(|e| InterchangeError::Metadata(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let header_json =
        serde_json::to_string(header).map_err(|e| InterchangeError::Metadata(e.to_string()))?;
    let meta: HashMap<String, String> = [
        (FORMAT_KEY, FORMAT_VALUE.to_string()),
        (
            "activation",
            "ReLU after fc1 and fc2; y = W x + b with W stored [out, in] (PyTorch)".into(),
        ),
        (
            "input",
            format!(
                "policy-core's normalised state n = (s - offset) * scale of the 8 raw values in \
                 metres (robot x, y, goal x, y, obstacle-1 x, y, obstacle-2 x, y); \
                 offset {:?}, scale {:?}",
                header.norm_offset.as_slice(),
                header.norm_scale.as_slice()
            ),
        ),
        (
            "outputs",
            "9 Q-values: index i < 8 is the unit move at angle i*pi/4 counter-clockwise from +x, \
             index 8 the null action"
                .into(),
        ),
        (HEADER_KEY, header_json),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    safetensors::serialize(views, Some(meta)).map_err(|e| InterchangeError::Metadata(e.to_string()))
}
