//! Subcommands of `capture`, one module each.

mod bench;
mod env;
mod experiment;
mod model;
pub(crate) mod planner;
pub(crate) mod roles;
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
    /// Run the replay server (a separate process of the distributed setup).
    Replay(roles::ReplayArgs),
    /// Run the learner and its parameters service.
    Learner(roles::LearnerArgs),
    /// Run an actor: K environments streaming transitions to the replay server.
    Actor(roles::ActorArgs),
    /// Score a policy (checkpoint file, learner weights, or the scripted baseline) on held-out scenarios.
    Evaluate(roles::EvaluateArgs),
    /// Inspect and export the MuJoCo model of the robot and its targets.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// The capture task: scenarios and rollouts.
    #[command(subcommand)]
    Env(env::EnvCommand),
    /// Capture pose planning (§3.2): dataset, network training and accuracy.
    #[command(subcommand)]
    Planner(planner::PlannerCommand),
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
        Command::Replay(args) => roles::replay(args),
        Command::Learner(args) => roles::learner(args),
        Command::Actor(args) => roles::actor(args),
        Command::Evaluate(args) => roles::evaluate(args),
        Command::Model(command) => model::run(command),
        Command::Env(command) => env::run(command),
        Command::Planner(command) => planner::run(command),
        Command::Bench(command) => bench::run(command),
        Command::Experiment(command) => experiment::run(command),
    }
}

/// Sets the thread counts candle and gemm read once, at first use, from the environment.
pub(crate) fn set_compute_threads(threads: usize) -> anyhow::Result<()> {
    anyhow::ensure!(threads > 0, "--threads must be positive");
    let value = threads.to_string();
    // SAFETY: called from `main`'s thread before any other thread exists (the tracing
    // subscriber starts none) and before candle first reads these variables.
    unsafe {
        std::env::set_var("RAYON_NUM_THREADS", &value);
        std::env::set_var("CANDLE_NUM_THREADS", &value);
    }
    Ok(())
}
