//! Subcommands of `capture`, one module each.

mod bench;
mod env;
mod evaluate;
mod evaluator;
mod experiment;
mod health;
mod imitate;
mod model;
pub(crate) mod planner;
mod policy;
mod render;
mod report;
pub(crate) mod roles;
mod status;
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
    Train(Box<train::TrainArgs>),
    /// Behaviour cloning of the scripted controller in DAgger rounds: the policy alone, no RL
    /// term; writes a checkpoint that `capture evaluate` scores.
    Imitate(imitate::ImitateArgs),
    /// Run the replay server (a separate process of the distributed setup).
    Replay(roles::ReplayArgs),
    /// Run the learner and its parameters service.
    Learner(roles::LearnerArgs),
    /// Run an actor: K environments streaming transitions to the replay server.
    Actor(roles::ActorArgs),
    /// Score a policy (checkpoint file, learner weights, or the scripted baseline) on held-out scenarios.
    Evaluate(evaluate::EvaluateArgs),
    /// Ask a server's gRPC health service (container healthchecks); exits 0 when SERVING.
    Health(health::HealthArgs),
    /// Print the replay server's counters and the learner's weights version as JSON.
    Status(status::StatusArgs),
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
    /// The paper's figures, the measured Table 3 and docs/RESULTS.md from a run directory.
    Report(report::ReportArgs),
    /// Pictures of one capture with MuJoCo's renderer (headless): PNG filmstrip and GIF.
    Render(render::RenderArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    if writes_to_stdout_only(&cli.command) {
        // Rust ignores SIGPIPE, so `println!` into a closed pipe (`capture env rollout --json |
        // head`) panics. Commands that only print and open no socket get the default action
        // back and end quietly, as `cat` does; the roles and the clients keep it ignored.
        // SAFETY: at this point the process has one thread and no signal handlers of its own.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    match cli.command {
        Command::Train(args) => train::run(*args),
        Command::Imitate(args) => imitate::run(args),
        Command::Replay(args) => roles::replay(args),
        Command::Learner(args) => roles::learner(args),
        Command::Actor(args) => roles::actor(args),
        Command::Evaluate(args) if args.watch => evaluator::watch(args),
        Command::Evaluate(args) => evaluate::evaluate(args),
        Command::Health(args) => health::run(args),
        Command::Status(args) => status::run(args),
        Command::Model(command) => model::run(command),
        Command::Env(command) => env::run(command),
        Command::Planner(command) => planner::run(command),
        Command::Bench(command) => bench::run(command),
        Command::Experiment(command) => experiment::run(command),
        Command::Report(args) => report::run(args),
        Command::Render(args) => render::run(args),
    }
}

/// The commands whose output is text for a pipe and that talk to no server.
fn writes_to_stdout_only(command: &Command) -> bool {
    matches!(
        command,
        Command::Env(_)
            | Command::Report(_)
            | Command::Experiment(experiment::ExperimentCommand::Report(_))
    )
}

/// The command line of this process, to be written next to what it produced.
pub(crate) fn invocation() -> String {
    let words: Vec<String> = std::env::args()
        .enumerate()
        .map(|(k, word)| if k == 0 { "capture".into() } else { word })
        .map(|word| {
            if word.is_empty() || word.contains(|c: char| c.is_whitespace() || c == '\'') {
                format!("'{}'", word.replace('\'', "'\\''"))
            } else {
                word
            }
        })
        .collect();
    words.join(" ")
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
