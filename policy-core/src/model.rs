//! The `.wdrq` model file: its writer and its checked, zero-copy reader, side by side.
//!
//! # Layout
//! ```text
//! offset  size  field
//! 0       4     magic "WDRQ"
//! 4       2     format version, u16 little-endian (currently 2; version 1 float files are read)
//! 6       4     payload length P, u32 little-endian
//! 10      P     payload: postcard encoding of the model body
//! 10+P    4     CRC-32 (ISO-HDLC, as zlib) of the payload, u32 little-endian
//! ```
//! The fixed-width envelope lets any tool find the version and verify the checksum without a
//! postcard decoder. The payload holds the [`ModelHeader`] (architecture, quantization, input
//! normalisation, scene, reward, dynamics, training metadata) followed by byte blobs for the
//! input quantization records and three layers. [`ModelView::from_bytes`] borrows those blobs in
//! place, so firmware reads weights straight from flash (`include_bytes!`) and never copies them.
//!
//! Weight layouts: `f32` layers are input-major little-endian words (see [`crate::mlp`]);
//! integer layers are output-major with the records described in [`crate::fixed`].
//!
//! # Validation
//! Finite is not enough: [`ModelView::from_bytes`] and every writer also refuse values whose
//! Q-values, rewards or Lipschitz constants could overflow, so a file that loads answers every
//! accepted state with finite Q-values. The limits: `|(s - offset) * scale|` at most
//! [`MAX_NORMALISED_INPUT`] over the accepted state box
//! ([`crate::scene::Bounds::accepted_range`]); `f32` weights and biases within
//! [`MAX_F32_WEIGHT`]; dynamics entries within [`crate::dynamics::MAX_DYNAMICS_ENTRY`]; reward
//! constants and scale within [`crate::reward::MAX_REWARD_MAGNITUDE`], `delta` at least
//! [`crate::reward::MIN_DELTA`]; quantization scales exactly 1 in `f32` files, positive and at
//! most [`MAX_INTEGER_SCALE`] in integer ones.

use serde::{Deserialize, Serialize};

use crate::fixed::{
    requant_bytes, FixedLayer, FixedMlp, FixedScheme, Int16, Int8, Int8Network, INPUT_RECORD_BYTES,
};
use crate::mlp::{F32Layer, F32Mlp};

pub use crate::header::{
    Algorithm, Architecture, ModelHeader, QuantScales, Quantization, TrainingMeta, MAX_INPUTS,
};
use crate::layout::envelope;
pub use crate::model_error::{
    f32_sum_bounds, ModelError, MAX_F32_WEIGHT, MAX_INTEGER_SCALE, MAX_NORMALISED_INPUT,
};

pub use crate::layout::envelope::{FORMAT_VERSION, MAGIC, OLDEST_FLOAT_VERSION};
/// File extension of model files.
pub const EXTENSION: &str = "wdrq";
/// Most units a layer may declare (keeps size arithmetic far from overflow).
pub const MAX_UNITS: usize = 4096;
/// Bytes of the envelope before the payload.
pub const ENVELOPE_HEAD: usize = envelope::HEAD;
/// Bytes of the envelope after the payload.
pub const ENVELOPE_TAIL: usize = envelope::TAIL;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 of a payload, as stored in the envelope.
pub fn crc32(payload: &[u8]) -> u32 {
    CRC.checksum(payload)
}

/// One layer's byte blobs as stored in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerBytes<'a> {
    /// Weights in the layout of the quantization scheme.
    #[serde(borrow)]
    pub weights: &'a [u8],
    /// Biases.
    #[serde(borrow)]
    pub bias: &'a [u8],
    /// Requantization records (empty for `f32`).
    #[serde(borrow)]
    pub requant: &'a [u8],
}

/// The payload: header plus blobs. Writing takes the same type that reading yields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelBody<'a> {
    /// Metadata.
    pub header: ModelHeader,
    /// Input quantization records (empty for `f32`).
    #[serde(borrow)]
    pub input_quant: &'a [u8],
    /// The three layers.
    #[serde(borrow)]
    pub layers: [LayerBytes<'a>; 3],
}

fn expect_len(field: &'static str, bytes: &[u8], expected: usize) -> Result<(), ModelError> {
    if bytes.len() == expected {
        Ok(())
    } else {
        Err(ModelError::ShapeMismatch {
            field,
            expected,
            found: bytes.len(),
        })
    }
}

const LAYER_FIELDS: [[&str; 3]; 3] = [
    ["layer 0 weights", "layer 0 bias", "layer 0 requant"],
    ["layer 1 weights", "layer 1 bias", "layer 1 requant"],
    ["layer 2 weights", "layer 2 bias", "layer 2 requant"],
];

/// Checks the header and every blob length against the header's own architecture and scheme.
/// Envelope-independent structure: shapes, normalisation, blob lengths.
fn validate_structure(body: &ModelBody<'_>) -> Result<(), ModelError> {
    let h = &body.header;
    let arch = h.arch;
    for (field, v) in [
        ("inputs", arch.inputs),
        ("hidden1", arch.hidden1),
        ("hidden2", arch.hidden2),
        ("outputs", arch.outputs),
    ] {
        let v = usize::from(v);
        if v == 0 || v > MAX_UNITS {
            return Err(ModelError::ShapeMismatch {
                field,
                expected: MAX_UNITS.min(v.max(1)),
                found: v,
            });
        }
    }
    let inputs = usize::from(arch.inputs);
    if inputs > MAX_INPUTS {
        return Err(ModelError::ShapeMismatch {
            field: "inputs",
            expected: MAX_INPUTS,
            found: inputs,
        });
    }
    for (field, v) in [
        ("norm_offset", &h.norm_offset),
        ("norm_scale", &h.norm_scale),
    ] {
        if v.len() != inputs {
            return Err(ModelError::ShapeMismatch {
                field,
                expected: inputs,
                found: v.len(),
            });
        }
    }
    for (input, (o, s)) in h.norm_offset.iter().zip(&h.norm_scale).enumerate() {
        if !o.is_finite() || !s.is_finite() || *s == 0.0 {
            return Err(ModelError::InvalidNormalisation { input });
        }
    }
    let integer = h.quant != Quantization::F32;
    let in_bytes = if integer { INPUT_RECORD_BYTES } else { 0 };
    expect_len("input quantization", body.input_quant, inputs * in_bytes)?;
    for (k, ((layer, (n_in, n_out)), names)) in body
        .layers
        .iter()
        .zip(arch.layer_dims())
        .zip(LAYER_FIELDS)
        .enumerate()
    {
        let w_bytes = h.quant.weight_bytes(k);
        let bias_bytes = match w_bytes {
            4 => 4 * n_out,
            1 => Int8::bias_bytes(n_out),
            _ => Int16::bias_bytes(n_out),
        };
        expect_len(names[0], layer.weights, n_in * n_out * w_bytes)?;
        expect_len(names[1], layer.bias, bias_bytes)?;
        let r_bytes = if integer { requant_bytes(n_out) } else { 0 };
        expect_len(names[2], layer.requant, r_bytes)?;
    }
    Ok(())
}

/// Structure and contents: what every writer checks and what [`ModelView::from_bytes`]
/// accepts.
fn validate_body(body: &ModelBody<'_>) -> Result<(), ModelError> {
    validate_structure(body)?;
    validate_contents(body)
}

/// The numbers a structurally sound file holds: header scene, reward, dynamics, input
/// normalisation over the accepted states, quantization scales and training record, and
/// `f32` weights within [`MAX_F32_WEIGHT`]. Together they keep every Q-value of an accepted
/// state finite (see [`MAX_NORMALISED_INPUT`]).
fn validate_contents(body: &ModelBody<'_>) -> Result<(), ModelError> {
    let h = &body.header;
    h.scene.validate(0.0).map_err(ModelError::Scene)?;
    h.reward.validate().map_err(ModelError::Reward)?;
    h.dynamics.validate().map_err(ModelError::Dynamics)?;
    check_normalisation_reach(h)?;
    check_quant_scales(h)?;
    let t = &h.training;
    if !(t.gamma >= 0.0 && t.gamma < 1.0) {
        return Err(ModelError::InvalidTraining { field: "gamma" });
    }
    if !(t.epsilon.is_finite() && t.epsilon >= 0.0) {
        return Err(ModelError::InvalidTraining { field: "epsilon" });
    }
    if h.quant == Quantization::F32 {
        for (k, layer) in body.layers.iter().enumerate() {
            check_f32_range(layer.weights, k, "weights")?;
            check_f32_range(layer.bias, k, "bias")?;
        }
    }
    Ok(())
}

/// Every accepted state (each coordinate within its [`crate::scene::Bounds::accepted_range`]
/// of the header's validated scene) normalises to inputs of at most [`MAX_NORMALISED_INPUT`]
/// in magnitude. Evaluated in `f64`, where nothing of this size overflows.
fn check_normalisation_reach(h: &ModelHeader) -> Result<(), ModelError> {
    let limit = f64::from(MAX_NORMALISED_INPUT);
    for (input, (&offset, &scale)) in h.norm_offset.iter().zip(&h.norm_scale).enumerate() {
        let (lo, hi) = h.scene.bounds.accepted_range(input);
        let (lo, hi, o, s) = (
            f64::from(lo),
            f64::from(hi),
            f64::from(offset),
            f64::from(scale),
        );
        let reach = libm::fabs(lo - o).max(libm::fabs(hi - o)) * libm::fabs(s);
        if reach <= limit {
            continue;
        }
        // Centred on the range, the offset reaches least: beyond the limit even then, the
        // scale is what is wrong.
        let (field, value) = if (hi - lo) * 0.5 * libm::fabs(s) > limit {
            ("norm_scale", scale)
        } else {
            ("norm_offset", offset)
        };
        return Err(ModelError::NormalisationOutOfRange {
            field,
            input,
            value,
            reach,
        });
    }
    Ok(())
}

/// An `f32` file carries [`QuantScales::UNIT`] (what every float writer writes); an integer
/// file's scales are positive and at most [`MAX_INTEGER_SCALE`] (the output scale turns its
/// integers into Q-values).
fn check_quant_scales(h: &ModelHeader) -> Result<(), ModelError> {
    let s = h.scales;
    let float = h.quant == Quantization::F32;
    for (field, value) in [
        ("input", s.input),
        ("hidden1", s.hidden1),
        ("hidden2", s.hidden2),
        ("output", s.output),
    ] {
        let fits = if float {
            value == 1.0
        } else {
            value > 0.0 && value <= MAX_INTEGER_SCALE
        };
        if !fits {
            return Err(ModelError::InvalidQuantScale {
                field,
                value,
                format: h.quant.name(),
            });
        }
    }
    Ok(())
}

/// Every little-endian `f32` in `bytes` is finite and at most [`MAX_F32_WEIGHT`] in size.
fn check_f32_range(bytes: &[u8], layer: usize, part: &'static str) -> Result<(), ModelError> {
    let bad = bytes.chunks_exact(4).position(|c| {
        let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        !v.is_finite() || v.abs() > MAX_F32_WEIGHT
    });
    match bad {
        Some(index) => Err(ModelError::WeightOutOfRange { layer, part, index }),
        None => Ok(()),
    }
}

/// A validated model file, borrowing its weight blobs from the input bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelView<'a> {
    body: ModelBody<'a>,
    crc: u32,
}

impl<'a> ModelView<'a> {
    /// Checks envelope, checksum, header and blob sizes; every error has its own variant.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        let view = Self::from_trusted_bytes(bytes)?;
        validate_contents(&view.body)?;
        Ok(view)
    }

    /// [`ModelView::from_bytes`] without the content checks (header scene, reward, dynamics,
    /// training record, `f32` weight ranges): envelope, CRC and structure only, so no float
    /// code is linked. For images whose build already ran `from_bytes` on the same bytes (the
    /// firmware's `build.rs` does); accessors and inference stay panic-free either way.
    pub fn from_trusted_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        let (payload, version) = open_envelope(bytes)?;
        let body: ModelBody<'a> = match postcard::take_from_bytes(payload) {
            Ok((body, [])) => body,
            Ok((_, rest)) => return Err(ModelError::TrailingPayload { extra: rest.len() }),
            Err(_) => return Err(ModelError::Malformed),
        };
        if version != FORMAT_VERSION && body.header.quant != Quantization::F32 {
            return Err(ModelError::ObsoleteIntegerLayout { found: version });
        }
        validate_structure(&body)?;
        Ok(Self {
            body,
            crc: crc32(payload),
        })
    }

    /// The metadata.
    pub fn header(&self) -> &ModelHeader {
        &self.body.header
    }

    /// The raw body, blobs included (for inspection and re-encoding).
    pub fn body(&self) -> &ModelBody<'a> {
        &self.body
    }

    /// The payload CRC-32, which doubles as the model id.
    pub fn model_id(&self) -> u32 {
        self.crc
    }

    fn expect_arch<const I: usize, const H1: usize, const H2: usize, const O: usize>(
        &self,
    ) -> Result<(), ModelError> {
        let a = self.body.header.arch;
        for (field, expected, found) in [
            ("inputs", I, a.inputs),
            ("hidden1", H1, a.hidden1),
            ("hidden2", H2, a.hidden2),
            ("outputs", O, a.outputs),
        ] {
            if usize::from(found) != expected {
                return Err(ModelError::ShapeMismatch {
                    field,
                    expected,
                    found: usize::from(found),
                });
            }
        }
        Ok(())
    }

    /// The input normalisation as fixed-size arrays.
    pub fn normalisation<const I: usize>(&self) -> Result<([f32; I], [f32; I]), ModelError> {
        let h = &self.body.header;
        let mut offset = [0.0; I];
        let mut scale = [0.0; I];
        if h.norm_offset.len() != I {
            return Err(ModelError::ShapeMismatch {
                field: "inputs",
                expected: I,
                found: h.norm_offset.len(),
            });
        }
        offset.copy_from_slice(&h.norm_offset);
        scale.copy_from_slice(&h.norm_scale);
        Ok((offset, scale))
    }

    /// The float network, if the file holds `f32` weights of exactly this shape.
    pub fn f32_mlp<const I: usize, const H1: usize, const H2: usize, const O: usize>(
        &self,
    ) -> Result<F32Mlp<'a, I, H1, H2, O>, ModelError> {
        if self.body.header.quant != Quantization::F32 {
            return Err(ModelError::WrongQuantization {
                expected: "f32",
                found: self.body.header.quant.name(),
            });
        }
        self.expect_arch::<I, H1, H2, O>()?;
        let (offset, scale) = self.normalisation::<I>()?;
        let layers = self.body.layers.map(|l| F32Layer {
            weights: l.weights.as_chunks::<4>().0,
            bias: l.bias.as_chunks::<4>().0,
        });
        Ok(F32Mlp::new(layers, offset, scale)?)
    }

    /// The integer network, if the file holds weights of scheme `S` and exactly this shape.
    pub fn fixed_mlp<
        S: FixedScheme,
        const I: usize,
        const H1: usize,
        const H2: usize,
        const O: usize,
    >(
        &self,
    ) -> Result<FixedMlp<'a, S, I, H1, H2, O>, ModelError> {
        let (bits, wanted) = match (self.body.header.quant, S::WEIGHT_BYTES) {
            (Quantization::Int8 { activation_bits }, 1) => (activation_bits, "i8"),
            (Quantization::Int16, 2) => (16, "i16"),
            (_, 1) => (0, "i8"),
            (_, _) => (0, "i16"),
        };
        self.integer_mlp(bits, wanted)
    }

    /// The int8 network with an int16 output layer, if the file is
    /// [`Quantization::Int8WideOutput`] of exactly this shape.
    pub fn wide_output_mlp<const I: usize, const H1: usize, const H2: usize, const O: usize>(
        &self,
    ) -> Result<FixedMlp<'a, Int8, I, H1, H2, O, Int16>, ModelError> {
        let bits = match self.body.header.quant {
            Quantization::Int8WideOutput { activation_bits } => activation_bits,
            _ => 0,
        };
        self.integer_mlp(bits, "i8o16")
    }

    /// The int8 network, all-int8 or with an int16 output layer, if the file holds one of
    /// exactly this shape.
    pub fn int8_network<const I: usize, const H1: usize, const H2: usize, const O: usize>(
        &self,
    ) -> Result<Int8Network<'a, I, H1, H2, O>, ModelError> {
        match self.body.header.quant {
            Quantization::Int8WideOutput { .. } => {
                Ok(Int8Network::WideOutput(self.wide_output_mlp()?))
            }
            _ => Ok(Int8Network::Int8(self.fixed_mlp()?)),
        }
    }

    /// Shape check and `FixedMlp::new` over the blobs; `bits == 0` means the scheme is wrong.
    fn integer_mlp<
        S: FixedScheme,
        const I: usize,
        const H1: usize,
        const H2: usize,
        const O: usize,
        SO: FixedScheme,
    >(
        &self,
        bits: u8,
        wanted: &'static str,
    ) -> Result<FixedMlp<'a, S, I, H1, H2, O, SO>, ModelError> {
        if bits == 0 {
            return Err(ModelError::WrongQuantization {
                expected: wanted,
                found: self.body.header.quant.name(),
            });
        }
        self.expect_arch::<I, H1, H2, O>()?;
        let layers = self.body.layers.map(|l| FixedLayer {
            weights: l.weights,
            bias: l.bias,
            requant: l.requant,
        });
        Ok(FixedMlp::new(self.body.input_quant, layers, bits)?)
    }
}

/// Verifies magic, version, length and checksum; returns the payload and the version.
fn open_envelope(bytes: &[u8]) -> Result<(&[u8], u16), ModelError> {
    let truncated = |needed| ModelError::Truncated {
        needed,
        found: bytes.len(),
    };
    let head: &[u8; ENVELOPE_HEAD] = bytes
        .get(..ENVELOPE_HEAD)
        .and_then(|h| h.try_into().ok())
        .ok_or(truncated(ENVELOPE_HEAD))?;
    if head[envelope::MAGIC_FIELD] != MAGIC {
        return Err(ModelError::BadMagic);
    }
    let (version, len) = envelope::read_head(head);
    if !(OLDEST_FLOAT_VERSION..=FORMAT_VERSION).contains(&version) {
        return Err(ModelError::UnsupportedVersion { found: version });
    }
    let len = len as usize;
    let total = ENVELOPE_HEAD
        .saturating_add(len)
        .saturating_add(ENVELOPE_TAIL);
    if bytes.len() < total {
        return Err(truncated(total));
    }
    if bytes.len() > total {
        return Err(ModelError::TrailingBytes {
            extra: bytes.len() - total,
        });
    }
    let payload = &bytes[ENVELOPE_HEAD..ENVELOPE_HEAD + len];
    let tail = &bytes[ENVELOPE_HEAD + len..];
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    let computed = crc32(payload);
    if stored != computed {
        return Err(ModelError::ChecksumMismatch { stored, computed });
    }
    Ok((payload, version))
}

/// Encodes a body into `out` without allocating; returns the bytes written.
///
/// The body is validated first with the same checks the reader applies, so a written file
/// always reads back.
pub fn encode_into(body: &ModelBody<'_>, out: &mut [u8]) -> Result<usize, ModelError> {
    validate_body(body)?;
    if out.len() < ENVELOPE_HEAD + ENVELOPE_TAIL {
        return Err(ModelError::Encode {
            needed: ENVELOPE_HEAD + ENVELOPE_TAIL,
        });
    }
    let tail_start = out.len() - ENVELOPE_TAIL;
    let len = match postcard::to_slice(body, &mut out[ENVELOPE_HEAD..tail_start]) {
        Ok(written) => written.len(),
        Err(_) => return Err(ModelError::Encode { needed: 0 }),
    };
    let len32 = u32::try_from(len).map_err(|_| ModelError::Encode { needed: len })?;
    out[..ENVELOPE_HEAD].copy_from_slice(&envelope::head(len32));
    let crc = crc32(&out[ENVELOPE_HEAD..ENVELOPE_HEAD + len]);
    out[ENVELOPE_HEAD + len..ENVELOPE_HEAD + len + 4].copy_from_slice(&crc.to_le_bytes());
    Ok(ENVELOPE_HEAD + len + ENVELOPE_TAIL)
}

/// Encodes a body into a new buffer.
#[cfg(feature = "alloc")]
pub fn encode(body: &ModelBody<'_>) -> Result<alloc::vec::Vec<u8>, ModelError> {
    validate_body(body)?;
    encode_unvalidated(body)
}

/// Encodes a body into a new buffer without validating it: a CRC-valid file that
/// [`ModelView::from_bytes`] may refuse. For tests and fuzz harnesses that need such files;
/// every reader still validates what it reads.
#[cfg(feature = "alloc")]
pub fn encode_unvalidated(body: &ModelBody<'_>) -> Result<alloc::vec::Vec<u8>, ModelError> {
    let payload = postcard::to_allocvec(body).map_err(|_| ModelError::Encode { needed: 0 })?;
    let len32 = u32::try_from(payload.len()).map_err(|_| ModelError::Encode {
        needed: payload.len(),
    })?;
    let mut out = alloc::vec::Vec::with_capacity(payload.len() + ENVELOPE_HEAD + ENVELOPE_TAIL);
    out.extend_from_slice(&envelope::head(len32));
    out.extend_from_slice(&payload);
    out.extend_from_slice(&crc32(&payload).to_le_bytes());
    Ok(out)
}

/// Little-endian bytes of `f32` values (for building `f32` layer blobs).
#[cfg(feature = "alloc")]
pub fn f32_bytes(values: &[f32]) -> alloc::vec::Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A model whose blobs are owned, for writers that assemble a file (trainer, quantizer, tests).
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedModel {
    /// Metadata.
    pub header: ModelHeader,
    /// Input quantization records (empty for `f32`).
    pub input_quant: alloc::vec::Vec<u8>,
    /// `[weights, bias, requant]` of each layer.
    pub layers: [[alloc::vec::Vec<u8>; 3]; 3],
}

#[cfg(feature = "alloc")]
impl OwnedModel {
    /// A float model from input-major weights and biases of the three layers.
    pub fn from_f32(header: ModelHeader, layers: [(&[f32], &[f32]); 3]) -> Self {
        Self {
            header,
            input_quant: alloc::vec::Vec::new(),
            layers: layers.map(|(w, b)| [f32_bytes(w), f32_bytes(b), alloc::vec::Vec::new()]),
        }
    }

    /// An owned copy of a validated model, to edit some blobs and encode again.
    pub fn from_view(view: &ModelView<'_>) -> Self {
        let body = view.body();
        Self {
            header: body.header.clone(),
            input_quant: body.input_quant.to_vec(),
            layers: body
                .layers
                .map(|l| [l.weights.to_vec(), l.bias.to_vec(), l.requant.to_vec()]),
        }
    }

    /// A borrowed body for encoding.
    pub fn body(&self) -> ModelBody<'_> {
        ModelBody {
            header: self.header.clone(),
            input_quant: &self.input_quant,
            layers: [0, 1, 2].map(|k| LayerBytes {
                weights: &self.layers[k][0],
                bias: &self.layers[k][1],
                requant: &self.layers[k][2],
            }),
        }
    }

    /// Encodes the model into file bytes.
    pub fn encode(&self) -> Result<alloc::vec::Vec<u8>, ModelError> {
        encode(&self.body())
    }
}
