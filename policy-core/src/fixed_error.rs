//! Why integer parameters cannot form a valid network ([`crate::fixed::FixedMlp::new`]).

use crate::layout::MAX_BIAS_EXPONENT;

/// Why integer parameters cannot form a valid network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FixedError {
    /// A blob has the wrong byte length.
    Length {
        /// Layer index (0..3), or `usize::MAX` for the input records.
        layer: usize,
        /// Which blob.
        part: &'static str,
        /// Bytes the shape requires.
        expected: usize,
        /// Bytes found.
        found: usize,
    },
    /// A shift outside `1..=62`.
    Shift {
        /// Layer index, or `usize::MAX` for the input records.
        layer: usize,
        /// Input channel for the input records; 0 for a layer (its one shift).
        channel: usize,
        /// The shift found.
        shift: u8,
    },
    /// A multiplier that is not positive.
    Multiplier {
        /// Layer index, or `usize::MAX` for the input records.
        layer: usize,
        /// Channel within the layer.
        channel: usize,
    },
    /// An int8 layer's bias exponent above [`MAX_BIAS_EXPONENT`].
    BiasExponent {
        /// Layer index.
        layer: usize,
        /// The exponent found.
        exponent: u8,
    },
    /// The activation width is neither 8 nor 16 bits, or 8 bits with int16 weights.
    ActivationBits(u8),
    /// The worst-case accumulator of an int8 layer would not fit in `i32`.
    AccumulatorOverflow {
        /// Layer index.
        layer: usize,
        /// Channel within the layer.
        channel: usize,
    },
}

impl core::fmt::Display for FixedError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let name = |layer: &usize| -> &'static str {
            match layer {
                0 => "layer 0",
                1 => "layer 1",
                2 => "layer 2",
                _ => "input quantization",
            }
        };
        match self {
            Self::Length {
                layer,
                part,
                expected,
                found,
            } => write!(
                f,
                "{} {part}: expected {expected} bytes, found {found}",
                name(layer)
            ),
            Self::Shift {
                layer,
                channel,
                shift,
            } => write!(
                f,
                "{} channel {channel}: shift {shift} outside 1..=62",
                name(layer)
            ),
            Self::Multiplier { layer, channel } => {
                write!(
                    f,
                    "{} channel {channel}: multiplier must be positive",
                    name(layer)
                )
            }
            Self::BiasExponent { layer, exponent } => write!(
                f,
                "{}: bias exponent {exponent} above {MAX_BIAS_EXPONENT}",
                name(layer)
            ),
            Self::ActivationBits(bits) => {
                write!(
                    f,
                    "activation width {bits} bits is not supported for this scheme"
                )
            }
            Self::AccumulatorOverflow { layer, channel } => write!(
                f,
                "{} channel {channel}: worst-case accumulator exceeds i32",
                name(layer)
            ),
        }
    }
}

impl core::error::Error for FixedError {}
