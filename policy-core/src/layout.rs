//! Byte layouts of the integer model blobs, stated once (smoltcp's `field` style).
//!
//! The model writer and reader share the envelope; the quantizer writes the input records,
//! the model reader validates them, and the portable inference, the Cortex-M kernels and the
//! error-bound tests read them; all of them go through this module, which depends on no
//! other (so the error types can name its limits without an import cycle).

/// Fields of the `.wdrq` envelope around the postcard payload (see [`crate::model`]).
pub mod envelope {
    use core::ops::Range;

    /// First four bytes of every model file.
    pub const MAGIC: [u8; 4] = *b"WDRQ";
    /// The format version this crate writes.
    ///
    /// Version 2 changed only integer models (one requant shift per layer, `i16` int8
    /// biases); a version 1 file is still read when it holds an `f32` model, whose layout is
    /// unchanged.
    pub const FORMAT_VERSION: u16 = 2;
    /// The oldest version read, for `f32` models only.
    pub const OLDEST_FLOAT_VERSION: u16 = 1;

    /// The magic number.
    pub const MAGIC_FIELD: Range<usize> = 0..4;
    /// Format version, `u16` little-endian.
    pub const VERSION: Range<usize> = 4..6;
    /// Payload length `P`, `u32` little-endian.
    pub const LENGTH: Range<usize> = 6..10;
    /// Bytes before the payload.
    pub const HEAD: usize = 10;
    /// Bytes after the payload: its CRC-32 (ISO-HDLC), `u32` little-endian.
    pub const TAIL: usize = 4;

    /// The head of a file whose payload is `payload_len` bytes, at [`FORMAT_VERSION`].
    pub fn head(payload_len: u32) -> [u8; HEAD] {
        let mut h = [0u8; HEAD];
        h[MAGIC_FIELD].copy_from_slice(&MAGIC);
        h[VERSION].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        h[LENGTH].copy_from_slice(&payload_len.to_le_bytes());
        h
    }

    /// The version and payload length of a head.
    pub fn read_head(h: &[u8; HEAD]) -> (u16, u32) {
        (
            u16::from_le_bytes([h[VERSION.start], h[VERSION.start + 1]]),
            u32::from_le_bytes([
                h[LENGTH.start],
                h[LENGTH.start + 1],
                h[LENGTH.start + 2],
                h[LENGTH.start + 3],
            ]),
        )
    }

    /// Index of the middle byte of the payload of the enveloped file `file` (the byte the
    /// firmware's `corrupt-model` image and its golden test flip), or `None` when `file` is
    /// shorter than its head says or its payload is empty.
    pub fn payload_middle(file: &[u8]) -> Option<usize> {
        let head: &[u8; HEAD] = file.get(..HEAD)?.try_into().ok()?;
        let len = usize::try_from(read_head(head).1).ok()?;
        let whole = len.checked_add(HEAD + TAIL)?;
        (file.len() >= whole && len > 0).then_some(HEAD + len / 2)
    }
}

/// Largest exponent of an int8 layer's biases (`bias = mantissa << exponent`).
pub const MAX_BIAS_EXPONENT: u8 = 15;

/// Field ranges of one input-quantization record (one per network input, in input order).
///
/// The first layer's input `i` is `clamp(R(s_i - offset; multiplier, shift), -max, max)` for a
/// Q16.16 state value `s_i` (see [`crate::fixed`]).
pub mod input_record {
    use core::ops::Range;

    /// Q16.16 offset subtracted from the state value, `i32` little-endian.
    pub const OFFSET: Range<usize> = 0..4;
    /// Requantization multiplier (positive once validated), `i32` little-endian.
    pub const MULTIPLIER: Range<usize> = 4..8;
    /// Requantization shift (`1..=62` once validated).
    pub const SHIFT: usize = 8;
    /// Bytes of a record.
    pub const LEN: usize = 9;
}

/// One input's quantization record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputRecord {
    /// Q16.16 offset subtracted from the state value.
    pub offset: i32,
    /// Requantization multiplier.
    pub multiplier: i32,
    /// Requantization shift.
    pub shift: u8,
}

#[inline(always)]
fn le_i32(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

impl InputRecord {
    /// Record `i` of a records blob; panics when the blob is shorter than `(i + 1)` records,
    /// which a validated model never is.
    #[inline(always)]
    pub fn read(records: &[u8], i: usize) -> Self {
        let r = &records[i * input_record::LEN..(i + 1) * input_record::LEN];
        Self {
            offset: le_i32(r, input_record::OFFSET.start),
            multiplier: le_i32(r, input_record::MULTIPLIER.start),
            shift: r[input_record::SHIFT],
        }
    }

    /// The record's bytes.
    pub fn to_bytes(&self) -> [u8; input_record::LEN] {
        let mut b = [0u8; input_record::LEN];
        b[input_record::OFFSET].copy_from_slice(&self.offset.to_le_bytes());
        b[input_record::MULTIPLIER].copy_from_slice(&self.multiplier.to_le_bytes());
        b[input_record::SHIFT] = self.shift;
        b
    }

    /// How many whole records `records` holds.
    pub fn count(records: &[u8]) -> usize {
        records.len() / input_record::LEN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_head_round_trips() {
        let h = envelope::head(0x0102_0304);
        assert_eq!(&h[envelope::MAGIC_FIELD], b"WDRQ");
        assert_eq!(
            envelope::read_head(&h),
            (envelope::FORMAT_VERSION, 0x0102_0304)
        );
        assert_eq!(envelope::LENGTH.end, envelope::HEAD);
    }

    #[test]
    fn payload_middle_is_inside_the_payload_and_absent_for_a_cut_file() {
        let mut file = [0u8; envelope::HEAD + 6 + envelope::TAIL];
        file[..envelope::HEAD].copy_from_slice(&envelope::head(6));
        assert_eq!(envelope::payload_middle(&file), Some(envelope::HEAD + 3));
        assert_eq!(envelope::payload_middle(&file[..file.len() - 1]), None);
        assert_eq!(envelope::payload_middle(&file[..4]), None);
        file[..envelope::HEAD].copy_from_slice(&envelope::head(0));
        assert_eq!(envelope::payload_middle(&file), None);
        file[..envelope::HEAD].copy_from_slice(&envelope::head(u32::MAX));
        assert_eq!(envelope::payload_middle(&file), None);
    }

    #[test]
    fn records_round_trip_and_fields_tile_the_record() {
        let rec = InputRecord {
            offset: -123_456,
            multiplier: 0x1234_5678,
            shift: 40,
        };
        let b = rec.to_bytes();
        assert_eq!(InputRecord::read(&b, 0), rec);
        let mut two = [0u8; 2 * input_record::LEN];
        two[input_record::LEN..].copy_from_slice(&b);
        assert_eq!(InputRecord::read(&two, 1), rec);
        assert_eq!(InputRecord::count(&two), 2);
        assert_eq!(input_record::OFFSET.end, input_record::MULTIPLIER.start);
        assert_eq!(input_record::MULTIPLIER.end, input_record::SHIFT);
        assert_eq!(input_record::SHIFT + 1, input_record::LEN);
    }
}
