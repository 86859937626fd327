//! The one error type of the report crate.

/// A file that could not be read or written, or a figure that could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file or directory could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
    /// A figure could not be drawn into its file.
    #[error("drawing {path}: {message}")]
    Draw { path: String, message: String },
    /// A file that was read is not what it should be (an evaluation that is not one).
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// A command-line item that does not have the form it needs.
    #[error("{0}")]
    Argument(String),
    /// The font file is missing or is not a usable TrueType font.
    #[error("font {path}: {message}")]
    Font { path: String, message: String },
}

impl ReportError {
    pub(crate) fn read(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Read {
            path: path.display().to_string(),
            source,
        }
    }

    pub(crate) fn draw(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        Self::Draw {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}
