//! Figures, tables and pages from the project's runs, apart from the binary that makes them.
//!
//! - [`plot`]: figures of line plots in panels, drawn for PNG and SVG by the same code, and
//!   the font their text uses;
//! - [`figures`]: the paper's figures of one capture (Figs. 9–13, 15–18) from a recorded
//!   [`capture_sim::task::trajectory::Trajectory`];
//! - [`curves`]: Fig. 8, return against environment steps over seeds, from training runs;
//! - [`learning`] and [`learning_plot`]: the evaluation-return curves of
//!   `capture experiment learn` runs and their plot;
//! - [`table`]: the evaluation tables of `capture evaluate` (text and Markdown);
//! - [`page`]: the results page of `capture report`, [`paper_figures`]: the paper's figures it
//!   shows, and [`run_dir`]: the checkpoint and evaluations it finds in a run directory;
//! - [`pictures`]: the filmstrip and GIF of one capture (Fig. 14) from rendered frames.
//!
//! Nothing here runs a simulation or a policy: `capture report` records the episodes and
//! hands them over.

pub mod curves;
pub mod error;
pub mod figures;
pub mod learning;
pub mod learning_plot;
pub mod page;
pub mod paper_figures;
pub mod pictures;
pub mod plot;
pub mod run_dir;
pub mod table;

pub use error::ReportError;

/// The crate's result.
pub type Result<T, E = ReportError> = std::result::Result<T, E>;
