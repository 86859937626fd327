//! Subcommands of `capture`, one module each.

mod bench;
mod env;
mod experiment;
mod model;
mod train;

use clap::{Parser, Subcommand};

/// Train a space robot to capture non-cooperative targets with OAC (Peng & Wang, 2024).
#[derive(Debug, Parser)]
#[command(name = "capture", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train on the embedded single-machine default (replay, learner, actors, evaluator).
    Train(train::TrainArgs),
    /// Inspect and export the MuJoCo model of the robot and its targets.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// The capture task: scenarios and rollouts.
    #[command(subcommand)]
    Env(env::EnvCommand),
    /// Benchmarks; every one prints a report, or one JSON object with `--json`.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Learning-curve experiments (OAC vs SAC on the reacher and the approach stage).
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => train::run(args),
        Command::Model(command) => model::run(command),
        Command::Env(command) => env::run(command),
        Command::Bench(command) => bench::run(command),
        Command::Experiment(command) => experiment::run(command),
    }
}
