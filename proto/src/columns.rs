//! Packing of `f32` columns as little-endian bytes, the wire layout of
//! [`crate::replay::v1::TransitionBatch`].

use std::fmt;

/// Size of one packed value in bytes.
pub const F32_BYTES: usize = 4;

/// A byte column whose length is not a whole number of `f32` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RaggedColumn {
    /// Length of the byte column.
    pub byte_len: usize,
}

impl fmt::Display for RaggedColumn {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            formatter,
            "{} bytes is not a multiple of {F32_BYTES}",
            self.byte_len
        )
    }
}

impl std::error::Error for RaggedColumn {}

/// Packs `values` as little-endian `f32` bytes.
pub fn pack_f32(values: &[f32]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(values.len() * F32_BYTES);
    pack_f32_into(values, &mut bytes);
    bytes
}

/// Appends `values` as little-endian `f32` bytes to `bytes`.
pub fn pack_f32_into(values: &[f32], bytes: &mut Vec<u8>) {
    bytes.reserve(values.len() * F32_BYTES);
    for value in values {
        bytes.extend_from_slice(&value.to_le_bytes());
    }
}

/// Unpacks little-endian `f32` bytes.
pub fn unpack_f32(bytes: &[u8]) -> Result<Vec<f32>, RaggedColumn> {
    let mut values = Vec::with_capacity(bytes.len() / F32_BYTES);
    unpack_f32_into(bytes, &mut values)?;
    Ok(values)
}

/// Appends the little-endian `f32` values of `bytes` to `values`.
pub fn unpack_f32_into(bytes: &[u8], values: &mut Vec<f32>) -> Result<(), RaggedColumn> {
    if !bytes.len().is_multiple_of(F32_BYTES) {
        return Err(RaggedColumn {
            byte_len: bytes.len(),
        });
    }
    values.reserve(bytes.len() / F32_BYTES);
    values.extend(
        bytes
            .chunks_exact(F32_BYTES)
            .map(|chunk| f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]])),
    );
    Ok(())
}

/// Packs booleans as `f32` 1.0 / 0.0 columns (terminated, truncated).
pub fn pack_flags(flags: &[bool]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(flags.len() * F32_BYTES);
    for &flag in flags {
        bytes.extend_from_slice(&if flag { 1.0f32 } else { 0.0f32 }.to_le_bytes());
    }
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ragged_column_is_refused() {
        assert_eq!(unpack_f32(&[0, 0, 0]), Err(RaggedColumn { byte_len: 3 }));
    }

    #[test]
    fn flags_pack_as_ones_and_zeros() {
        assert_eq!(unpack_f32(&pack_flags(&[true, false])), Ok(vec![1.0, 0.0]));
    }

    proptest! {
        #[test]
        fn pack_then_unpack_preserves_bits(values in proptest::collection::vec(any::<u32>(), 0..256)) {
            let floats: Vec<f32> = values.iter().map(|&bits| f32::from_bits(bits)).collect();
            let round_trip = unpack_f32(&pack_f32(&floats)).map_err(|error| TestCaseError::fail(error.to_string()))?;
            let bits: Vec<u32> = round_trip.iter().map(|value| value.to_bits()).collect();
            prop_assert_eq!(bits, values);
        }

        #[test]
        fn unpack_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = unpack_f32(&bytes);
        }
    }
}
