//! `capture bench …`: measured speed, printed as a report or one JSON object (`--json`).

use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Raw MuJoCo steps per second for the scene with each target, on one core.
    Physics(PhysicsArgs),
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
    }
}

fn physics(args: PhysicsArgs) -> anyhow::Result<()> {
    let report = capture_sim::bench::physics(args.steps, args.rounds)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("raw physics steps/s, one core ({} steps x {} rounds, timestep {} s)", args.steps, args.rounds, report.timestep_s);
    println!("{:<10} {:>12} {:>12} {:>12}", "target", "min", "median", "max");
    for row in &report.targets {
        println!("{:<10} {:>12.0} {:>12.0} {:>12.0}", row.target, row.min_steps_per_s, row.median_steps_per_s, row.max_steps_per_s);
    }
    Ok(())
}
