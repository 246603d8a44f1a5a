//! Byte layouts of the integer model blobs, stated once (smoltcp's `field` style).
//!
//! The quantiser writes these records, the model reader validates them, and the portable
//! inference, the Cortex-M kernels and the error-bound tests read them; all of them go
//! through this module.

/// Field ranges of one input-quantisation record (one per network input, in input order).
///
/// The first layer's input `i` is `clamp(R(s_i - offset; multiplier, shift), -max, max)` for a
/// Q16.16 state value `s_i` (see [`crate::fixed`]).
pub mod input_record {
    use core::ops::Range;

    /// Q16.16 offset subtracted from the state value, `i32` little-endian.
    pub const OFFSET: Range<usize> = 0..4;
    /// Requantisation multiplier (positive once validated), `i32` little-endian.
    pub const MULTIPLIER: Range<usize> = 4..8;
    /// Requantisation shift (`1..=62` once validated).
    pub const SHIFT: usize = 8;
    /// Bytes of a record.
    pub const LEN: usize = 9;
}

/// One input's quantisation record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputRecord {
    /// Q16.16 offset subtracted from the state value.
    pub offset: i32,
    /// Requantisation multiplier.
    pub multiplier: i32,
    /// Requantisation shift.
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
