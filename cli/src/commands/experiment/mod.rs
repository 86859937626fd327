//! `capture experiment`: the learning-curve suite (not run in CI; it takes hours of CPU).
//!
//! - `learn`: single-process off-policy training of OAC or SAC (OAC with β_UB = δ = 0) on the
//!   reacher or the capture task's approach stage, one or more seeds, metrics as JSON lines;
//! - `report`: final evaluation returns per task and algorithm (mean ± std over seeds) and a
//!   PNG of evaluation return against environment steps, OAC beside SAC.

mod learn;
mod replay;
mod report;

use clap::{Subcommand, ValueEnum};

#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// Train OAC or SAC on a task for several seeds; writes DIR/<task>/<algo>/seed<k>/.
    Learn(Box<learn::LearnArgs>),
    /// Summarise DIR: final evaluation return per task and algorithm, and one PNG per task.
    Report(report::ReportArgs),
}

/// The experiment tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Task {
    /// The two-link planar reacher (50-step episodes).
    Reacher,
    /// The capture task's approach stage (terminates with success at the switch to enclose).
    Approach,
}

impl Task {
    /// The directory name.
    pub fn name(self) -> &'static str {
        match self {
            Task::Reacher => "reacher",
            Task::Approach => "approach",
        }
    }
}

/// The algorithms compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Algo {
    /// Optimistic Actor-Critic with the preset's β_UB and δ.
    Oac,
    /// Soft Actor-Critic: the same learner with β_UB = δ = 0 (no exploration shift).
    Sac,
}

impl Algo {
    /// The directory name.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Oac => "oac",
            Algo::Sac => "sac",
        }
    }
}

pub fn run(command: ExperimentCommand) -> anyhow::Result<()> {
    match command {
        ExperimentCommand::Learn(args) => learn::run(*args),
        ExperimentCommand::Report(args) => report::run(args),
    }
}
