//! The one error type of the actor and evaluator.

use capture_replay::error::ReplayError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("simulation: {0}")]
    Sim(#[from] capture_sim::SimError),
    #[error("capture planner: {0}")]
    Planner(#[from] capture_planner::PlannerError),
    #[error("agent: {0}")]
    Agent(#[from] capture_agent::error::AgentError),
    #[error("replay: {0}")]
    Replay(ReplayError),
    /// The replay server refused the insert token (UNAUTHENTICATED: none or an unknown one;
    /// PERMISSION_DENIED: a read-only one). The actor stops rather than retry.
    #[error(
        "the replay server refused this actor's token ({code:?}: {message}); give its write \
         token as replay_token, CAPTURE_REPLAY_WRITE_TOKEN(_FILE) or --replay-token(-file)"
    )]
    ReplayTokenRefused { code: tonic::Code, message: String },
    /// A CA file (of the replay or the parameters client) is missing, unreadable or refused.
    #[error("tls {}: {message}", path.display())]
    Tls { path: PathBuf, message: String },
    #[error("parameters service: {0}")]
    Parameters(String),
    /// The parameters service answered with an error status (an unknown token:
    /// UNAUTHENTICATED).
    #[error("parameters service: status {}: {}", .0.code(), .0.message())]
    ParametersStatus(#[from] tonic::Status),
    #[error("invalid actor config: {0}")]
    Config(String),
    #[error("the environment thread stopped: {0}")]
    Thread(String),
    /// A file of labelled rows (`Dagger::save_rows`) could not be written, read or used.
    #[error("labelled rows {}: {message}", path.display())]
    Rows { path: PathBuf, message: String },
    /// An evaluation file of the watching evaluator ([`crate::evaluator`]) could not be
    /// written.
    #[error("cannot write {}: {message}", path.display())]
    Evaluation { path: PathBuf, message: String },
}

impl From<ReplayError> for ActorError {
    /// TLS file errors become [`ActorError::Tls`]; everything else stays a replay error.
    fn from(error: ReplayError) -> Self {
        match error {
            ReplayError::Tls { path, message } => Self::Tls { path, message },
            other => Self::Replay(other),
        }
    }
}
