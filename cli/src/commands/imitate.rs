//! `capture imitate`: behaviour cloning of the scripted controller in DAgger rounds
//! (`capture_actor::dagger`), with a held-out check after each round. Its run directory
//! holds what `capture evaluate --checkpoint <out>/learner.safetensors` needs.

use anyhow::Context;
use capture_actor::dagger::{Dagger, DaggerConfig, RoundReport};
use capture_agent::Preset;
use capture_sim::task::TaskConfig;
use capture_sim::task::labelled::{ExpertNoise, LabelledOptions};
use clap::Args;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use super::planner::PlannerArgs;

#[derive(Debug, Args)]
pub struct ImitateArgs {
    /// Run directory: config.json, rounds.jsonl, learner.safetensors (the policy after the
    /// last round) and each round's held-out check.
    #[arg(long)]
    pub out: PathBuf,
    /// DAgger rounds. Round 0 is the controller's own episodes.
    #[arg(long, default_value_t = 8)]
    pub rounds: usize,
    /// Episodes per round.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// β: the share of round r's episodes that the controller acts is β^r; the policy acts
    /// in the rest, and the controller labels every state either way.
    #[arg(long, default_value_t = 0.5)]
    pub beta: f64,
    /// Adam steps of behaviour cloning after each round, on every row so far.
    #[arg(long, default_value_t = 4000)]
    pub updates: usize,
    /// Learning rate of behaviour cloning.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Rows per Adam step.
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Adam steps of one more fit on every row after the last round, with the learning rate
    /// annealed from `--lr` to `--final-lr` along half a cosine; 0 is none. Its result is
    /// `final-fit.json`, and the saved policy is the one after it.
    #[arg(long, default_value_t = 0)]
    pub final_updates: usize,
    /// The learning rate the final fit ends at.
    #[arg(long, default_value_t = 1e-5)]
    pub final_lr: f64,
    /// Write every row to `<out>/rows.safetensors` after the rounds (before the final fit),
    /// for a later `--rows-from`.
    #[arg(long)]
    pub save_rows: bool,
    /// Start from the rows of this file (a `rows.safetensors` of `--save-rows`) before the
    /// rounds: with `--rounds 0 --final-updates N`, a fit on rows kept from an earlier run,
    /// with no episodes.
    #[arg(long)]
    pub rows_from: Option<PathBuf>,
    /// Widths of the policy's two hidden layers (the critics get the same; they are not
    /// trained here), as `256,256` or `256 256`. Default: the preset's.
    #[arg(long, value_delimiter = ',', num_args = 1..=2)]
    pub hidden_sizes: Option<Vec<usize>>,
    /// Hyperparameter preset the policy's shape and the later RL start from.
    #[arg(long, default_value = "oac-reference")]
    pub preset: String,
    /// What the arm part of the action commands (`capture_sim::task::action`).
    #[arg(long, default_value = "joint-velocity")]
    pub arm_action: capture_sim::task::action::ArmAction,
    /// Scenario the training poses are drawn from.
    #[arg(long, default_value = "random")]
    pub scenario: String,
    /// Held-out episodes per target type after each round (0: none). They are drawn with
    /// `--check-seed`, not with the seed of the final held-out test.
    #[arg(long, default_value_t = 10)]
    pub check_episodes: usize,
    /// The `--scenarios` set of the held-out check: `all` (`random-<target>`) or
    /// `all-facing` (`facing-<target>`), as `capture evaluate` takes it.
    #[arg(long, default_value = "all")]
    pub check_scenarios: String,
    /// Seed of the held-out check after each round (the final test is `capture evaluate
    /// --seed 1`).
    #[arg(long, default_value_t = 2)]
    pub check_seed: u64,
    /// Who labels every state: `teacher` (the scripted controller heading for its next
    /// waypoint from wherever the arm is) or `controller` (the scripted controller as it runs
    /// on its own, pulling back onto its planned segment at 4 /s).
    #[arg(long, value_enum, default_value = "teacher")]
    pub expert: Expert,
    /// σ of the noise added to what the expert does in its own episodes, in action units
    /// (DART: its rows keep the clean label, so they teach how to steer back); 0 is none.
    #[arg(long, default_value_t = 0.0)]
    pub expert_noise: f64,
    /// ρ of that noise, an AR(1) process per action entry: 0 is white noise, 0.95 keeps a
    /// push for about 20 control periods.
    #[arg(long, default_value_t = 0.9)]
    pub expert_noise_rho: f64,
    /// Distance of the grasp centre from P within which no noise is added, m; all of it
    /// beyond twice this.
    #[arg(long, default_value_t = 0.4)]
    pub expert_noise_quiet: f64,
    /// In the policy's episodes the expert acts until the grasp centre is first within this
    /// distance of P, m, and the policy from then on (0: from the start). About the
    /// pre-grasp stand-off (0.3) asks the policy for the final approach and enclosing alone.
    #[arg(long, default_value_t = 0.0)]
    pub hand_over: f64,
    /// Threads that run episodes side by side, and that the fits use.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Who takes the fits' Adam steps: `fused` (the hand-written CPU kernels, the faster on a
    /// CPU) or `candle` (candle's autograd, on a GPU where the build has CUDA). Both draw the
    /// same minibatches and compute the same gradients.
    #[arg(long, default_value = "fused")]
    pub backend: capture_agent::Backend,
    /// Fit on observations standardised per entry by the mean and standard deviation of the
    /// first fit's rows (the network is moved back to the raw state after each fit, so the
    /// checkpoint reads the state as any other).
    #[arg(long)]
    pub standardize_inputs: bool,
    /// Seed of the training poses, of the initial weights and of the minibatches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// Configuration file (TOML: `[task]`); the defaults without it.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Who labels the states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Expert {
    Teacher,
    Controller,
}

/// What `config.json` records: the sections `capture evaluate` reads (`oac`, `train_task`),
/// the whole DAgger setup and the command line.
#[derive(Serialize)]
struct RunConfig<'a> {
    command: String,
    oac: &'a capture_agent::OacConfig,
    train_task: &'a TaskConfig,
    dagger: &'a DaggerConfig,
    rounds: usize,
}

/// One line of `rounds.jsonl`.
#[derive(Serialize)]
struct RoundLine<'a> {
    #[serde(flatten)]
    report: &'a RoundReport,
    wall_s: f64,
    /// The held-out check after the round: captures per target, of `check_episodes` each.
    check: Option<Vec<(String, usize, usize)>>,
}

pub fn run(args: ImitateArgs) -> anyhow::Result<()> {
    let preset: Preset = args.preset.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut oac = preset.config();
    oac.seed = args.seed;
    if let Some(hidden) = &args.hidden_sizes {
        let [first, second] = hidden[..] else {
            anyhow::bail!("--hidden-sizes takes two widths, such as 256,256");
        };
        oac.hidden_sizes = [first, second];
    }
    oac.validate()?;
    let episodes = LabelledOptions {
        expert_noise: ExpertNoise {
            sigma: args.expert_noise,
            rho: args.expert_noise_rho,
            quiet_m: args.expert_noise_quiet,
        },
        hand_over_m: args.hand_over,
    };
    episodes.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(
        args.rounds > 0 || args.rows_from.is_some(),
        "--rounds 0 needs --rows-from: there would be no rows to fit"
    );
    anyhow::ensure!(
        args.final_lr.is_finite() && args.final_lr >= 0.0,
        "--final-lr {} is not a learning rate (finite and >= 0)",
        args.final_lr
    );
    anyhow::ensure!(
        !args.out.join("rounds.jsonl").exists(),
        "{} already holds a run; choose another --out",
        args.out.display()
    );
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let capture_config = crate::config::CaptureConfig::load(args.config.as_deref())?;
    let mut task = capture_config.task.clone();
    task.action.arm = args.arm_action;
    task.action.residual_scale = 0.0;
    let (planner_kind, planner_weights) = args.planner.resolve(
        capture_config.planner,
        capture_config.planner_weights.clone(),
    );
    let planner = args.planner.build(
        capture_config.planner,
        capture_config.planner_weights.clone(),
    )?;
    let config = DaggerConfig {
        task: task.clone(),
        scenario: args.scenario.clone(),
        planner: planner_kind,
        planner_weights,
        oac: oac.clone(),
        episodes_per_round: args.episodes,
        beta: args.beta,
        updates_per_round: args.updates,
        lr: args.lr,
        batch_size: args.batch_size,
        teacher: args.expert == Expert::Teacher,
        episodes,
        threads: args.threads,
        backend: args.backend,
        standardize_inputs: args.standardize_inputs,
        seed: args.seed,
    };
    std::fs::write(
        args.out.join("config.json"),
        serde_json::to_vec_pretty(&RunConfig {
            command: super::invocation(),
            oac: &oac,
            train_task: &task,
            dagger: &config,
            rounds: args.rounds,
        })?,
    )?;
    let mut dagger = Dagger::new(config, planner.clone())?;
    if let Some(path) = &args.rows_from {
        let rows = dagger.load_rows(path)?;
        tracing::info!(rows, from = %path.display(), "labelled rows loaded");
    }
    let bar = indicatif::ProgressBar::new((args.rounds * args.episodes) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let _logs_above_the_bar = crate::terminal::logs_above(&bar);
    let mut lines = std::fs::File::create(args.out.join("rounds.jsonl"))?;
    let started = Instant::now();
    let held_out = capture_actor::evaluation::HeldOut {
        specs: capture_sim::task::evaluate::scenario_set(&args.check_scenarios, &[])?,
        episodes: args.check_episodes,
        seed: args.check_seed,
    };
    // The held-out check of the policy `blob`: written to `path`, and its captures per
    // scenario returned.
    let check = |blob: Vec<u8>,
                 label: &str,
                 path: &std::path::Path|
     -> anyhow::Result<Vec<(String, usize, usize)>> {
        let evaluation = capture_actor::evaluation::score_weights(
            blob,
            &oac,
            None,
            label,
            &task,
            planner.clone(),
            &held_out,
        )?;
        std::fs::write(path, serde_json::to_vec_pretty(&evaluation)?)?;
        Ok(evaluation
            .targets
            .iter()
            .map(|t| (t.scenario.clone(), t.successes, t.episodes))
            .collect())
    };
    for round in 0..args.rounds {
        let (policy_episodes, policy_captured) = (AtomicUsize::new(0), AtomicUsize::new(0));
        bar.set_message(format!("round {round}"));
        let report = dagger.run_round(&|end| {
            if !end.by_expert {
                policy_episodes.fetch_add(1, Ordering::Relaxed);
                policy_captured.fetch_add(usize::from(end.success), Ordering::Relaxed);
            }
            bar.inc(1);
            bar.set_message(format!(
                "round {round}: the policy captured {}/{}",
                policy_captured.load(Ordering::Relaxed),
                policy_episodes.load(Ordering::Relaxed)
            ));
        })?;
        dagger
            .learner()
            .save(&args.out.join("learner.safetensors"))?;
        let check = if args.check_episodes > 0 {
            bar.set_message(format!("round {round}: held-out check"));
            Some(check(
                dagger.learner().actor_bytes()?,
                &format!("imitate round {round}"),
                &args.out.join(format!("check-round{round}.json")),
            )?)
        } else {
            None
        };
        let line = RoundLine {
            report: &report,
            wall_s: started.elapsed().as_secs_f64(),
            check: check.clone(),
        };
        writeln!(lines, "{}", serde_json::to_string(&line)?)?;
        tracing::info!(
            round,
            policy = format!("{}/{}", report.policy_captured, report.policy_episodes),
            expert = format!("{}/{}", report.expert_captured, report.expert_episodes),
            error_on_new_expert_rows = ?report.error_on_new_expert_rows,
            error_on_new_policy_rows = ?report.error_on_new_policy_rows,
            fit_error = format!("{:.4}", report.fit_error),
            rows = report.rows,
            check = ?check,
            "DAgger round"
        );
    }
    if args.save_rows {
        dagger.save_rows(&args.out.join("rows.safetensors"))?;
    }
    if args.final_updates > 0 {
        bar.set_message(format!(
            "final fit: {} updates, learning rate {} to {}",
            args.final_updates, args.lr, args.final_lr
        ));
        let fit_started = std::time::Instant::now();
        let fit_error = dagger.final_fit(args.final_updates, args.final_lr)?;
        let fit_wall_s = fit_started.elapsed().as_secs_f64();
        let error_after = dagger.error_on_rows()?;
        dagger
            .learner()
            .save(&args.out.join("learner.safetensors"))?;
        let check = if args.check_episodes > 0 {
            bar.set_message("final fit: held-out check");
            Some(check(
                dagger.learner().actor_bytes()?,
                "imitate final fit",
                &args.out.join("check-final.json"),
            )?)
        } else {
            None
        };
        let summary = serde_json::json!({
            "updates": args.final_updates,
            "lr": args.lr,
            "final_lr": args.final_lr,
            "fit_error": fit_error,
            "error_on_rows_after": error_after,
            "total_updates": dagger.updates(),
            "rows": dagger.rows(),
            "rows_from": args.rows_from,
            "check": check,
            "backend": args.backend.name(),
            "standardize_inputs": args.standardize_inputs,
            "fit_wall_s": fit_wall_s,
            "wall_s": started.elapsed().as_secs_f64(),
        });
        std::fs::write(
            args.out.join("final-fit.json"),
            serde_json::to_vec_pretty(&summary)?,
        )?;
        tracing::info!(fit_error, error_after, check = ?check, "final fit");
    }
    bar.finish_and_clear();
    println!(
        "wrote {} (score it with: capture evaluate --checkpoint {} --scenarios {} --episodes 100 --seed 1)",
        args.out.display(),
        args.out.join("learner.safetensors").display(),
        args.check_scenarios
    );
    Ok(())
}
