//! `capture planner …`: the capture-pose dataset, the planning network's training and its
//! accuracy against the annotation (paper §3.2).

use anyhow::Context;
use capture_planner::dataset::{self, GeneratorOptions};
use capture_planner::eval::{self, PlannerReport};
use capture_planner::train::{self, TrainOptions};
use capture_planner::{NetworkPlanner, PlannerKind};
use capture_sim::{AnalyticPlanner, TargetKind};
use clap::{Args, Subcommand};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum PlannerCommand {
    /// Sample target poses, annotate their grasps in MuJoCo and write a dataset folder.
    Dataset(DatasetArgs),
    /// Fit the planning network to a dataset and write its safetensors file.
    Train(TrainArgs),
    /// Position and orientation errors (mm, deg) of the network and the analytic planner on a
    /// held-out dataset, and the share of predicted grasps IK reaches.
    Eval(EvalArgs),
}

#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// `satellite`, `plate`, `rod`, `irregular` or `all`.
    #[arg(long, default_value = "all")]
    pub target: String,
    /// Accepted samples per target type.
    #[arg(long)]
    pub count: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (manifest.json, samples.jsonl).
    #[arg(long)]
    pub out: PathBuf,
    /// Threads (one target type each at most; default: the machine's cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Weights file to write.
    #[arg(long, default_value = "planner.safetensors")]
    pub out: PathBuf,
    #[arg(long, default_value_t = TrainOptions::default().steps)]
    pub steps: usize,
    #[arg(long, default_value_t = TrainOptions::default().batch_size)]
    pub batch_size: usize,
    #[arg(long, default_value_t = TrainOptions::default().learning_rate)]
    pub learning_rate: f64,
    /// Hidden layer sizes, comma-separated.
    #[arg(long, default_value = "128,128", value_delimiter = ',')]
    pub hidden: Vec<usize>,
    /// Seeds the initialisation and the minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Compute threads for candle.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Held-out dataset folder.
    #[arg(long)]
    pub data: PathBuf,
    /// Network weights (default: the shipped planner/planner.safetensors).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Skip the inverse-kinematics check of the predictions (faster).
    #[arg(long)]
    pub no_reach: bool,
    /// Threads for the IK check (default: the machine's cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(command: PlannerCommand) -> anyhow::Result<()> {
    match command {
        PlannerCommand::Dataset(args) => dataset(args),
        PlannerCommand::Train(args) => train(args),
        PlannerCommand::Eval(args) => evaluate(args),
    }
}

fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn dataset(args: DatasetArgs) -> anyhow::Result<()> {
    let targets = if args.target == "all" {
        TargetKind::ALL.to_vec()
    } else {
        vec![args.target.parse::<TargetKind>()?]
    };
    let data = dataset::generate(&GeneratorOptions {
        targets,
        count: args.count,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(cores),
    })?;
    dataset::write(&data, &args.out)?;
    for counts in &data.manifest.targets {
        println!(
            "{:<10} drawn {:>6}  accepted {:>6}  unreachable {:>6}  pre-grasp blocked {:>6}",
            counts.target.name(),
            counts.drawn,
            counts.accepted,
            counts.unreachable,
            counts.pre_grasp_blocked
        );
    }
    println!("wrote {}", args.out.display());
    Ok(())
}

fn train(args: TrainArgs) -> anyhow::Result<()> {
    super::set_compute_threads(args.threads)?;
    let data = dataset::read(&args.data)?;
    let options = TrainOptions {
        hidden: args.hidden,
        steps: args.steps,
        batch_size: args.batch_size,
        learning_rate: args.learning_rate,
        seed: args.seed,
    };
    let bar = indicatif::ProgressBar::new(options.steps as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {msg}")
            .context("progress bar template")?,
    );
    let _logs_above_the_bar = crate::terminal::logs_above(&bar);
    let started = std::time::Instant::now();
    let planner = train::train(&data, &options, 100, |point| {
        bar.set_position(point.step as u64 + 1);
        bar.set_message(format!("loss {:.3e}", point.loss));
    })?;
    bar.finish();
    planner.save(&args.out)?;
    println!(
        "trained {} steps on {} accepted samples (dataset seed {}) in {:.1} s; {} parameters; wrote {}",
        options.steps,
        data.accepted().count(),
        data.manifest.seed,
        started.elapsed().as_secs_f64(),
        planner.parameters(),
        args.out.display()
    );
    Ok(())
}

/// `capture planner eval --json`.
#[derive(Debug, Serialize)]
struct EvalReport {
    data: String,
    dataset_seed: u64,
    weights: String,
    /// The network first, then the analytic baseline.
    planners: Vec<PlannerReport>,
}

fn evaluate(args: EvalArgs) -> anyhow::Result<()> {
    let data = dataset::read(&args.data)?;
    let network = match &args.weights {
        Some(path) => NetworkPlanner::load(path)?,
        None => NetworkPlanner::from_bytes(capture_planner::SHIPPED_WEIGHTS)?,
    };
    let threads = args.threads.unwrap_or_else(cores);
    let check = !args.no_reach;
    let report = EvalReport {
        data: args.data.display().to_string(),
        dataset_seed: data.manifest.seed,
        weights: args
            .weights
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "shipped".into()),
        planners: vec![
            eval::evaluate(&network, &data, check, threads)?,
            eval::evaluate(&AnalyticPlanner, &data, check, threads)?,
        ],
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{} (seed {}), weights {}",
        report.data, report.dataset_seed, report.weights
    );
    print!(
        "{}",
        capture_planner::eval_table::text_table(&report.planners)
    );
    Ok(())
}

/// `--planner` and `--planner-weights`, for every command that builds environments; they
/// override a config file's `planner` and `planner_weights`.
#[derive(Debug, Clone, Default, Args)]
pub struct PlannerArgs {
    /// Where the capture pose g comes from: `network` (the planning network of §3.2; the
    /// default) or `analytic` (the target's grasp region, exactly).
    #[arg(long)]
    pub planner: Option<PlannerKind>,
    /// Weights of the planning network (default: the shipped planner/planner.safetensors).
    #[arg(long)]
    pub planner_weights: Option<PathBuf>,
}

impl PlannerArgs {
    /// The flags over `kind` and `weights` (from a config file, or the defaults).
    pub fn resolve(
        &self,
        kind: PlannerKind,
        weights: Option<PathBuf>,
    ) -> (PlannerKind, Option<PathBuf>) {
        (
            self.planner.unwrap_or(kind),
            self.planner_weights.clone().or(weights),
        )
    }

    /// The planner the flags choose over `kind` and `weights`.
    pub fn build(
        &self,
        kind: PlannerKind,
        weights: Option<PathBuf>,
    ) -> anyhow::Result<std::sync::Arc<dyn capture_sim::CapturePlanner>> {
        let (kind, weights) = self.resolve(kind, weights);
        capture_planner::build(kind, weights.as_deref())
            .with_context(|| format!("cannot build the {kind:?} capture planner"))
    }
}
