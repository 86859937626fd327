//! The one error type of the simulation crate.

/// Everything that can go wrong while building, loading or stepping a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The MuJoCo library loaded at run time is not the one this build expects.
    #[error(
        "MuJoCo {found} is loaded but capture needs {expected}; run `scripts/fetch-mujoco.sh --force`"
    )]
    MujocoVersion { found: String, expected: String },
    /// MuJoCo refused to compile a model.
    #[error("MuJoCo could not compile the model: {0}")]
    Compile(String),
    /// A name the code relies on is absent from the compiled model.
    #[error("the model has no {kind} named `{name}`")]
    MissingName { kind: &'static str, name: String },
    /// An unknown target type was asked for.
    #[error("unknown target `{0}`; expected one of satellite, plate, rod, irregular")]
    UnknownTarget(String),
    /// A scenario name that is neither built in nor in the config file.
    #[error("unknown scenario `{name}`; known: {}", known.join(", "))]
    UnknownScenario { name: String, known: Vec<String> },
    /// A pose string or value could not be used.
    #[error("invalid pose: {0}")]
    InvalidPose(String),
    /// MuJoCo raised a warning during a step: the physics is not trustworthy any more.
    #[error(
        "MuJoCo warning `{kind}` at t = {time:.4} s (info {info}): the physics diverged or hit a limit"
    )]
    PhysicsWarning {
        kind: &'static str,
        info: i32,
        time: f64,
    },
    /// The state contains NaN or infinite values.
    #[error("non-finite {what} at t = {time:.4} s")]
    NonFinite { what: &'static str, time: f64 },
    /// A vector had the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Shape {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    /// `step` was called on a finished episode, or before the first `reset`.
    #[error("the episode is over (or never began); call reset first")]
    EpisodeOver,
    /// A configuration value cannot work.
    #[error("invalid config: {0}")]
    Config(String),
    /// Rendering pictures is not possible here (no OpenGL through EGL, or it failed).
    #[error("rendering unavailable: {0}")]
    Render(String),
    /// Reading or writing a file failed. The message carries the i/o error's, so the i/o
    /// error is not also a `source` (a chain printed whole would say it twice).
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
}
