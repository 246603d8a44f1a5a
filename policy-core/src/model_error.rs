//! Why bytes are not a usable model ([`crate::model::ModelView::from_bytes`] and the writers).

use crate::dynamics::DynamicsError;
use crate::fixed::FixedError;
use crate::layout::envelope::FORMAT_VERSION;
use crate::mlp::ShapeError;
use crate::reward::RewardError;
use crate::scene::SceneError;

/// Largest magnitude an `f32` weight or bias of a model file may have. Trained and imported
/// networks stay below 1e3; a file beyond this is damaged or adversarial, and its Q-values
/// would overflow to infinities in a 150-wide layer.
pub const MAX_F32_WEIGHT: f32 = 1e6;

/// Largest magnitude a normalised network input `(s - offset) * scale` may reach for a state
/// the policy accepts (each coordinate within [`crate::scene::Bounds::accepted_range`]).
///
/// With every weight and bias within [`MAX_F32_WEIGHT`], at most [`crate::header::MAX_INPUTS`]
/// inputs and [`crate::model::MAX_UNITS`] units a layer, the layers' sums stay below 3.3e13,
/// 1.4e23 and 5.5e32 (see [`f32_sum_bounds`]): every Q-value of such a state is finite. The
/// trainer maps the map to `[-1, 1]`, so its models reach 2.
pub const MAX_NORMALISED_INPUT: f32 = 1e6;

/// Largest quantization scale of an integer file: any `i32` output (below 2.2e9) times it
/// stays below 2.2e38, finite in `f32`. The quantizer's scales of a valid float model stay
/// below 1e28 (its Q-values are below 5.5e32 and the output has 20 fractional bits).
pub const MAX_INTEGER_SCALE: f32 = 1e29;

/// Upper bounds on the magnitudes of the three layers' outputs of a network whose inputs lie
/// within [`MAX_NORMALISED_INPUT`], weights and biases within [`MAX_F32_WEIGHT`], and widths
/// within `inputs` and `units`; computed in `f64`, so an overflow of `f32` shows as a bound
/// above `f32::MAX`.
pub fn f32_sum_bounds(inputs: usize, units: usize) -> [f64; 3] {
    let w = f64::from(MAX_F32_WEIGHT);
    let layer = |fan_in: usize, x: f64| fan_in as f64 * w * x + w;
    let h1 = layer(inputs, f64::from(MAX_NORMALISED_INPUT));
    let h2 = layer(units, h1);
    [h1, h2, layer(units, h2)]
}

/// Why bytes are not a usable model.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// An integer model in a format version whose integer layout this build no longer reads.
    ObsoleteIntegerLayout {
        /// The version in the file.
        found: u16,
    },
    /// The input ends before the envelope says it should.
    Truncated {
        /// Bytes the envelope needs.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first four bytes are not `WDRQ`.
    BadMagic,
    /// A format version this build cannot read.
    UnsupportedVersion {
        /// The version in the file.
        found: u16,
    },
    /// Bytes follow the checksum.
    TrailingBytes {
        /// How many.
        extra: usize,
    },
    /// The checksum matched, but the payload holds bytes after the model body.
    TrailingPayload {
        /// How many.
        extra: usize,
    },
    /// The payload does not match its CRC-32 (a flipped bit or a damaged copy).
    ChecksumMismatch {
        /// CRC stored in the file.
        stored: u32,
        /// CRC of the payload as read.
        computed: u32,
    },
    /// The checksum matched but the payload is not a valid postcard model body.
    Malformed,
    /// A dimension differs from what the file or the caller requires.
    ShapeMismatch {
        /// Which dimension or blob.
        field: &'static str,
        /// Required value.
        expected: usize,
        /// Value found.
        found: usize,
    },
    /// The weights are in another format than the one requested.
    WrongQuantization {
        /// Scheme requested.
        expected: &'static str,
        /// Scheme in the file.
        found: &'static str,
    },
    /// A normalisation value is NaN, infinite, or a zero scale.
    InvalidNormalisation {
        /// Input index.
        input: usize,
    },
    /// A normalisation offset or scale maps a state the policy accepts to a network input
    /// beyond [`MAX_NORMALISED_INPUT`] in magnitude, where the Q-values may overflow.
    NormalisationOutOfRange {
        /// `"norm_offset"` or `"norm_scale"`: the scale when even the best offset could not
        /// keep the input in range, the offset otherwise.
        field: &'static str,
        /// Input index.
        input: usize,
        /// The field's value.
        value: f32,
        /// Largest `|(s - offset) * scale|` over the accepted range (may be infinite).
        reach: f64,
    },
    /// A quantization scale of the header is not what the file's weight format requires:
    /// exactly 1 ([`crate::header::QuantScales::UNIT`]) in an `f32` file, positive and at
    /// most [`MAX_INTEGER_SCALE`] in an integer one.
    InvalidQuantScale {
        /// `"input"`, `"hidden1"`, `"hidden2"` or `"output"`.
        field: &'static str,
        /// The value found.
        value: f32,
        /// The file's weight format (`Quantization::name`).
        format: &'static str,
    },
    /// A calibration state normalises to a non-finite network input (a state far outside the
    /// accepted range, or a normalisation only the trusted reader lets through).
    NonFiniteCalibration {
        /// Input index.
        input: usize,
    },
    /// The quantizer found no integer multiplier and shift for a requantization factor: the
    /// calibration activations are zero, infinite or beyond every integer range.
    Unquantizable {
        /// `"input"` (a network input's record) or `"layer"` (a layer's shift).
        part: &'static str,
        /// Input or layer index.
        index: usize,
        /// The factor that has no representation.
        factor: f64,
    },
    /// The header's scene is not a valid scene.
    Scene(SceneError),
    /// The header's reward constants are invalid.
    Reward(RewardError),
    /// The header's dynamics are invalid.
    Dynamics(DynamicsError),
    /// A training record (`gamma`, `epsilon`) is out of range.
    InvalidTraining {
        /// Which field.
        field: &'static str,
    },
    /// An `f32` weight or bias is not finite or beyond [`MAX_F32_WEIGHT`] in magnitude.
    WeightOutOfRange {
        /// Layer index (0 = first).
        layer: usize,
        /// `"weights"` or `"bias"`.
        part: &'static str,
        /// Flat index of the first bad value.
        index: usize,
    },
    /// A float layer is invalid.
    Float(ShapeError),
    /// An integer layer is invalid.
    Fixed(FixedError),
    /// The file's weight format is valid, but this build leaves its inference path out (its
    /// `format-*` Cargo feature is off).
    FormatNotBuilt {
        /// The format's name (`Quantization::name`).
        format: &'static str,
    },
    /// The output buffer is too small or the body could not be encoded.
    Encode {
        /// Bytes the encoding needs, when known.
        needed: usize,
    },
}

impl core::fmt::Display for ModelError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Truncated { needed, found } => {
                write!(f, "model file truncated: needs {needed} bytes, has {found}")
            }
            Self::BadMagic => write!(f, "not a wdrq model file (bad magic number)"),
            Self::ObsoleteIntegerLayout { found } => write!(
                f,
                "integer model in format version {found}, whose requantization layout this build \
                 no longer reads (it reads {FORMAT_VERSION}); re-export it from its f32 model \
                 with `wdrq export`"
            ),
            Self::UnsupportedVersion { found } => write!(
                f,
                "model format version {found} is not supported (this build reads {FORMAT_VERSION})"
            ),
            Self::TrailingBytes { extra } => write!(f, "{extra} unexpected bytes after the checksum"),
            Self::TrailingPayload { extra } => write!(
                f,
                "payload has {extra} unexpected bytes after the model body (checksum matches)"
            ),
            Self::ChecksumMismatch { stored, computed } => write!(
                f,
                "checksum mismatch: stored {stored:#010x}, computed {computed:#010x} (file is damaged)"
            ),
            Self::Malformed => write!(f, "payload is not a valid model body"),
            Self::ShapeMismatch {
                field,
                expected,
                found,
            } => write!(f, "{field}: expected {expected}, found {found}"),
            Self::WrongQuantization { expected, found } => {
                write!(f, "model holds {found} weights, {expected} requested")
            }
            Self::InvalidNormalisation { input } => {
                write!(f, "input normalisation of input {input} is not finite or has zero scale")
            }
            // Without `std` (the firmware) the details are left out: they format floats,
            // which would link soft-float formatting into integer-only images.
            #[cfg(feature = "std")]
            Self::NormalisationOutOfRange {
                field,
                input,
                value,
                reach,
            } => write!(
                f,
                "{field}[{input}] = {value:e}: |(s - offset) * scale| over the accepted state \
                 range reaches {reach:.3e}, which must not exceed {MAX_NORMALISED_INPUT:e}"
            ),
            #[cfg(not(feature = "std"))]
            Self::NormalisationOutOfRange { field, input, .. } => write!(
                f,
                "{field}[{input}]: |(s - offset) * scale| over the accepted state range must not \
                 exceed 1e6"
            ),
            #[cfg(feature = "std")]
            Self::InvalidQuantScale {
                field,
                value,
                format,
            } => write!(
                f,
                "quantization scale {field} = {value:e} in a {format} file; {}",
                scale_rule(format)
            ),
            #[cfg(not(feature = "std"))]
            Self::InvalidQuantScale { field, format, .. } => write!(
                f,
                "quantization scale {field} in a {format} file; {}",
                scale_rule(format)
            ),
            Self::NonFiniteCalibration { input } => write!(
                f,
                "cannot quantize: a calibration state normalises input {input} to a non-finite \
                 value"
            ),
            #[cfg(feature = "std")]
            Self::Unquantizable {
                part,
                index,
                factor,
            } => write!(
                f,
                "cannot quantize: {part} {index}'s requantization factor {factor:e} has no \
                 integer multiplier and shift (its calibration activations are zero, infinite \
                 or beyond the integer range)"
            ),
            #[cfg(not(feature = "std"))]
            Self::Unquantizable { part, index, .. } => write!(
                f,
                "cannot quantize: {part} {index}'s requantization factor has no integer \
                 multiplier and shift"
            ),
            #[cfg(feature = "std")]
            Self::Scene(e) => write!(f, "header scene: {e}"),
            #[cfg(feature = "std")]
            Self::Reward(e) => write!(f, "header reward: {e}"),
            #[cfg(feature = "std")]
            Self::Dynamics(e) => write!(f, "header dynamics: {e}"),
            #[cfg(not(feature = "std"))]
            Self::Scene(_) => f.write_str("header scene is invalid"),
            #[cfg(not(feature = "std"))]
            Self::Reward(_) => f.write_str("header reward is invalid"),
            #[cfg(not(feature = "std"))]
            Self::Dynamics(_) => f.write_str("header dynamics are invalid"),
            Self::InvalidTraining { field } => {
                write!(f, "header training record: {field} is out of range")
            }
            Self::WeightOutOfRange { layer, part, index } => write!(
                f,
                "layer {layer} {part} value {index} is not finite or exceeds 1e6 in magnitude"
            ),
            Self::Float(e) => write!(f, "float layers: {e}"),
            Self::Fixed(e) => write!(f, "integer layers: {e}"),
            Self::FormatNotBuilt { format } => write!(
                f,
                "weight format {format} is not built into this library (its Cargo feature is off)"
            ),
            Self::Encode { needed } => write!(f, "cannot encode model ({needed} bytes needed)"),
        }
    }
}

/// What the scales of a file of weight format `format` must be.
fn scale_rule(format: &str) -> &'static str {
    if format == "f32" {
        "an f32 file carries the unit scales (exactly 1)"
    } else {
        "an integer file's scales must be positive and at most 1e29"
    }
}

impl core::error::Error for ModelError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Float(e) => Some(e),
            Self::Fixed(e) => Some(e),
            Self::Scene(e) => Some(e),
            Self::Reward(e) => Some(e),
            Self::Dynamics(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ShapeError> for ModelError {
    fn from(e: ShapeError) -> Self {
        Self::Float(e)
    }
}

impl From<FixedError> for ModelError {
    fn from(e: FixedError) -> Self {
        Self::Fixed(e)
    }
}
