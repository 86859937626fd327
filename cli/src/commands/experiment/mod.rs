//! `capture experiment`: the learning-curve suite (not run in CI; it takes hours of CPU).
//!
//! - `learn`: single-process off-policy training of OAC or SAC (OAC with β_UB = δ = 0) on the
//!   reacher or the capture task's approach stage, one or more seeds, metrics as JSON lines;
//! - `report`: final evaluation returns per task and algorithm (mean ± std over seeds) and a
//!   PNG of evaluation return against environment steps, OAC beside SAC.

mod learn;
mod report;

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// Train OAC or SAC on a task for several seeds; writes DIR/<task>/<algo>/seed<k>/.
    Learn(Box<learn::LearnArgs>),
    /// Summarise DIR: final evaluation return per task and algorithm, and one PNG per task.
    Report(report::ReportArgs),
}

pub fn run(command: ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::Learn(args) => learn::run(*args),
        ExperimentCommand::Report(args) => report::run(args),
    }
}
