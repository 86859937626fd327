//! `capture env …`: list scenarios and roll out a policy, one JSON record per step.

use super::planner::PlannerArgs;
use crate::config::CaptureConfig;
use capture_sim::task::evaluate::Controller;
use capture_sim::task::scenario;
use capture_sim::task::{ACT_DIM, CaptureEnv, EndReason, StepInfo};
use clap::{Args, Subcommand};
use rand::{Rng, SeedableRng};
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
    steps: usize,
    /// The step from which `--policy` acted (0 without `--hand-over`).
    handed_over_at: Option<usize>,
    episode_return: f64,
    end: Option<EndReason>,
    success: bool,
    /// Seconds of simulated time.
    duration_s: f64,
    enclose_start_error: Option<[f64; 2]>,
    max_arm_joint_speed_rad_per_s: f64,
    max_contact_force_n: f64,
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

enum Policy {
    Random(Box<rand_chacha::ChaCha8Rng>),
    /// The scripted baseline or a checkpoint's deterministic policy (`super::policy`).
    Controller(Box<dyn Controller>),
}

fn rollout(args: RolloutArgs) -> anyhow::Result<()> {
    if !(args.hand_over.is_finite() && args.hand_over >= 0.0) {
        anyhow::bail!(
            "--hand-over must be a distance >= 0, got {}",
            args.hand_over
        );
    }
    let config = CaptureConfig::load(args.config.as_deref())?;
    let spec = scenario::find(&args.scenario, &config.scenarios)?;
    let planner = args
        .planner
        .build(config.planner, config.planner_weights.clone())?;
    let (mut policy, task) = match args.policy.as_str() {
        "random" => (
            Policy::Random(Box::new(rand_chacha::ChaCha8Rng::seed_from_u64(args.seed))),
            config.task.clone(),
        ),
        name => {
            let chosen = match name {
                "scripted" => super::policy::scripted(),
                path => super::policy::checkpoint(Path::new(path))?,
            };
            let task = chosen.task_for(&config.task);
            (Policy::Controller(chosen.controller), task)
        }
    };
    let mut env = CaptureEnv::with_planner(task, planner)?;
    let mut observation = env.reset(args.seed, &spec)?;
    if let Policy::Controller(controller) = &mut policy {
        controller.reset();
    }
    // Until the hand-over, the scripted controller acts in the policy's action space.
    let mut lead = (args.hand_over > 0.0).then(|| super::policy::scripted().controller);
    let mut handed_over_at = None;
    let mut out = std::io::stdout().lock();
    let target = env.scenario().map(|s| s.target.name()).unwrap_or("unknown");
    let mut episode_return = 0.0;
    let mut max_speed: f64 = 0.0;
    let mut max_force: f64 = 0.0;
    let mut steps = 0;
    let last = loop {
        if handed_over_at.is_none()
            && capture_sim::task::labelled::hands_over(
                capture_sim::task::observation::distance_to_p(&observation),
                args.hand_over,
            )
        {
            handed_over_at = Some(steps);
            lead = None;
        }
        let action: Vec<f32> = match (&mut lead, &mut policy) {
            (Some(scripted), _) => scripted.act(&env, &observation)?,
            (None, Policy::Random(rng)) => (0..ACT_DIM)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect(),
            (None, Policy::Controller(controller)) => controller.act(&env, &observation)?,
        };
        let result = env.step(&action)?;
        steps += 1;
        episode_return += result.reward;
        max_speed = result.info.joint_velocities[..6]
            .iter()
            .fold(max_speed, |m, v| m.max(v.abs()));
        max_force = max_force.max(result.info.contacts.max_normal_force);
        if args.json {
            let record = StepRecord {
                record: "step",
                reward: result.reward,
                terminated: result.terminated,
                truncated: result.truncated,
                info: &result.info,
            };
            writeln!(out, "{}", serde_json::to_string(&record)?)?;
        } else if steps % 20 == 0 || result.terminated || result.truncated {
            writeln!(
                out,
                "t={:>6.2}s stage={:<8} d_p={:.3} m o_p={:.3} rad fingers={} reward={:.3}",
                result.info.time,
                format!("{:?}", result.info.stage),
                result.info.d_p,
                result.info.o_p,
                result.info.contacts.fingers_touching(),
                result.reward
            )?;
        }
        if result.terminated || result.truncated {
            break result.info;
        }
        observation = result.observation;
    };
    let summary = Summary {
        record: "summary",
        scenario: &args.scenario,
        target,
        policy: &args.policy,
        seed: args.seed,
        steps,
        handed_over_at,
        episode_return,
        end: last.end,
        success: last.end == Some(EndReason::Success),
        duration_s: last.time,
        enclose_start_error: last.enclose_start_error,
        max_arm_joint_speed_rad_per_s: max_speed,
        max_contact_force_n: max_force,
    };
    writeln!(out, "{}", serde_json::to_string(&summary)?)?;
    Ok(())
}
