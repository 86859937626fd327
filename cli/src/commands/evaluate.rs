//! `capture evaluate`: held-out scoring of a checkpoint, of the scripted controller, or of the
//! weights a learner serves (`--parameters`), once; `--watch` runs on as a service
//! ([`super::evaluator`]).

use super::planner::PlannerArgs;
use super::roles::{ParametersTokenArgs, read_config, runtime, url};
use anyhow::Context;
use capture_actor::ActorConfig;
use capture_agent::Dims;
use capture_planner::PlannerKind;
use capture_sim::task::{ACT_DIM, OBS_DIM, TaskConfig, evaluate};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// ActorConfig TOML whose `oac` (network sizes) and `task` the policy is scored with, and
    /// whose `parameters_token` and `parameters_tls` the weights client uses; without it, the
    /// reference OAC sizes, the default task and plaintext.
    #[arg(long, env = "CAPTURE_EVALUATOR_CONFIG")]
    pub config: Option<PathBuf>,
    /// A weights file (learner or actor safetensors); or use --parameters. Given more than
    /// once, the checkpoints act as an ensemble: each decides from the same observation and
    /// the mean of their actions is applied.
    #[arg(long)]
    pub checkpoint: Vec<PathBuf>,
    /// Fetch weights from a learner, host:port.
    #[arg(long, env = "CAPTURE_PARAMETERS")]
    pub parameters: Option<String>,
    /// With --parameters: a version newer than this (default: the latest).
    #[arg(long)]
    pub newer_than: Option<u64>,
    #[command(flatten)]
    pub parameters_token: ParametersTokenArgs,
    /// `scripted` scores the classical baseline instead of a network.
    #[arg(long)]
    pub policy: Option<String>,
    /// `all` (held-out random poses of every target type), `all-facing` (the same with the
    /// capture face turned towards the hand, `facing-<target>`), or a comma-separated list of
    /// target types (`rod` = `random-rod`) and scenario names (`fig11,a1`).
    #[arg(long, default_value = "all")]
    pub scenarios: String,
    /// Held-out episodes per scenario (a fixed scenario such as `fig11` runs once).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// `noncooperative`: score the same held-out draws at each perturbation level of
    /// `--levels` (spinning, drifting, unknown and mis-modelled targets, noisy and late
    /// sensing), each episode run on 5 s past its capture to measure the hold.
    #[arg(long, value_parser = ["noncooperative"])]
    pub suite: Option<String>,
    /// With --suite: a comma-separated list of levels (static, spin-1, spin-3, spin-5, drift,
    /// model, sensing, all).
    #[arg(
        long,
        requires = "suite",
        default_value = "static,spin-1,spin-3,spin-5,drift,model,sensing,all"
    )]
    pub levels: String,
    /// Picks the held-out set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory for `evaluation.json` (with --watch: `evaluation-v<version>.json`, the
    /// version zero-padded to 9 digits).
    #[arg(long, env = "CAPTURE_EVALUATOR_OUT")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// Print the whole evaluation as one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// With --parameters: keep running, and score every new version the learner publishes
    /// (versions published during an evaluation are skipped, the newest is scored next).
    #[arg(long, requires = "parameters")]
    pub watch: bool,
    /// Serve Prometheus metrics on this host:port (`/metrics`), with --watch.
    #[arg(long, env = "CAPTURE_METRICS_LISTEN", requires = "watch")]
    pub metrics_listen: Option<String>,
}

/// What an evaluation uses from the actor's config (the defaults without one): the network
/// sizes (`oac`), the task, and the weights client's token and TLS trust.
#[derive(Debug)]
pub(crate) struct EvaluationSetup {
    pub oac: capture_agent::OacConfig,
    pub task: TaskConfig,
    pub dims: Dims,
    actor: ActorConfig,
}

/// Reads `config` and applies `--parameters-token[-file]`.
pub(crate) fn evaluation_setup(args: &EvaluateArgs) -> anyhow::Result<EvaluationSetup> {
    let mut actor: ActorConfig = read_config(args.config.as_deref())?;
    args.parameters_token.apply(&mut actor.parameters_token)?;
    Ok(EvaluationSetup {
        oac: actor.oac.clone(),
        task: actor.task.clone(),
        dims: Dims {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
        },
        actor,
    })
}

impl EvaluationSetup {
    /// The weights client for the learner at `address` (host:port), over TLS when the config
    /// has `[parameters_tls]`.
    pub(crate) fn weights_source(
        &self,
        address: &str,
    ) -> anyhow::Result<capture_actor::weights::WeightsSource> {
        let actor = ActorConfig {
            parameters: url(address, self.actor.parameters_tls.is_some()),
            ..self.actor.clone()
        };
        Ok(actor.weights_source()?)
    }
}

pub fn evaluate(args: EvaluateArgs) -> anyhow::Result<()> {
    let setup = evaluation_setup(&args)?;
    let (oac, task, dims) = (&setup.oac, &setup.task, setup.dims);
    let specs = evaluate::scenario_set(&args.scenarios, &[])?;
    let mut chosen = match (
        &args.parameters,
        !args.checkpoint.is_empty() || args.policy.is_some(),
    ) {
        (Some(_), true) => {
            anyhow::bail!("give one of --checkpoint, --parameters and --policy scripted")
        }
        (Some(address), false) => {
            let source = setup.weights_source(address)?;
            let weights = runtime()?
                .block_on(capture_actor::weights::fetch(&source, args.newer_than))?
                .ok_or_else(|| {
                    anyhow::anyhow!("{address} has no weights newer than {:?}", args.newer_than)
                })?;
            super::policy::Chosen {
                label: format!("{address}@v{}", weights.version),
                controller: Box::new(capture_actor::policy::DeterministicPolicy::from_bytes(
                    weights.blob.to_vec(),
                    oac,
                    dims,
                )?),
                scripted: false,
                action: None,
                base_range_deg: None,
            }
        }
        (None, _) => super::policy::choose(args.policy.as_deref(), &args.checkpoint)?,
    };
    let planner = args.planner.build(PlannerKind::default(), None)?;
    let task = chosen.task_for(task);
    if args.suite.is_some() {
        let levels: Vec<String> = args
            .levels
            .split(',')
            .map(|l| l.trim().to_string())
            .collect();
        for level in &levels {
            capture_sim::task::perturbation::Perturbations::level(level)?;
        }
        let mut report = evaluate::evaluate_suite(
            chosen.controller.as_mut(),
            &chosen.label,
            &task,
            planner,
            &specs,
            &levels,
            args.episodes,
            args.seed,
        )?;
        report.command = Some(super::invocation());
        if let Some(out) = &args.out {
            std::fs::create_dir_all(out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let path = out.join("suite.json");
            std::fs::write(&path, serde_json::to_vec_pretty(&report)?)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        if args.json {
            println!("{}", serde_json::to_string(&report)?);
        } else {
            println!(
                "{}: non-cooperative suite, {} held-out episodes per scenario, seed {}",
                chosen.label, args.episodes, args.seed
            );
            print!("{}", capture_report::table::suite_text(&report));
        }
        return Ok(());
    }
    let mut report = evaluate::evaluate_scenarios(
        chosen.controller.as_mut(),
        &chosen.label,
        &task,
        planner,
        &specs,
        args.episodes,
        args.seed,
    )?;
    report.command = Some(super::invocation());
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let path = out.join("evaluation.json");
        std::fs::write(&path, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} held-out episodes per scenario, seed {}",
        chosen.label, args.episodes, args.seed
    );
    print!("{}", capture_report::table::text(&report));
    Ok(())
}
