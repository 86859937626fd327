//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong while generating data, training, evaluating or planning.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// The simulation refused (unknown target, bad pose, MuJoCo failure).
    #[error(transparent)]
    Sim(#[from] capture_sim::SimError),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// Reading or writing a file failed. The message carries the i/o error's, so the i/o
    /// error is not also a `source` (a chain printed whole would say it twice).
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A dataset file is malformed (line numbers count from 1).
    #[error("{path}: {why}")]
    Dataset { path: PathBuf, why: String },
    /// A weight file is missing a tensor, has a wrong shape or is not safetensors.
    #[error("planner weights: {0}")]
    Weights(String),
    /// A setting or an input cannot work.
    #[error("{0}")]
    Invalid(String),
}

impl PlannerError {
    pub(crate) fn io(path: &std::path::Path, error: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}
