//! The crate's one error type.

/// Everything that can go wrong in `capture-agent`. No public function panics on bad input.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// An error from candle (tensor op, device, autograd).
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// A batch column or observation slice has the wrong number of elements.
    #[error("{column}: expected {expected} f32 values, got {got}")]
    Shape {
        /// Column name, e.g. `"obs"` or `"terminated"`.
        column: &'static str,
        /// Expected element count.
        expected: usize,
        /// Actual element count.
        got: usize,
    },
    /// An input column holds NaN or infinity.
    #[error("{column}: value at index {index} is not finite ({value})")]
    NonFinite {
        /// Column name.
        column: &'static str,
        /// Flat index of the first bad value.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// `terminated` must hold only 0.0 or 1.0.
    #[error("terminated: value at index {index} is {value}, expected 0.0 or 1.0")]
    NotAFlag {
        /// Flat index of the first bad value.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// `expert_weight` must lie in [0, 1].
    #[error("expert_weight: value at index {index} is {value}, expected a weight in [0, 1]")]
    NotAWeight {
        /// Index of the first bad value.
        index: usize,
        /// The bad value.
        value: f32,
    },
    /// An empty batch or observation set.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// A weight file or blob is missing a tensor, has a wrong shape or is not safetensors.
    #[error("weights: {0}")]
    Weights(String),
    /// Serialising weights failed.
    #[error("safetensors: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// Reading or writing a weight file failed.
    #[error("io on {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A configuration value is out of range.
    #[error("config: {0}")]
    Config(String),
    /// An unknown preset name.
    #[error("unknown preset {0:?} (expected \"paper\" or \"oac-reference\")")]
    UnknownPreset(String),
}

/// The crate's result type.
pub type Result<T, E = AgentError> = std::result::Result<T, E>;
