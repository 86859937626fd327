//! `capture experiment learn`: one process trains one algorithm on one task, seed after seed
//! ([`capture_cluster::experiment`] holds the loop).

use std::path::PathBuf;

use capture_cluster::experiment::{Algo, ApproachOptions, Experiment, FingerContact, Task};
use capture_sim::task::config::CorridorMeasure;
use clap::Args;

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Which task: `reacher` (the two-link planar reacher, 50-step episodes) or `approach`
    /// (the capture task's approach stage, a success at the switch to enclosing).
    #[arg(long)]
    pub task: Task,
    /// `oac`, or `sac` (the same learner with β_UB = δ = 0).
    #[arg(long)]
    pub algo: Algo,
    /// Seeds, comma-separated; run one after another.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub seeds: Vec<u64>,
    /// Environment steps per seed (all K environments together).
    #[arg(long)]
    pub steps: usize,
    /// Output directory; each seed writes DIR/<task>/<algo>/seed<k>/.
    #[arg(long)]
    pub out: PathBuf,
    /// Random-action steps before the first update (default: 1000 for the reacher, the
    /// preset's 10 000 for the approach).
    #[arg(long)]
    pub warmup: Option<usize>,
    /// K: environments stepped side by side.
    #[arg(long, default_value_t = 1)]
    pub envs: usize,
    /// How many of the K environments (the first ones) act with the task's scripted expert
    /// and stream its demonstrations into the replay; fewer than K, so that some explore.
    /// Their episodes are `"kind":"demonstration"` lines. 0: none.
    #[arg(long, default_value_t = 0)]
    pub demonstrators: usize,
    /// Environment steps between evaluations (default: 1000 reacher, 2000 approach).
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Deterministic episodes per evaluation (default: 10 reacher, 1 approach — its
    /// scenario is fixed, so one episode is the policy's whole answer).
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Updates between refreshes of the exploration actor from the learner.
    #[arg(long, default_value_t = 50)]
    pub refresh_every: u64,
    /// Threads for the learner's matrix products.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// What runs the updates: `fused` (hand-written CPU kernels) or `candle` (candle's
    /// autograd, on CUDA when built with the `cuda` feature and a GPU is present).
    #[arg(long, default_value = "fused")]
    pub learner_backend: capture_learner::config::Backend,
    /// Overrides the preset's β_UB (OAC only; SAC keeps 0).
    #[arg(long)]
    pub beta_ub: Option<f64>,
    /// Overrides the preset's δ (OAC only; SAC keeps 0).
    #[arg(long)]
    pub delta: Option<f64>,
    /// Directory name of this variant under DIR/<task>/ (default: the algorithm's name).
    #[arg(long)]
    pub label: Option<String>,
    /// Approach: the scenario.
    #[arg(long, default_value = "fig11")]
    pub scenario: String,
    /// Approach: the episode's time limit, s (the scripted controller needs about 12 s).
    #[arg(long, default_value_t = 20.0)]
    pub approach_time_limit_s: f64,
    /// Approach: what the arm part of the action commands (`torque`, `joint-velocity`,
    /// `grasp-twist`; `capture_sim::task::action`).
    #[arg(long, default_value = "torque")]
    pub arm_action: capture_sim::task::action::ArmAction,
    /// Approach: control periods each action is held for (frame skip; 1 = every 50 ms period
    /// is a decision). Env steps, warm-up and evaluation spacing count decisions.
    #[arg(long, default_value_t = 1)]
    pub action_repeat: usize,
    /// Approach: weight w of the progress term w·(e(s) − e(s′)), e = d_c + o_p
    /// (`capture_sim::control::approach`; 0 = the reward of the capture task alone).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub progress_reward: f64,
    /// Approach: what the corridor distance d_c measures, `goal` (|x_b − G|, with a ridge just
    /// before the final entry) or `path` (|x_b − G| + |G − P|, falling all the way to P);
    /// `capture_sim::task::config::CorridorMeasure`.
    #[arg(long, default_value = "goal")]
    pub corridor: CorridorMeasure,
    /// Approach: what a finger touching the target does, `end` the episode (a termination, as
    /// in the capture task) or only cost `reward.approach_contact_penalty` on that step.
    #[arg(long, default_value = "end")]
    pub finger_contact: FingerContact,
    /// Overrides the preset's discount γ (per decision).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Target entropy of the temperature loss (default −|A|).
    #[arg(long, allow_hyphen_values = true)]
    pub target_entropy: Option<f64>,
}

pub fn run(args: LearnArgs) -> anyhow::Result<()> {
    crate::commands::set_compute_threads(args.threads)?;
    let experiment = Experiment {
        task: args.task,
        algo: args.algo,
        seeds: args.seeds,
        steps: args.steps,
        out: args.out,
        warmup: args.warmup,
        envs: args.envs,
        demonstrators: args.demonstrators,
        eval_every: args.eval_every,
        eval_episodes: args.eval_episodes,
        refresh_every: args.refresh_every,
        threads: args.threads,
        learner_backend: args.learner_backend,
        beta_ub: args.beta_ub,
        delta: args.delta,
        label: args.label,
        approach: ApproachOptions {
            scenario: args.scenario,
            time_limit_s: args.approach_time_limit_s,
            arm_action: args.arm_action,
            action_repeat: args.action_repeat,
            progress_reward: args.progress_reward,
            corridor: args.corridor,
            finger_contact: args.finger_contact,
        },
        gamma: args.gamma,
        target_entropy: args.target_entropy,
    };
    Ok(experiment.run()?)
}
