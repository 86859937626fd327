//! A reusable in-memory server of `capture.learner.v1.Parameters`: the
//! learner publishes safetensors blobs, actors get or watch them. Also the
//! chunking ([`chunks`]) and reassembly ([`ChunkAssembler`]) both sides use.
//!
//! Who may publish is the server's choice ([`Publishing`]): the learner's own
//! server takes no weights over the wire (the learner publishes into its
//! [`ParameterStore`] in process), and a server that does take them needs the
//! write token, bounds their size before allocating anything
//! ([`ChunkAssembler::with_max_bytes`]) and stores only blobs that parse as
//! safetensors. Publishing in process is trusted and not checked.

use std::sync::Arc;

use bytes::Bytes;
use capture_proto::MAX_WEIGHTS_CHUNK_BYTES;
use capture_proto::learner::v1::parameters_server::{Parameters, ParametersServer};
use capture_proto::learner::v1::{
    GetWeightsRequest, PublishAck, WatchWeightsRequest, WeightsChunk,
};
use sha2::{Digest, Sha256};
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::auth::{Access, require};
use crate::error::ReplayError;

/// Largest message of `capture.learner.v1.Parameters`, either way: one chunk of
/// [`capture_proto::MAX_WEIGHTS_CHUNK_BYTES`] and 64 KiB for its other fields.
pub const PARAMETERS_MAX_MESSAGE_BYTES: usize = capture_proto::MAX_WEIGHTS_CHUNK_BYTES + (64 << 10);

/// Chunks buffered per outgoing stream.
const CHUNK_BUFFER: usize = 8;

pub use crate::config::DEFAULT_MAX_WEIGHTS_BYTES;

/// Whether a [`ParameterService`] takes weights over the wire (`PublishWeights`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publishing {
    /// `PublishWeights` is answered UNIMPLEMENTED with this message, whatever the
    /// token: the store's owner publishes in process.
    Refused(&'static str),
    /// `PublishWeights` needs the write token; a version of more than
    /// `max_weights_bytes` is refused before any allocation, and a blob that is
    /// not safetensors is refused and never stored. Only for a server whose
    /// interceptor checks tokens: without tokens every caller holds write access.
    WithWriteToken {
        /// Largest `total_bytes` accepted.
        max_weights_bytes: u64,
    },
}

/// Checks that `blob` is a safetensors buffer holding at least one tensor: its
/// header parses and its offsets cover the data exactly.
pub fn check_safetensors(blob: &[u8]) -> Result<(), ReplayError> {
    let tensors = safetensors::SafeTensors::deserialize(blob)
        .map_err(|error| ReplayError::Weights(format!("the blob is not safetensors: {error}")))?;
    if tensors.is_empty() {
        return Err(ReplayError::Weights(
            "the safetensors blob holds no tensor".into(),
        ));
    }
    Ok(())
}

/// One published version of the weights.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WeightsVersion {
    /// Increases with every publish.
    pub version: u64,
    /// Learner gradient step of the weights.
    pub training_step: u64,
    /// The safetensors blob.
    pub blob: Bytes,
    /// SHA-256 of `blob`.
    pub sha256: [u8; 32],
}

impl WeightsVersion {
    /// A version of `blob`, hashing it.
    pub fn new(version: u64, training_step: u64, blob: Bytes) -> Self {
        let sha256 = Sha256::digest(&blob).into();
        Self {
            version,
            training_step,
            blob,
            sha256,
        }
    }
}

/// Splits a version into chunks of at most [`MAX_WEIGHTS_CHUNK_BYTES`]
/// (an empty blob is one empty chunk). The data slices share `blob`.
pub fn chunks(weights: &WeightsVersion) -> Vec<WeightsChunk> {
    let total_chunks = weights.blob.len().div_ceil(MAX_WEIGHTS_CHUNK_BYTES).max(1);
    (0..total_chunks)
        .map(|index| {
            let start = index * MAX_WEIGHTS_CHUNK_BYTES;
            let end = (start + MAX_WEIGHTS_CHUNK_BYTES).min(weights.blob.len());
            WeightsChunk {
                version: weights.version,
                training_step: weights.training_step,
                chunk_index: index as u32,
                total_chunks: total_chunks as u32,
                total_bytes: weights.blob.len() as u64,
                sha256: Bytes::copy_from_slice(&weights.sha256),
                data: weights.blob.slice(start..end),
            }
        })
        .collect()
}

/// Reassembles chunks sent in order into a verified [`WeightsVersion`] of at
/// most `max_bytes` ([`DEFAULT_MAX_WEIGHTS_BYTES`] by default). The buffer grows
/// with the data that arrived, never with the size a first chunk claims.
#[derive(Debug)]
pub struct ChunkAssembler {
    first: Option<WeightsChunk>,
    next_index: u32,
    data: Vec<u8>,
    max_bytes: u64,
}

impl Default for ChunkAssembler {
    fn default() -> Self {
        Self::with_max_bytes(DEFAULT_MAX_WEIGHTS_BYTES)
    }
}

impl ChunkAssembler {
    /// An assembler that refuses versions of more than `max_bytes`
    /// ([`ReplayError::WeightsTooLarge`], at the first chunk).
    pub fn with_max_bytes(max_bytes: u64) -> Self {
        Self {
            first: None,
            next_index: 0,
            data: Vec::new(),
            max_bytes,
        }
    }

    /// Adds the next chunk; returns the version once its last chunk arrived
    /// and the checksum matched.
    pub fn push(&mut self, chunk: WeightsChunk) -> Result<Option<WeightsVersion>, ReplayError> {
        let fail = |reason: String| Err(ReplayError::Weights(reason));
        if chunk.data.len() > MAX_WEIGHTS_CHUNK_BYTES {
            return fail(format!("chunk of {} bytes exceeds 1 MiB", chunk.data.len()));
        }
        if chunk.chunk_index != self.next_index {
            return fail(format!(
                "chunk {} arrived, expected chunk {}",
                chunk.chunk_index, self.next_index
            ));
        }
        match &self.first {
            None => {
                if chunk.total_chunks == 0 || chunk.sha256.len() != 32 {
                    return fail("first chunk needs total_chunks and a 32-byte sha256".into());
                }
                if chunk.total_bytes > self.max_bytes {
                    return Err(ReplayError::WeightsTooLarge {
                        bytes: chunk.total_bytes,
                        max: self.max_bytes,
                    });
                }
                let expected_chunks = chunk
                    .total_bytes
                    .div_ceil(MAX_WEIGHTS_CHUNK_BYTES as u64)
                    .max(1);
                if expected_chunks != u64::from(chunk.total_chunks) {
                    return fail(format!(
                        "{} bytes need {expected_chunks} chunks, total_chunks is {}",
                        chunk.total_bytes, chunk.total_chunks
                    ));
                }
                self.data = Vec::new();
            }
            Some(first) => {
                let same = first.version == chunk.version
                    && first.total_chunks == chunk.total_chunks
                    && first.total_bytes == chunk.total_bytes
                    && first.sha256 == chunk.sha256;
                if !same {
                    return fail(format!(
                        "chunk {} belongs to another version",
                        chunk.chunk_index
                    ));
                }
            }
        }
        self.data.extend_from_slice(&chunk.data);
        self.next_index += 1;
        let last = self.next_index == chunk.total_chunks;
        let first = self.first.get_or_insert(WeightsChunk {
            data: Bytes::new(),
            ..chunk
        });
        if self.data.len() as u64 > first.total_bytes {
            return fail(format!("more than total_bytes {}", first.total_bytes));
        }
        if !last {
            return Ok(None);
        }
        if self.data.len() as u64 != first.total_bytes {
            return fail(format!(
                "{} bytes arrived, total_bytes is {}",
                self.data.len(),
                first.total_bytes
            ));
        }
        let weights = WeightsVersion::new(
            first.version,
            first.training_step,
            Bytes::from(std::mem::take(&mut self.data)),
        );
        if weights.sha256[..] != first.sha256[..] {
            return fail("sha256 does not match the data".into());
        }
        self.first = None;
        self.next_index = 0;
        Ok(Some(weights))
    }
}

/// The latest weights, shared by the service and the learner.
#[derive(Debug)]
pub struct ParameterStore {
    latest: watch::Sender<Option<Arc<WeightsVersion>>>,
    closing: watch::Sender<bool>,
}

impl Default for ParameterStore {
    fn default() -> Self {
        Self::new()
    }
}

impl ParameterStore {
    /// An empty store.
    pub fn new() -> Self {
        Self {
            latest: watch::Sender::new(None),
            closing: watch::Sender::new(false),
        }
    }

    /// Ends every open watch stream (server shutdown).
    pub fn close(&self) {
        self.closing.send_replace(true);
    }

    /// Resolves once [`Self::close`] was called.
    pub async fn closed(&self) {
        let mut closing = self.closing.subscribe();
        let _ = closing.wait_for(|closed| *closed).await;
    }

    /// Makes `weights` the latest; its version must exceed the current one.
    pub fn publish(&self, weights: WeightsVersion) -> Result<Arc<WeightsVersion>, ReplayError> {
        let weights = Arc::new(weights);
        let mut refused = None;
        self.latest.send_if_modified(|latest| {
            if let Some(current) = latest
                && current.version >= weights.version
            {
                refused = Some(current.version);
                return false;
            }
            *latest = Some(weights.clone());
            true
        });
        if let Some(current) = refused {
            return Err(ReplayError::Weights(format!(
                "version {} is not newer than {current}",
                weights.version
            )));
        }
        tracing::debug!(
            version = weights.version,
            training_step = weights.training_step,
            bytes = weights.blob.len(),
            "published weights"
        );
        Ok(weights)
    }

    /// The latest version, if any.
    pub fn latest(&self) -> Option<Arc<WeightsVersion>> {
        self.latest.borrow().clone()
    }

    /// Follows publishes.
    pub fn subscribe(&self) -> watch::Receiver<Option<Arc<WeightsVersion>>> {
        self.latest.subscribe()
    }
}

/// The gRPC face of a [`ParameterStore`].
#[derive(Debug, Clone)]
pub struct ParameterService {
    store: Arc<ParameterStore>,
    publishing: Publishing,
}

impl ParameterService {
    /// A service over `store` that takes published weights as `publishing` says.
    pub fn new(store: Arc<ParameterStore>, publishing: Publishing) -> Self {
        Self { store, publishing }
    }

    /// The service as a tonic server, decoding and encoding messages of at most one weights
    /// chunk plus its header ([`PARAMETERS_MAX_MESSAGE_BYTES`]).
    pub fn into_server(self) -> ParametersServer<Self> {
        ParametersServer::new(self)
            .max_decoding_message_size(PARAMETERS_MAX_MESSAGE_BYTES)
            .max_encoding_message_size(PARAMETERS_MAX_MESSAGE_BYTES)
    }
}

async fn send_version(
    sender: &mpsc::Sender<Result<WeightsChunk, Status>>,
    weights: &WeightsVersion,
) -> bool {
    for chunk in chunks(weights) {
        if sender.send(Ok(chunk)).await.is_err() {
            return false;
        }
    }
    true
}

fn is_newer(weights: &WeightsVersion, than: Option<u64>) -> bool {
    than.is_none_or(|than| weights.version > than)
}

#[tonic::async_trait]
impl Parameters for ParameterService {
    type GetWeightsStream = ReceiverStream<Result<WeightsChunk, Status>>;
    type WatchWeightsStream = ReceiverStream<Result<WeightsChunk, Status>>;

    async fn get_weights(
        &self,
        request: Request<GetWeightsRequest>,
    ) -> Result<Response<Self::GetWeightsStream>, Status> {
        require(&request, Access::Read)?;
        let newer_than = request.into_inner().newer_than_version;
        let Some(weights) = self.store.latest() else {
            return Err(ReplayError::NoWeights.into());
        };
        let (sender, receiver) = mpsc::channel(CHUNK_BUFFER);
        if is_newer(&weights, newer_than) {
            tokio::spawn(async move {
                send_version(&sender, &weights).await;
            });
        }
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    async fn watch_weights(
        &self,
        request: Request<WatchWeightsRequest>,
    ) -> Result<Response<Self::WatchWeightsStream>, Status> {
        require(&request, Access::Read)?;
        let mut newer_than = request.into_inner().newer_than_version;
        let mut published = self.store.subscribe();
        let store = self.store.clone();
        let (sender, receiver) = mpsc::channel(CHUNK_BUFFER);
        tokio::spawn(async move {
            loop {
                let current = published.borrow_and_update().clone();
                if let Some(weights) = current
                    && is_newer(&weights, newer_than)
                {
                    if !send_version(&sender, &weights).await {
                        return;
                    }
                    newer_than = Some(weights.version);
                }
                tokio::select! {
                    changed = published.changed() => if changed.is_err() { return },
                    _ = sender.closed() => return,
                    _ = store.closed() => {
                        let _ = sender.send(Err(Status::unavailable("parameter server shutting down"))).await;
                        return;
                    }
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    async fn publish_weights(
        &self,
        request: Request<Streaming<WeightsChunk>>,
    ) -> Result<Response<PublishAck>, Status> {
        let max_weights_bytes = match self.publishing {
            Publishing::Refused(reason) => {
                return Err(ReplayError::PublishingRefused(reason).into());
            }
            Publishing::WithWriteToken { max_weights_bytes } => max_weights_bytes,
        };
        require(&request, Access::Write)?;
        let mut inbound = request.into_inner();
        let mut assembler = ChunkAssembler::with_max_bytes(max_weights_bytes);
        while let Some(chunk) = inbound.message().await? {
            if let Some(weights) = assembler.push(chunk)? {
                // Parsing a large header is more than a moment's work: off the runtime.
                let blob = weights.blob.clone();
                tokio::task::spawn_blocking(move || check_safetensors(&blob))
                    .await
                    .map_err(|error| ReplayError::Task(error.to_string()))??;
                let weights = self.store.publish(weights)?;
                return Ok(Response::new(PublishAck {
                    version: weights.version,
                    total_bytes: weights.blob.len() as u64,
                }));
            }
        }
        Err(ReplayError::Weights("stream ended before the last chunk".into()).into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_reassemble() -> Result<(), ReplayError> {
        let blob: Vec<u8> = (0..(MAX_WEIGHTS_CHUNK_BYTES * 2 + 17))
            .map(|i| i as u8)
            .collect();
        let weights = WeightsVersion::new(3, 100, Bytes::from(blob));
        let pieces = chunks(&weights);
        assert_eq!(pieces.len(), 3);
        assert!(
            pieces
                .iter()
                .all(|chunk| chunk.data.len() <= MAX_WEIGHTS_CHUNK_BYTES)
        );
        let mut assembler = ChunkAssembler::default();
        let mut done = None;
        for chunk in pieces {
            done = assembler.push(chunk)?;
        }
        assert_eq!(done, Some(weights));
        Ok(())
    }

    #[test]
    fn corrupted_chunk_is_refused() {
        let weights = WeightsVersion::new(1, 0, Bytes::from_static(b"hello"));
        let mut chunk = chunks(&weights).remove(0);
        chunk.data = Bytes::from_static(b"hellp");
        assert!(ChunkAssembler::default().push(chunk).is_err());
    }

    #[test]
    fn older_versions_are_refused() -> Result<(), ReplayError> {
        let store = ParameterStore::new();
        store.publish(WeightsVersion::new(2, 0, Bytes::new()))?;
        assert!(
            store
                .publish(WeightsVersion::new(2, 0, Bytes::new()))
                .is_err()
        );
        Ok(())
    }
}
