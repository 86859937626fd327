//! `capture env …`: list scenarios and roll out a policy, one JSON record per step.

use super::planner::PlannerArgs;
use crate::config::CaptureConfig;
use capture_sim::task::evaluate::Controller;
use capture_sim::task::rollout::{RolloutSummary, UniformRandom, roll_out};
use capture_sim::task::scenario;
use capture_sim::task::{CaptureEnv, StepInfo};
use clap::{Args, Subcommand};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// List the scenarios (built-in and from the config file).
    Scenarios(ScenariosArgs),
    /// Run one episode and print every step.
    Rollout(RolloutArgs),
    /// Success rate of the scripted baseline per target type on held-out random scenarios.
    Baseline(BaselineArgs),
}

#[derive(Debug, Args)]
pub struct BaselineArgs {
    /// Episodes per target type.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Picks the held-out set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// One JSON object (summary and every episode).
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ScenariosArgs {
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Scenario name (`capture env scenarios` lists them).
    #[arg(long, default_value = "fig11")]
    pub scenario: String,
    /// `random`, `scripted`, or the path of a policy checkpoint (safetensors; its deterministic
    /// policy, in the action space its run's `config.json` records, as `capture evaluate` scores
    /// it: `--seed` with an episode seed from an `evaluation.json` replays that episode).
    #[arg(long, default_value = "scripted")]
    pub policy: String,
    /// Seed of the scenario draw and of the random policy.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The scripted controller acts until the grasp centre is first within this distance of
    /// P, m, and `--policy` from then on, as `capture imitate --hand-over` runs the policy's
    /// episodes (0: `--policy` from the start).
    #[arg(long, default_value_t = 0.0)]
    pub hand_over: f64,
    /// Config file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// One JSON record per step, then a summary record; otherwise a short table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: EnvCommand) -> anyhow::Result<()> {
    match command {
        EnvCommand::Scenarios(args) => scenarios(args),
        EnvCommand::Rollout(args) => rollout(args),
        EnvCommand::Baseline(args) => baseline(args),
    }
}

fn baseline(args: BaselineArgs) -> anyhow::Result<()> {
    use capture_sim::task::evaluate::{self, Scripted};
    let config = CaptureConfig::load(args.config.as_deref())?;
    let planner = args
        .planner
        .build(config.planner, config.planner_weights.clone())?;
    let mut controller = Scripted::default();
    let report = evaluate::evaluate(
        &mut controller,
        "scripted",
        &config.task,
        planner,
        &capture_sim::TargetKind::ALL,
        args.episodes,
        args.seed,
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "scripted baseline, {} held-out episodes per target, seed {}",
        args.episodes, args.seed
    );
    print!("{}", capture_report::table::text(&report));
    Ok(())
}

fn scenarios(args: ScenariosArgs) -> anyhow::Result<()> {
    let config = CaptureConfig::load(args.config.as_deref())?;
    for spec in scenario::builtin().into_iter().chain(config.scenarios) {
        let targets: Vec<&str> = spec.targets.iter().map(|t| t.name()).collect();
        let facing = spec
            .facing_cone_deg
            .map(|cone| format!(", grasp open within {cone}° of the hand"))
            .unwrap_or_default();
        println!(
            "{:<18} targets {:<32} position {:?}..{:?} attitude {:?}{facing}",
            spec.name,
            targets.join(","),
            spec.position_min,
            spec.position_max,
            spec.attitude
        );
    }
    Ok(())
}

/// The summary record closing a rollout.
#[derive(Debug, Serialize)]
struct Summary<'a> {
    record: &'static str,
    scenario: &'a str,
    target: &'a str,
    policy: &'a str,
    seed: u64,
    #[serde(flatten)]
    rollout: RolloutSummary,
}

#[derive(Debug, Serialize)]
struct StepRecord<'a> {
    record: &'static str,
    reward: f64,
    terminated: bool,
    truncated: bool,
    #[serde(flatten)]
    info: &'a StepInfo,
}

fn rollout(args: RolloutArgs) -> anyhow::Result<()> {
    let config = CaptureConfig::load(args.config.as_deref())?;
    let spec = scenario::find(&args.scenario, &config.scenarios)?;
    let planner = args
        .planner
        .build(config.planner, config.planner_weights.clone())?;
    let (mut controller, task): (Box<dyn Controller>, _) = match args.policy.as_str() {
        "random" => (Box::new(UniformRandom::new(args.seed)), config.task.clone()),
        name => {
            let chosen = match name {
                "scripted" => super::policy::scripted(),
                path => super::policy::checkpoint(Path::new(path))?,
            };
            let task = chosen.task_for(&config.task);
            (chosen.controller, task)
        }
    };
    let mut env = CaptureEnv::with_planner(task, planner)?;
    // Until the hand-over, the scripted controller acts in the policy's action space.
    let mut lead = (args.hand_over > 0.0).then(|| super::policy::scripted().controller);
    let mut out = std::io::stdout().lock();
    let mut steps = 0usize;
    let rollout = roll_out(
        &mut env,
        &spec,
        args.seed,
        controller.as_mut(),
        lead.as_deref_mut(),
        args.hand_over,
        |result| {
            steps += 1;
            let written = if args.json {
                let record = StepRecord {
                    record: "step",
                    reward: result.reward,
                    terminated: result.terminated,
                    truncated: result.truncated,
                    info: &result.info,
                };
                serde_json::to_string(&record)
                    .map_err(std::io::Error::other)
                    .and_then(|line| writeln!(out, "{line}"))
            } else if steps.is_multiple_of(20) || result.terminated || result.truncated {
                writeln!(
                    out,
                    "t={:>6.2}s stage={:<8} d_p={:.3} m o_p={:.3} rad fingers={} reward={:.3}",
                    result.info.time,
                    format!("{:?}", result.info.stage),
                    result.info.d_p,
                    result.info.o_p,
                    result.info.contacts.fingers_touching(),
                    result.reward
                )
            } else {
                Ok(())
            };
            written.map_err(|error| capture_sim::SimError::Io {
                path: "stdout".into(),
                error,
            })
        },
    )?;
    let target = env.scenario().map(|s| s.target.name()).unwrap_or("unknown");
    let summary = Summary {
        record: "summary",
        scenario: &args.scenario,
        target,
        policy: &args.policy,
        seed: args.seed,
        rollout,
    };
    writeln!(out, "{}", serde_json::to_string(&summary)?)?;
    Ok(())
}
