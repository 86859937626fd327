//! The one error type of the cluster.

use capture_actor::ActorError;
use capture_learner::LearnerError;
use capture_replay::error::ReplayError;

/// What stops a cluster from starting, or what one of its roles stopped with.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// A role's listen address could not be bound.
    #[error("cannot listen on {address}: {source}")]
    Listen {
        address: String,
        source: std::io::Error,
    },
    /// The replay server's own error, as it says it.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The learner's or its parameters server's own error, as it says it.
    #[error(transparent)]
    Learner(#[from] LearnerError),
    /// An actor's own error, as it says it.
    #[error(transparent)]
    Actor(#[from] ActorError),
    /// A metrics file (`metrics.jsonl`, `metrics.csv`) could not be read or written.
    #[error("metrics file {path}: {message}")]
    Metrics { path: String, message: String },
    /// A benchmark's cluster did not warm up, or a role stopped during it.
    #[error("bench: {0}")]
    Bench(String),
    /// A training run's directory, its files or its roles (`crate::training`).
    #[error("{0}")]
    Run(String),
    /// An environment of an experiment ([`crate::experiment`]), as the simulation says it.
    #[error(transparent)]
    Sim(#[from] capture_sim::SimError),
    /// An experiment's networks ([`crate::experiment`]), as the agent says it.
    #[error(transparent)]
    Agent(#[from] capture_agent::AgentError),
    /// A run directory's `config.json` that is not what a training run writes
    /// ([`crate::run_config`]).
    #[error("{path}: {message}")]
    RunConfig { path: String, message: String },
    /// A service `capture status` asked about could not be reached or did not answer
    /// ([`crate::status`]).
    #[error("{0}")]
    Status(String),
    /// A role's task panicked or was cancelled.
    #[error("the {role} task stopped abnormally: {message}")]
    Task { role: &'static str, message: String },
}
