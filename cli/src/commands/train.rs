//! `capture train`: the README's main job. Replay server, learner, actors and a periodic
//! evaluator run in one process on one machine, talking over real gRPC on 127.0.0.1 through
//! the same service code the separate processes use. The flags resolve to a
//! [`capture_cluster::Training`], whose loop runs the roles; this file draws its progress bar
//! and the plots.

use super::planner::PlannerArgs;
use capture_actor::ActorStatus;
use capture_agent::Preset;
use capture_cluster::train_settings::TrainSettings;
use capture_cluster::{Observer, Recipe, RecipeName, Record};
use capture_learner::{Backend, LearnerStatus};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Run directory: config, metrics (JSONL and CSV), checkpoints, evaluations.
    #[arg(long, default_value = "runs/default")]
    pub out: PathBuf,
    /// Continue the run in `--out` from its checkpoints.
    #[arg(long)]
    pub resume: bool,
    /// Environment steps to collect in total (this invocation stops there).
    #[arg(long, default_value_t = 1_000_000)]
    pub env_steps: u64,
    /// Hyperparameter preset: `paper` (Table 2) or `oac-reference`.
    #[arg(long, default_value = "oac-reference")]
    pub preset: String,
    /// β_UB = δ = 0: plain SAC exploration.
    #[arg(long)]
    pub sac: bool,
    /// Overrides the preset's β_UB (ignored with --sac).
    #[arg(long)]
    pub beta_ub: Option<f64>,
    /// δ of OAC's optimistic shift (ignored with --sac). Overrides the recipe.
    #[arg(long)]
    pub delta: Option<f64>,
    /// Overrides the preset's discount γ (0.99 in both presets).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Overrides the preset's policy learning rate (Adam; 3·10⁻⁴ in `oac-reference`, 0.003 in
    /// `paper`).
    #[arg(long)]
    pub policy_lr: Option<f64>,
    /// Overrides the preset's learning rate of the two critics (Adam; 3·10⁻⁴ in `oac-reference`, 0.003
    /// in `paper`).
    #[arg(long)]
    pub critic_lr: Option<f64>,
    /// Target entropy of the temperature loss. Overrides the recipe.
    #[arg(long, allow_hyphen_values = true)]
    pub target_entropy: Option<f64>,
    /// What the arm part of the action commands: `torque` (the paper's end-to-end torques),
    /// `joint-velocity` or `grasp-twist` (`capture_sim::task::action`). Overrides the recipe
    /// and the config file's `[task.action].arm` (the file's gains stay).
    #[arg(long)]
    pub arm_action: Option<capture_sim::task::action::ArmAction>,
    /// The set of training choices the flags below start from: `standalone` (the policy acts
    /// alone, taught by the scripted controller's labels, demonstrations and roll-ins),
    /// `jump-start` (standalone with roll-ins that hand over earlier as the policy succeeds)
    /// or `residual` (the policy corrects the scripted controller's command). Each flag below
    /// overrides it (`capture_cluster::recipe`).
    #[arg(long, default_value_t = RecipeName::Standalone)]
    pub recipe: RecipeName,
    /// Makes the policy's action a residual on the scripted controller with weight k: the
    /// environment applies clamp(a_scripted + k·a, −1, 1) (`ActionConfig::residual_scale`);
    /// 0 is the policy acting alone. Overrides the recipe and the config file's
    /// `[task.action].residual_scale`.
    #[arg(long)]
    pub residual_scale: Option<f64>,
    /// How the arm part of a residual is bounded (`ActionConfig::residual_bound`): `absolute`,
    /// k·a; or `relative`, k·a times the base's largest arm command (at least 0.1), which can
    /// slow the scripted controller but not stop it. Overrides the recipe.
    #[arg(long)]
    pub residual_bound: Option<capture_sim::task::action::ResidualBound>,
    /// How the policy's output layer starts: `drawn` like the other layers, or a number V:
    /// zero weights and log σ_T = V, so that the untrained deterministic policy acts 0
    /// (`OacConfig::initial_log_std`). Overrides the recipe.
    #[arg(long, allow_hyphen_values = true)]
    pub initial_log_std: Option<InitialLogStd>,
    /// The temperature α the run starts at (`OacConfig::initial_alpha`; 1 in both presets).
    /// A policy that starts as a good controller (`--base-policy`) wants a small one, or the
    /// entropy bonus outweighs the task's reward when the policy starts to learn.
    #[arg(long)]
    pub initial_alpha: Option<f64>,
    /// Updates at the start in which only the critics learn and the policy and α stay
    /// (`OacConfig::critic_burn_in_updates`). Overrides the recipe.
    #[arg(long)]
    pub critic_burn_in_updates: Option<u64>,
    /// Weight λ_a of mean ‖a‖² in the policy loss (`OacConfig::action_penalty`); 0 is
    /// eq. (12) alone. Overrides the recipe.
    #[arg(long)]
    pub action_penalty: Option<f64>,
    /// How many of the `--envs` environments act with the scripted controller instead of the
    /// policy and stream its demonstrations into the replay (`ActorConfig::demonstrators`);
    /// 0 is pure exploration. Their episodes are counted apart. Overrides the recipe.
    #[arg(long)]
    pub demonstrators: Option<usize>,
    /// Whether every training transition carries what the scripted controller would command
    /// in its state (the expert's action â, as in DAgger; `ActorConfig::expert_labels`). The
    /// labels go to the replay beside the transition, never into the observation, and feed
    /// only the behaviour-cloning term of the policy loss (`--bc-weight`). Needs
    /// `--residual-scale 0`. Overrides the recipe.
    #[arg(long)]
    pub expert_labels: Option<bool>,
    /// Which labelled transitions count in the behaviour-cloning term
    /// (`ActorConfig::label_rows`): `all`, the controller's command in the policy's own states
    /// too (DAgger), or `expert`, only the transitions the controller acted in (demonstrators,
    /// roll-ins). Overrides the recipe.
    #[arg(long)]
    pub label_rows: Option<capture_actor::config::LabelRows>,
    /// λ_BC, weight of the behaviour-cloning term λ_BC · q̄ · Σ w (tanh μ − â)² / B in the
    /// policy loss, q̄ = max(1, mean |Q_LB|) (`OacConfig::bc_weight`); 0 turns it off.
    /// Overrides the recipe.
    #[arg(long)]
    pub bc_weight: Option<f64>,
    /// Guided roll-ins: a share (`--roll-in-fraction`) of the policy environments' episodes
    /// begin with the scripted controller acting for a number of decisions drawn uniformly
    /// from 0..=N (with `--roll-in-curriculum-step`, from a band below a horizon that starts at
    /// N), then the policy takes over (`ActorConfig::roll_in_steps`); they are counted apart
    /// (`guided_ends`). 0 turns them off. Overrides the recipe.
    #[arg(long)]
    pub roll_in_steps: Option<usize>,
    /// Share of the policy environments' episodes that begin with a guided roll-in
    /// (`ActorConfig::roll_in_fraction`), in [0, 1]. Overrides the recipe.
    #[arg(long)]
    pub roll_in_fraction: Option<f64>,
    /// Moves the roll-ins' hand-over point back by this many decisions each time the policy
    /// captures in half of the last 12 guided episodes handed over at the present point, or
    /// the controller finished half of the last 12 before handing over
    /// (`ActorConfig::roll_in_curriculum`; `--roll-in-steps` is where it starts); 0 draws the
    /// point uniformly instead. Overrides the recipe.
    #[arg(long)]
    pub roll_in_curriculum_step: Option<usize>,
    /// Environments stepped by the embedded actor.
    #[arg(long, default_value_t = 4)]
    pub envs: usize,
    /// What runs the learner's updates: `fused` (the CPU kernels, fastest on a CPU) or
    /// `candle` (candle's autograd, on CUDA in a build with the `cuda` feature on a machine
    /// with a GPU; `capture_learner::Backend`).
    #[arg(long, default_value = "fused")]
    pub learner_backend: Backend,
    /// What computes the embedded actor's exploratory actions: `fused` (the CPU kernels) or
    /// `candle` (on CUDA in a build with the `cuda` feature on a machine with a GPU).
    #[arg(long, default_value = "fused")]
    pub actor_backend: Backend,
    /// Scenario the actor draws training episodes from: `random`, the held-out evaluations'
    /// distribution, `random-curriculum`, which starts half the episodes on the planned
    /// approach axis (a reverse curriculum), or `facing`, the targets turned with their capture
    /// face towards the hand (`capture env scenarios`).
    #[arg(long, default_value = "random")]
    pub scenario: String,
    /// Gradient steps per environment step (the replay's samples-per-insert ÷ batch size,
    /// ÷ `--action-repeat`).
    #[arg(long, default_value_t = 0.25)]
    pub updates_per_step: f64,
    /// Transitions the replay holds before the policy acts and the learner samples (until
    /// then the actors act uniformly at random). Default: the preset's.
    #[arg(long)]
    pub warmup_steps: Option<usize>,
    /// Evaluate the deterministic policy every this many seconds.
    #[arg(long, default_value_t = 300)]
    pub eval_every_s: u64,
    /// The `--scenarios` set of the periodic evaluations: `all` (`random-<target>`) or
    /// `all-facing` (`facing-<target>`), as `capture evaluate` takes it.
    #[arg(long, default_value = "all")]
    pub eval_scenarios: String,
    /// Held-out episodes per target type in each evaluation.
    #[arg(long, default_value_t = 5)]
    pub eval_episodes: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Serve Prometheus metrics of every role on this host:port (`/metrics`).
    #[arg(long)]
    pub metrics_listen: Option<String>,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// Configuration file (TOML: `[task]` and extra `[[scenarios]]`); the defaults without it.
    /// Training episodes always run with `task.end_on_success = false` (see `TaskConfig`);
    /// the evaluations use the file's task as it is.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Start the learner from this learner blob instead of fresh weights: the
    /// `learner.safetensors` of `capture imitate`, for behaviour cloning followed by RL. It
    /// must have the preset's network sizes. A `--resume` goes on from the run's own
    /// checkpoint and ignores it.
    #[arg(long)]
    pub init_from: Option<PathBuf>,
    /// With `--init-from`: the loaded policy's log σ_T outputs start at this value (zero
    /// weights), its μ_T outputs as loaded. A cloned policy's log σ head was never fitted.
    #[arg(long, allow_hyphen_values = true, requires = "init_from")]
    pub init_log_std: Option<f64>,
    /// With `--init-from`: the temperature α starts at this value instead of the loaded one.
    #[arg(long, requires = "init_from")]
    pub init_alpha: Option<f64>,
    /// Makes the policy's action a residual on this frozen policy checkpoint (a clone of
    /// `capture imitate`, its sizes read from its run's `config.json`): the environments apply
    /// clamp(tanh μ_base + k·a, −1, 1) with k = `--base-scale`, and the replay and the critics
    /// see a. No scripted controller runs; needs `--demonstrators 0`, `--roll-in-steps 0`,
    /// `--label-rows all` and `--residual-scale 0`. With `--expert-labels true` every label
    /// is a residual of 0, so `--bc-weight` holds the pair near its base (as TD3+BC holds a
    /// policy near its data). Pair it with `--initial-log-std V`, so that the untrained
    /// policy acts 0 and the pair starts as the base.
    #[arg(long)]
    pub base_policy: Option<PathBuf>,
    /// k of `--base-policy`, in (0, 2].
    #[arg(long, default_value_t = 0.2, requires = "base_policy")]
    pub base_scale: f64,
    /// Control periods each residual of `--base-policy` is held for (the base acts at every
    /// one): a transition spans one decision, and the learner discounts it by gamma to this
    /// power (`--gamma` stays the discount of one period).
    #[arg(long, default_value_t = 1, requires = "base_policy")]
    pub action_repeat: usize,
}

impl TrainArgs {
    /// The recipe named by `--recipe` with every flag given on the command line applied.
    pub fn resolve_recipe(&self) -> Recipe {
        let base = self.recipe.recipe();
        Recipe {
            arm_action: self.arm_action.unwrap_or(base.arm_action),
            delta: self.delta.unwrap_or(base.delta),
            target_entropy: self.target_entropy.unwrap_or(base.target_entropy),
            residual_scale: self.residual_scale.unwrap_or(base.residual_scale),
            residual_bound: self.residual_bound.unwrap_or(base.residual_bound),
            initial_log_std: self.initial_log_std.map_or(base.initial_log_std, |v| v.0),
            critic_burn_in_updates: self
                .critic_burn_in_updates
                .unwrap_or(base.critic_burn_in_updates),
            action_penalty: self.action_penalty.unwrap_or(base.action_penalty),
            demonstrators: self.demonstrators.unwrap_or(base.demonstrators),
            expert_labels: self.expert_labels.unwrap_or(base.expert_labels),
            label_rows: self.label_rows.unwrap_or(base.label_rows),
            bc_weight: self.bc_weight.unwrap_or(base.bc_weight),
            roll_in_steps: self.roll_in_steps.unwrap_or(base.roll_in_steps),
            roll_in_fraction: self.roll_in_fraction.unwrap_or(base.roll_in_fraction),
            roll_in_curriculum: match self.roll_in_curriculum_step {
                None => base.roll_in_curriculum,
                Some(0) => None,
                Some(step) => Some(capture_actor::hand_over::RollInCurriculum {
                    step,
                    ..base.roll_in_curriculum.unwrap_or_default()
                }),
            },
        }
    }
}

/// `--initial-log-std`: `drawn` (`None`) or log σ_T for a constant policy head.
#[derive(Debug, Clone, Copy)]
pub struct InitialLogStd(pub Option<f64>);

impl std::str::FromStr for InitialLogStd {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "drawn" => Ok(Self(None)),
            number => number.parse::<f64>().map(|v| Self(Some(v))).map_err(|_| {
                format!("`{number}` is neither `drawn` nor a number (log σ_T of the head)")
            }),
        }
    }
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = runtime.block_on(train(args));
    // An evaluation still running on a blocking thread is not waited for.
    runtime.shutdown_background();
    result
}

async fn train(args: TrainArgs) -> anyhow::Result<()> {
    super::roles::install_metrics(
        args.metrics_listen.as_deref(),
        &[
            capture_replay::metrics::describe,
            capture_learner::metrics::describe,
            capture_actor::metrics::describe,
            capture_actor::evaluator::describe_metrics,
        ],
    )?;
    let preset: Preset = args.preset.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let capture_config = crate::config::CaptureConfig::load(args.config.as_deref())?;
    let (planner_kind, planner_weights) = args.planner.resolve(
        capture_config.planner,
        capture_config.planner_weights.clone(),
    );
    // Built once here so that a bad weights file fails before any service starts.
    let planner = args.planner.build(
        capture_config.planner,
        capture_config.planner_weights.clone(),
    )?;
    let recipe = args.resolve_recipe();
    let settings = TrainSettings {
        out: args.out.clone(),
        resume: args.resume,
        env_steps: args.env_steps,
        preset,
        sac: args.sac,
        beta_ub: args.beta_ub,
        gamma: args.gamma,
        policy_lr: args.policy_lr,
        critic_lr: args.critic_lr,
        initial_alpha: args.initial_alpha,
        warmup_steps: args.warmup_steps,
        recipe_name: args.recipe,
        recipe,
        envs: args.envs,
        learner_backend: args.learner_backend,
        actor_backend: args.actor_backend,
        scenario: args.scenario.clone(),
        updates_per_step: args.updates_per_step,
        eval_every: Duration::from_secs(args.eval_every_s),
        eval_scenarios: args.eval_scenarios.clone(),
        eval_episodes: args.eval_episodes,
        seed: args.seed,
        task: capture_config.task,
        planner_kind,
        planner_weights,
        init_from: args.init_from.clone(),
        init_log_std: args.init_log_std,
        init_alpha: args.init_alpha,
        base_policy: args.base_policy.clone(),
        base_scale: args.base_scale,
        action_repeat: args.action_repeat,
    };
    let training = settings.prepare(planner)?;
    let label = settings.label();

    let progress = indicatif::ProgressBar::new(args.env_steps);
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} env steps  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let _logs_above_the_bar = crate::terminal::logs_above(&progress);
    let mut bar = Bar {
        progress: &progress,
        env_steps: args.env_steps,
        curriculum: recipe.roll_in_curriculum.is_some(),
    };
    let interrupt = async {
        // Without a signal handler the run goes on to its budget.
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let outcome = training.run(&mut bar, interrupt).await?;
    // The bar stays where the run stopped (`finish` would fill it to the budget).
    progress.set_position(outcome.last.env_steps.max(progress.position()));
    if outcome.interrupted {
        progress.abandon_with_message(format!(
            "interrupted at {} env steps: continue with --resume",
            outcome.last.env_steps
        ));
    } else {
        progress.abandon_with_message("done");
    }
    let plots = match write_plots(&args.out, label) {
        Ok(plots) => plots,
        Err(error) => {
            eprintln!(
                "capture train: no plots written ({error:#}); the metrics are in metrics.jsonl"
            );
            Vec::new()
        }
    };
    println!(
        "run directory: {} ({})",
        args.out.display(),
        run_contents(&args.out, &plots).join(", ")
    );
    Ok(())
}

/// The progress bar of `capture train`: env steps against the budget, the roles' rates and
/// the training episodes' outcomes; the loop's notes above it.
struct Bar<'a> {
    progress: &'a indicatif::ProgressBar,
    env_steps: u64,
    curriculum: bool,
}

impl Observer for Bar<'_> {
    fn started(&mut self, env_steps: u64) {
        self.progress.set_position(env_steps);
    }

    fn record(&mut self, record: &Record, actor: &ActorStatus, learner: &LearnerStatus) {
        let percent = |rate: Option<f64>| {
            rate.map(|s| format!("{:.0}%", 100.0 * s))
                .unwrap_or_else(|| "-".into())
        };
        self.progress
            .set_position(record.env_steps.min(self.env_steps));
        let mut message = format!(
            "{:.0} upd/s  {:.0} steps/s  return {}  enclose {}  success {}  episodes {} enclosed {} captured {}",
            learner.updates_per_s,
            actor.env_steps_per_s,
            record
                .train_return
                .map(|r| format!("{r:.1}"))
                .unwrap_or_else(|| "-".into()),
            percent(record.train_enclose_rate),
            percent(record.train_success_rate),
            record.episodes,
            record.ends.enclosed,
            record.ends.captured,
        );
        if self.curriculum {
            message += &format!(
                "  hand-over {} (captured {}/{} handed over)",
                actor.roll_in_horizon,
                record.handed_over_ends.captured,
                record.handed_over_ends.episodes()
            );
        }
        self.progress.set_message(message);
    }

    fn note(&mut self, message: &str) {
        self.progress.println(message);
    }
}

/// What the run directory `out` holds, for the closing line: the files every run writes,
/// then the evaluations and plots that exist.
fn run_contents(out: &std::path::Path, plots: &[&str]) -> Vec<String> {
    let mut contents: Vec<String> = [
        "config.json",
        "metrics.jsonl",
        "metrics.csv",
        "checkpoints/",
    ]
    .map(String::from)
    .to_vec();
    let evaluations = std::fs::read_dir(out)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .filter(|entry| {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            name.starts_with("eval-") && name.ends_with(".json")
        })
        .count();
    if evaluations > 0 {
        contents.push(format!("{evaluations} eval-*.json"));
    }
    contents.extend(plots.iter().map(|plot| format!("plots/{plot}")));
    contents
}

/// Plots training return and success rate against environment steps into `plots/`; returns
/// the files written. A plot with no point yet (no training episode has finished) is not
/// drawn, and the run says so.
fn write_plots(out: &std::path::Path, algo: &str) -> anyhow::Result<Vec<&'static str>> {
    use capture_report::{learning::Curve, learning_plot, plot};
    plot::load_font(std::path::Path::new(
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    ))?;
    let text = std::fs::read_to_string(out.join("metrics.jsonl"))?;
    let records: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let series = |key: &str| -> Vec<(f64, f64, f64, f64, f64)> {
        records
            .iter()
            .filter_map(|r| {
                let x = r.get("env_steps")?.as_f64()?;
                let y = r.get(key)?.as_f64()?;
                Some((x, y, 0.0, y, y))
            })
            .collect()
    };
    let mut written = Vec::new();
    for (key, file, title, y) in [
        (
            "train_return",
            "return.png",
            "training episode return",
            "mean return of finished episodes",
        ),
        (
            "train_success_rate",
            "success.png",
            "training success rate",
            "share of episodes captured",
        ),
    ] {
        let curve = Curve {
            algo: algo.into(),
            seeds: vec!["run".into()],
            points: series(key),
            final_success_rate: None,
            per_seed: Vec::new(),
        };
        if curve.points.is_empty() {
            eprintln!("capture train: no plots/{file}: no training episode has finished yet");
            continue;
        }
        std::fs::create_dir_all(out.join("plots"))?;
        learning_plot::draw_titled(&out.join("plots").join(file), title, y, &[curve])?;
        written.push(file);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::InitialLogStd;

    #[test]
    fn initial_log_std_reads_drawn_or_a_number() {
        assert_eq!("drawn".parse::<InitialLogStd>().map(|v| v.0), Ok(None));
        assert_eq!("-1".parse::<InitialLogStd>().map(|v| v.0), Ok(Some(-1.0)));
        let error = "wide".parse::<InitialLogStd>().expect_err("not a number");
        assert!(error.contains("drawn"), "{error}");
    }
}
