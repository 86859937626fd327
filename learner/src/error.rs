//! The one error type of the learner.

use capture_replay::error::ReplayError;
use std::path::PathBuf;

/// What stops the learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("replay: {0}")]
    Replay(ReplayError),
    /// A TLS certificate, key or CA file (of the parameters server or the replay client) is
    /// missing, unreadable or refused.
    #[error("tls {}: {message}", path.display())]
    Tls { path: PathBuf, message: String },
    #[error("agent: {0}")]
    Agent(#[from] capture_agent::error::AgentError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error("invalid learner config: {0}")]
    Config(String),
    #[error("the update thread stopped: {0}")]
    Thread(String),
}

impl From<ReplayError> for LearnerError {
    /// TLS file errors become [`LearnerError::Tls`]; everything else stays a replay error.
    fn from(error: ReplayError) -> Self {
        match error {
            ReplayError::Tls { path, message } => Self::Tls { path, message },
            other => Self::Replay(other),
        }
    }
}
