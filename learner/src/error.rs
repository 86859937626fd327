//! The one error type of the learner.

/// What stops the learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("replay: {0}")]
    Replay(#[from] capture_replay::error::ReplayError),
    #[error("agent: {0}")]
    Agent(#[from] capture_agent::error::AgentError),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error("invalid learner config: {0}")]
    Config(String),
    #[error("the update thread stopped: {0}")]
    Thread(String),
}
