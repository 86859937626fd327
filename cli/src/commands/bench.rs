//! `capture bench …`: measured speed, printed as a report or one JSON object (`--json`).

use clap::{Args, Subcommand};

// The agent's benchmarks live beside this file, in `bench_learner.rs`.
#[path = "bench_cluster.rs"]
mod bench_cluster;
#[path = "bench_env.rs"]
mod bench_env;
#[path = "bench_learner.rs"]
mod bench_learner;
#[path = "bench_replay.rs"]
mod bench_replay;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Raw MuJoCo steps per second for the scene with each target, on one core.
    Physics(PhysicsArgs),
    /// Environment steps/s: one instance and vectorised N = 1, 2, 4, 8, beside raw physics.
    Env(bench_env::EnvArgs),
    /// Replay server insert transitions/s (1, 2, 4, 8 writers) and sample batches/s over loopback.
    Replay(bench_replay::ReplayArgs),
    /// Full OAC learner updates per second (batch 256, obs 66, act 14, 256x256), beside the
    /// PyTorch reference when torch is importable.
    Learner(bench_learner::LearnerArgs),
    /// Behaviour cloning Adam steps per second (batch 256, obs 66, act 14, 256x256): candle's
    /// autograd beside the fused kernels, in alternating rounds.
    Cloning(bench_learner::CloningArgs),
    /// Optimistic exploration actions per second for batches of 1, 8 and 32 observations.
    Act(bench_learner::ActArgs),
    /// Replay, parameters server, learner and N actors in one process over loopback gRPC:
    /// env steps/s against N, inserts/s, updates/s, learner wait share, weight-fetch latency.
    Cluster(bench_cluster::ClusterArgs),
}

#[derive(Debug, Args)]
pub struct PhysicsArgs {
    /// Physics steps per target per round.
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    /// Rounds per target; the report gives min, median and max.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Physics(args) => physics(args),
        BenchCommand::Env(args) => bench_env::env(args),
        BenchCommand::Replay(args) => bench_replay::replay(args),
        BenchCommand::Learner(args) => bench_learner::learner(args),
        BenchCommand::Act(args) => bench_learner::act(args),
        BenchCommand::Cloning(args) => bench_learner::cloning(args),
        BenchCommand::Cluster(args) => bench_cluster::cluster(args),
    }
}

fn physics(args: PhysicsArgs) -> anyhow::Result<()> {
    let report = capture_sim::bench::physics(args.steps, args.rounds)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "raw physics steps/s, one core ({} steps x {} rounds, timestep {} s)",
        args.steps, args.rounds, report.timestep_s
    );
    println!(
        "{:<10} {:>12} {:>12} {:>12}",
        "target", "min", "median", "max"
    );
    for row in &report.targets {
        println!(
            "{:<10} {:>12.0} {:>12.0} {:>12.0}",
            row.target, row.min_steps_per_s, row.median_steps_per_s, row.max_steps_per_s
        );
    }
    Ok(())
}
