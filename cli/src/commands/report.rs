//! `capture report RUN_DIR`: the paper's figures from this project's own runs, the measured
//! Table 3, the evaluation tables, pictures of captures, and the results page.
//!
//! It reads from RUN_DIR the training metrics (Fig. 8; layouts in [`curves`]), a policy
//! checkpoint (`--checkpoint`, else `RUN_DIR/checkpoints/learner/learner.safetensors`, else
//! the first `RUN_DIR/*/*/checkpoints/learner/learner.safetensors`; with none, or with
//! `--policy scripted`, the scripted baseline acts, and every title and the page say so) and
//! evaluations (`RUN_DIR/evaluations/<label>/evaluation.json` and `--evaluation
//! LABEL=FILE`). It records the policy on the paper's named scenarios (Figs. 9–13 from
//! `fig11`, Fig. 15 from `a1`–`a3`, Figs. 16–18 from `plate`, `rod`, `irregular`), renders
//! them where OpenGL is available (Fig. 14), and writes into `--out` (default
//! `RUN_DIR/report`): `figNN.png`/`.svg`, `trajectories/<scenario>.csv`, `frames/`,
//! `table3.json`, `curves.json`, and the page (`--page`, default `OUT/RESULTS.md`).

use super::policy::{self, Chosen};
use super::render::{self, PictureOptions};
use anyhow::Context;
use capture_report::page::{self, Recording, Report};
use capture_report::paper_figures::write_paper_figures;
use capture_report::run_dir::{find_checkpoint, labelled, read_evaluation, read_suite};
use capture_report::{curves, figures, plot};
use capture_sim::task::strategy::{self, CaptureStrategy};
use capture_sim::task::trajectory::{self, Trajectory};
use capture_sim::task::{CaptureEnv, scenario};
use clap::Args;
use std::path::PathBuf;

/// The paper's named scenarios, in the order of its figures.
pub const PAPER_SCENARIOS: &str = "fig11,a1,a2,a3,plate,rod,irregular";

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The run directory: a `capture train --out` directory, or one holding
    /// `<algo>/metrics.jsonl` or `<algo>/<seed>/metrics.jsonl` (Fig. 8, OAC next to SAC), with
    /// optional `checkpoints/learner/learner.safetensors` (the policy recorded) and
    /// `evaluations/<label>/evaluation.json` (tables).
    pub run_dir: PathBuf,
    /// The policy to record; default: the run's learner checkpoint.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// `scripted`: record the scripted baseline (labelled as such everywhere).
    #[arg(long)]
    pub policy: Option<String>,
    /// Output directory for figures, trajectories and frames (default RUN_DIR/report).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The Markdown page to write (default OUT/RESULTS.md); links in it are relative to it.
    #[arg(long)]
    pub page: Option<PathBuf>,
    /// An evaluation to tabulate, as LABEL=FILE (an `evaluation.json` of `capture evaluate`);
    /// repeatable.
    #[arg(long = "evaluation", value_name = "LABEL=FILE")]
    pub evaluations: Vec<String>,
    /// A non-cooperative suite to tabulate, as LABEL=FILE (a `suite.json` of `capture evaluate
    /// --suite noncooperative`); repeatable. `RUN_DIR/evaluations/<label>/suite.json` files are
    /// found too.
    #[arg(long = "suite", value_name = "LABEL=FILE")]
    pub suites: Vec<String>,
    /// The named scenarios to record (comma-separated).
    #[arg(long, default_value = PAPER_SCENARIOS)]
    pub scenarios: String,
    /// Seed of the scenario draws (the paper's scenarios are fixed poses).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the pictures even where OpenGL is available.
    #[arg(long)]
    pub no_render: bool,
    #[command(flatten)]
    pub pictures: PictureOptions,
    #[command(flatten)]
    pub planner: super::planner::PlannerArgs,
    /// Config file (TOML): the task, the planner and extra scenarios.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

fn choose_policy(args: &ReportArgs) -> anyhow::Result<(Chosen, Option<String>)> {
    if args.policy.is_some() || args.checkpoint.is_some() {
        return Ok((
            policy::choose(args.policy.as_deref(), args.checkpoint.as_slice())?,
            None,
        ));
    }
    match find_checkpoint(&args.run_dir) {
        Some(path) => Ok((policy::checkpoint(&path)?, None)),
        None => Ok((
            policy::scripted(),
            Some(format!(
                "{} holds no learner checkpoint (checkpoints/learner/learner.safetensors)",
                args.run_dir.display()
            )),
        )),
    }
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.run_dir.is_dir(),
        "run directory {} does not exist (give a `capture train --out` directory, or one \
         holding <algo>/<seed>/metrics.jsonl)",
        args.run_dir.display()
    );
    let config = crate::config::CaptureConfig::load(args.config.as_deref())?;
    let specs = args
        .scenarios
        .split(',')
        .map(|name| scenario::find(name.trim(), &config.scenarios))
        .collect::<Result<Vec<_>, _>>()?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run_dir.join("report"));
    let page_path = args.page.clone().unwrap_or_else(|| out.join("RESULTS.md"));
    let trajectories_dir = out.join("trajectories");
    let frames_dir = out.join("frames");
    std::fs::create_dir_all(&trajectories_dir)
        .with_context(|| format!("cannot create {}", trajectories_dir.display()))?;
    let evaluations = labelled(
        &args.evaluations,
        "evaluation",
        &args.run_dir,
        "evaluation.json",
        read_evaluation,
    )?;
    let suites = labelled(
        &args.suites,
        "suite",
        &args.run_dir,
        "suite.json",
        read_suite,
    )?;
    let (mut chosen, fallback_reason) = choose_policy(&args)?;
    if let Some(reason) = &fallback_reason {
        println!("{reason}: recording the scripted baseline instead");
    }
    let who = if chosen.scripted {
        "scripted baseline".to_string()
    } else {
        format!("policy {}", chosen.label)
    };

    let mut render_skipped = args
        .no_render
        .then(|| "pictures skipped (--no-render)".to_string());
    let task = chosen.task_for(&config.task);
    // g from the same planner `capture evaluate` scores with (the network by default).
    let planner = args
        .planner
        .build(config.planner, config.planner_weights.clone())?;
    let mut recordings = Vec::new();
    for spec in &specs {
        let csv = trajectories_dir.join(format!("{}.csv", spec.name));
        let mut pictures = None;
        let trajectory = if render_skipped.is_none() {
            match render::capture_pictures(
                &mut chosen,
                spec,
                args.seed,
                &task,
                planner.clone(),
                &args.pictures,
                &frames_dir,
            ) {
                Ok(p) => {
                    pictures = Some((p.filmstrip, p.gif, p.filmstrip_times_s));
                    Some(p.trajectory)
                }
                Err(error) => {
                    println!("no pictures: {error:#}");
                    render_skipped = Some(format!("{error:#}"));
                    None
                }
            }
        } else {
            None
        };
        let trajectory = match trajectory {
            Some(t) => t,
            None => {
                let mut env = CaptureEnv::with_planner(task.clone(), planner.clone())?;
                trajectory::record(
                    &mut env,
                    chosen.controller.as_mut(),
                    &chosen.label,
                    spec,
                    args.seed,
                    |_, _| Ok(()),
                )?
            }
        };
        trajectory.write_csv(&csv)?;
        let measured = strategy::measure(&trajectory);
        println!("{:<10} {}", spec.name, figures::outcome(&trajectory));
        recordings.push(Recording {
            trajectory,
            strategy: measured,
            csv,
            pictures,
        });
    }
    let table3: Vec<&CaptureStrategy> = recordings.iter().map(|r| &r.strategy).collect();
    std::fs::write(out.join("table3.json"), serde_json::to_vec_pretty(&table3)?)?;

    let runs = curves::discover(&args.run_dir)?;
    let algo_curves = curves::aggregate(&runs);
    std::fs::write(
        out.join("curves.json"),
        serde_json::to_vec_pretty(&algo_curves)?,
    )?;

    let plots_skipped =
        (!plot::font_ready()).then(|| format!("no plots: the font {} is missing", plot::FONT));
    let figure_files = match plots_skipped {
        None => {
            let trajectories: Vec<&Trajectory> = recordings.iter().map(|r| &r.trajectory).collect();
            write_paper_figures(&algo_curves, &trajectories, &who, &out)?
        }
        Some(_) => Vec::new(),
    };
    let report = Report {
        command: super::invocation(),
        run_dir: args.run_dir.clone(),
        policy_label: chosen.label.clone(),
        scripted: chosen.scripted,
        fallback_reason,
        curves: algo_curves,
        evaluations,
        suites,
        recordings,
        figures: figure_files,
        render_skipped,
        plots_skipped,
    };
    if let Some(parent) = page_path.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let text = page::markdown(&report, &page_path);
    std::fs::write(&page_path, text)
        .with_context(|| format!("cannot write {}", page_path.display()))?;
    println!(
        "wrote {} and the files in {}",
        page_path.display(),
        out.display()
    );
    Ok(())
}
