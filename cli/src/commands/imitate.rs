//! `capture imitate`: behaviour cloning of the scripted controller in DAgger rounds, with a
//! held-out check after each round (`capture_actor::imitation` runs it and writes the run
//! directory; this file holds the flags and the progress bar).

use capture_actor::dagger::DaggerConfig;
use capture_actor::evaluation::HeldOut;
use capture_actor::imitation::{Imitation, Progress};
use capture_agent::Preset;
use capture_sim::task::labelled::{ExpertNoise, LabelledOptions};
use clap::Args;
use std::path::PathBuf;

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
    let imitation = Imitation {
        config: DaggerConfig {
            task,
            scenario: args.scenario.clone(),
            planner: planner_kind,
            planner_weights,
            oac,
            episodes_per_round: args.episodes,
            beta: args.beta,
            updates_per_round: args.updates,
            lr: args.lr,
            batch_size: args.batch_size,
            teacher: args.expert == Expert::Teacher,
            episodes: LabelledOptions {
                expert_noise: ExpertNoise {
                    sigma: args.expert_noise,
                    rho: args.expert_noise_rho,
                    quiet_m: args.expert_noise_quiet,
                },
                hand_over_m: args.hand_over,
            },
            threads: args.threads,
            backend: args.backend,
            standardize_inputs: args.standardize_inputs,
            seed: args.seed,
        },
        rounds: args.rounds,
        rows_from: args.rows_from.clone(),
        save_rows: args.save_rows,
        final_updates: args.final_updates,
        final_lr: args.final_lr,
        check: HeldOut::of_set(&args.check_scenarios, args.check_episodes, args.check_seed)?,
        out: args.out.clone(),
        command: super::invocation(),
    };
    imitation.validate()?;
    let bar = indicatif::ProgressBar::new((args.rounds * args.episodes) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} episodes  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let _logs_above_the_bar = crate::terminal::logs_above(&bar);
    // The policy's own episodes of the present round: (ended, captured).
    let round_episodes = std::sync::Mutex::new((usize::MAX, 0usize, 0usize));
    let weights = imitation.run(planner, &|progress| match progress {
        Progress::Episode { round, end } => {
            let Ok(mut counts) = round_episodes.lock() else {
                return;
            };
            if counts.0 != round {
                *counts = (round, 0, 0);
            }
            if !end.by_expert {
                counts.1 += 1;
                counts.2 += usize::from(end.success);
            }
            bar.inc(1);
            bar.set_message(format!(
                "round {round}: the policy captured {}/{}",
                counts.2, counts.1
            ));
        }
        Progress::Round { report, check } => tracing::info!(
            round = report.round,
            policy = format!("{}/{}", report.policy_captured, report.policy_episodes),
            expert = format!("{}/{}", report.expert_captured, report.expert_episodes),
            error_on_new_expert_rows = ?report.error_on_new_expert_rows,
            error_on_new_policy_rows = ?report.error_on_new_policy_rows,
            fit_error = format!("{:.4}", report.fit_error),
            rows = report.rows,
            check = ?check,
            "DAgger round"
        ),
        Progress::Stage(stage) => bar.set_message(stage),
        Progress::FinalFit {
            fit_error,
            error_after,
        } => tracing::info!(fit_error, error_after, "final fit"),
    })?;
    bar.finish_and_clear();
    println!(
        "wrote {} (score it with: capture evaluate --checkpoint {} --scenarios {} --episodes 100 --seed 1)",
        args.out.display(),
        weights.display(),
        args.check_scenarios
    );
    Ok(())
}
