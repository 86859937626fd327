//! gRPC protocol of capture.
//!
//! Layout:
//! - `proto/capture/replay/v1/replay.proto` → [`replay::v1`]: the replay
//!   service (insert, sample, info, checkpoint) and the columnar
//!   [`replay::v1::TransitionBatch`].
//! - `proto/capture/learner/v1/parameters.proto` → [`learner::v1`]: the
//!   parameter service that moves safetensors weights in chunks.
//! - [`columns`]: packing of `f32` columns to and from little-endian bytes.
//! - [`FILE_DESCRIPTOR_SET`]: the encoded descriptors for server reflection.

pub mod columns;

/// Replay service.
pub mod replay {
    /// Version 1 of `capture.replay`.
    pub mod v1 {
        #![allow(missing_debug_implementations, clippy::unwrap_used)]
        tonic::include_proto!("capture.replay.v1");
    }
}

/// Learner parameter service.
pub mod learner {
    /// Version 1 of `capture.learner`.
    pub mod v1 {
        #![allow(missing_debug_implementations, clippy::unwrap_used)]
        tonic::include_proto!("capture.learner.v1");
    }
}

/// Encoded `FileDescriptorSet` of every capture proto, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("capture_descriptor");

/// Layout version of [`replay::v1::TransitionBatch`] this crate speaks.
pub const TRANSITION_SPEC_VERSION: u32 = 1;

/// Largest `data` of one [`learner::v1::WeightsChunk`]: 1 MiB, so a chunk
/// message stays under gRPC's default 4 MiB decode limit.
pub const MAX_WEIGHTS_CHUNK_BYTES: usize = 1 << 20;
