//! `capture bench env`: environment steps per second beside the raw physics rate.

use capture_planner::PlannerKind;
use clap::Args;

#[derive(Debug, Args)]
pub struct EnvArgs {
    /// Control steps per configuration.
    #[arg(long, default_value_t = 2_000)]
    pub steps: usize,
    /// Scenario to step.
    #[arg(long, default_value = "fig11")]
    pub scenario: String,
    /// Worker threads for the vectorised runs (default: the machine's cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Weights of the planning network to time (default: the shipped ones).
    #[arg(long)]
    pub planner_weights: Option<std::path::PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn env(args: EnvArgs) -> anyhow::Result<()> {
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let planners = [
        capture_planner::build(PlannerKind::Analytic, None)?,
        capture_planner::build(PlannerKind::Network, args.planner_weights.as_deref())?,
    ];
    let report = capture_sim::bench::env(args.steps, &args.scenario, threads, &planners)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "scenario {}, {} physics steps per env step",
        report.scenario, report.substeps
    );
    println!(
        "raw physics              {:>10.0} steps/s  -> bound {:>8.0} env steps/s",
        report.physics_steps_per_s, report.physics_bound_env_steps_per_s
    );
    println!(
        "one CaptureEnv           {:>10.0} env steps/s (wrapper {:.1} % of step time; {:.1} % against the raw rounds)",
        report.single_env_steps_per_s,
        100.0 * report.wrapper_overhead,
        100.0 * report.wrapper_overhead_vs_raw
    );
    println!(
        "reset                    {:>10.1} ms per episode start",
        report.reset_ms
    );
    for row in &report.vectorized {
        println!(
            "VecEnv N={:<2} threads={}   {:>10.0} env steps/s ({:.2}x one env)",
            row.envs, row.threads, row.env_steps_per_s, row.speedup
        );
    }
    for row in &report.planners {
        println!(
            "planner {:<9}        {:>10.0} env steps/s; g costs {:>7.2} µs per step ({:.1} % of the step)",
            row.planner,
            row.env_steps_per_s,
            row.plan_us,
            100.0 * row.plan_share_of_step
        );
    }
    for row in &report.variants {
        println!(
            "{:<24} {:>10.0} env steps/s ({:.2}x the default)",
            row.variant, row.env_steps_per_s, row.ratio_to_default
        );
    }
    Ok(())
}
