//! [`ReplayError`], the one error type of the crate, and [`to_status`], the one
//! place that maps it to a gRPC status.

use std::path::PathBuf;
use std::time::Duration;

use tonic::{Code, Status};

/// Everything that can go wrong in the replay crate.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The batch speaks another layout version.
    #[error("spec_version is {got}, the server speaks {expected}")]
    SpecVersion {
        /// Version in the batch.
        got: u32,
        /// Version of the server.
        expected: u32,
    },
    /// `obs_dim`, `act_dim` or `extras_dim` differs from the server's (or a
    /// pushed row's slice from its batch's).
    #[error("{field} is {got}, the server is configured with {expected}")]
    Dimension {
        /// `obs_dim`, `act_dim` or `extras_dim`.
        field: &'static str,
        /// Value in the batch.
        got: u32,
        /// Value of the server.
        expected: u32,
    },
    /// The batch has `count` 0.
    #[error("count is 0: a batch holds at least one transition")]
    EmptyBatch,
    /// The batch has more transitions than the server accepts at once.
    #[error("count is {count}, larger than the maximum batch of {max}")]
    BatchTooLarge {
        /// `count` of the batch.
        count: u32,
        /// The server's `max_batch`.
        max: u32,
    },
    /// A column's byte length is not `count * width * 4`.
    #[error(
        "column {column} has {got} bytes, expected {expected} (count {count} x {width} f32 x 4 bytes)"
    )]
    ColumnLength {
        /// Name of the column.
        column: &'static str,
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        expected: u64,
        /// `count` of the batch.
        count: u32,
        /// Values per row of that column.
        width: u32,
    },
    /// A column holds NaN or an infinity.
    #[error("column {column} holds the non-finite value {value} at row {row}, element {element}")]
    NonFinite {
        /// Name of the column.
        column: &'static str,
        /// Row (transition) index in the batch.
        row: usize,
        /// Element index inside the row.
        element: usize,
        /// The value.
        value: f32,
    },
    /// `terminated` or `truncated` holds something else than 0 or 1.
    #[error("column {column} holds {value} at row {row}; flags must be 0 or 1")]
    FlagNotBinary {
        /// Name of the column.
        column: &'static str,
        /// Row index in the batch.
        row: usize,
        /// The value.
        value: f32,
    },
    /// An insert request without a batch.
    #[error("insert request {sequence} carries no batch")]
    MissingBatch {
        /// `sequence` of the request.
        sequence: u64,
    },
    /// A sample `batch_size` outside `1..=max_batch`.
    #[error("batch_size is {requested}; it must be between 1 and {max}")]
    SampleSize {
        /// Requested size.
        requested: u32,
        /// The server's `max_batch`.
        max: u32,
    },
    /// A sample from an empty buffer with the rate limiter disabled.
    #[error("the buffer is empty and the rate limiter is disabled")]
    EmptyBuffer,
    /// The rate limiter held a request back longer than its timeout.
    #[error("waited {waited:?} for the rate limiter")]
    RateLimiterTimeout {
        /// How long the request waited.
        waited: Duration,
    },
    /// The server is shutting down.
    #[error("the replay server is shutting down")]
    ShuttingDown,
    /// No token or an unknown token.
    #[error("{0}")]
    Unauthenticated(&'static str),
    /// A read-only token on a write method.
    #[error("{0}")]
    PermissionDenied(&'static str),
    /// A checkpoint was asked for with no checkpoint directory.
    #[error("no checkpoint directory is configured")]
    NoCheckpointDir,
    /// Reading or writing a checkpoint failed.
    #[error("checkpoint i/o on {path}: {source}")]
    CheckpointIo {
        /// File or directory involved.
        path: PathBuf,
        /// The i/o error.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint file is corrupt or does not fit the configuration.
    #[error("checkpoint {path} is unusable: {reason}")]
    CheckpointFormat {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A bad setting.
    #[error("invalid config: {0}")]
    Config(String),
    /// A published weights version is malformed.
    #[error("invalid weights: {0}")]
    Weights(String),
    /// A weights version larger than the server accepts, refused before anything is allocated.
    #[error("weights of {bytes} bytes exceed this server's limit of {max} bytes")]
    WeightsTooLarge {
        /// `total_bytes` the publisher claimed.
        bytes: u64,
        /// The server's `max_weights_bytes`.
        max: u64,
    },
    /// An insert arrived while the decoded batches already waiting filled the server's
    /// `limits.max_pending_insert_bytes`; nothing of it was stored or acknowledged.
    #[error(
        "insert backlog full: {pending} bytes of batches are waiting, this one of {bytes} \
         bytes would exceed limits.max_pending_insert_bytes = {max}; retry later"
    )]
    InsertBacklog {
        /// Bytes of the refused batch.
        bytes: u64,
        /// Bytes waiting when it was refused.
        pending: u64,
        /// The budget.
        max: u64,
    },
    /// `PublishWeights` on a server that does not accept weights over the wire.
    #[error("{0}")]
    PublishingRefused(&'static str),
    /// No weights were published yet.
    #[error("no weights published yet")]
    NoWeights,
    /// Other i/o, such as binding a listener.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: &'static str,
        /// The i/o error.
        #[source]
        source: std::io::Error,
    },
    /// A blocking task died.
    #[error("background task failed: {0}")]
    Task(String),
    /// A TLS certificate, key or CA file is missing, unreadable or refused.
    #[error("tls {path}: {message}")]
    Tls {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The transport failed (client side, or binding the server).
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The server answered with an error status (client side).
    #[error("status {}: {}", .0.code(), .0.message())]
    Status(#[from] Status),
}

impl ReplayError {
    /// True for errors about a malformed insert batch.
    pub fn is_bad_batch(&self) -> bool {
        matches!(
            self,
            Self::SpecVersion { .. }
                | Self::Dimension { .. }
                | Self::EmptyBatch
                | Self::BatchTooLarge { .. }
                | Self::ColumnLength { .. }
                | Self::NonFinite { .. }
                | Self::FlagNotBinary { .. }
                | Self::MissingBatch { .. }
        )
    }
}

/// Maps an error to the gRPC status a client sees.
pub fn to_status(error: &ReplayError) -> Status {
    let code = match error {
        ReplayError::SpecVersion { .. }
        | ReplayError::Dimension { .. }
        | ReplayError::EmptyBatch
        | ReplayError::ColumnLength { .. }
        | ReplayError::NonFinite { .. }
        | ReplayError::FlagNotBinary { .. }
        | ReplayError::MissingBatch { .. }
        | ReplayError::SampleSize { .. }
        | ReplayError::Weights(_)
        | ReplayError::Config(_) => Code::InvalidArgument,
        ReplayError::BatchTooLarge { .. }
        | ReplayError::WeightsTooLarge { .. }
        | ReplayError::InsertBacklog { .. } => Code::ResourceExhausted,
        ReplayError::PublishingRefused(_) => Code::Unimplemented,
        ReplayError::EmptyBuffer | ReplayError::NoCheckpointDir => Code::FailedPrecondition,
        ReplayError::RateLimiterTimeout { .. } => Code::DeadlineExceeded,
        ReplayError::ShuttingDown | ReplayError::Transport(_) => Code::Unavailable,
        ReplayError::Unauthenticated(_) => Code::Unauthenticated,
        ReplayError::PermissionDenied(_) => Code::PermissionDenied,
        ReplayError::NoWeights => Code::NotFound,
        ReplayError::CheckpointFormat { .. } => Code::DataLoss,
        ReplayError::CheckpointIo { .. }
        | ReplayError::Io { .. }
        | ReplayError::Task(_)
        | ReplayError::Tls { .. } => Code::Internal,
        ReplayError::Status(status) => return status.clone(),
    };
    Status::new(code, error.to_string())
}

impl From<ReplayError> for Status {
    fn from(error: ReplayError) -> Self {
        to_status(&error)
    }
}
