//! `capture experiment learn`: one process trains one algorithm on one task, seed after seed.
//!
//! Per seed: K environments; uniformly random actions for the warm-up steps, then the
//! exploration policy (OAC's optimistic shift, or plain SAC sampling when β_UB = δ = 0) from a
//! [`FusedActor`] refreshed from the learner every `--refresh-every` updates; a local replay
//! ring; one learner update (fused or candle, `--learner-backend`) per environment step once the
//! warm-up is over (UTD 1).
//! Terminations mask the bootstrap, truncations do not (`next_obs` is the true final
//! observation either way). With `--demonstrators N`, the first N environments act with the
//! task's scripted expert from the first step on (`Environment::demonstration`), and their
//! transitions go into the same replay: learning from demonstrations, as the distributed
//! actors' `demonstrators` do. Every `--eval-every` steps, deterministic episodes tanh(μ) on fixed
//! evaluation seeds; the learner of the best one so far is kept in `best.safetensors` (its line
//! says `"best":true`), the final one in `learner.safetensors`. Every line of `metrics.jsonl`
//! is flushed as it is written.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use capture_agent::{Actor, Batch, Dims, FusedActor, OacConfig};
use capture_learner::engine::Engine;
use capture_sim::control::{ApproachEnv, Environment, Reacher, ReacherConfig};
use capture_sim::task::config::CorridorMeasure;
use capture_sim::task::{TaskConfig, scenario};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use super::replay::Replay;
use super::{Algo, Task};

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Which task.
    #[arg(long, value_enum)]
    pub task: Task,
    /// OAC, or SAC (the same learner with β_UB = δ = 0).
    #[arg(long, value_enum)]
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
    #[arg(long, value_enum, default_value_t = FingerContact::End)]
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
    anyhow::ensure!(
        args.envs > 0 && args.steps > 0,
        "--envs and --steps must be positive"
    );
    anyhow::ensure!(
        args.demonstrators < args.envs,
        "--demonstrators ({}) must be fewer than --envs ({}): some environments must explore",
        args.demonstrators,
        args.envs
    );
    anyhow::ensure!(
        (args.action_repeat == 1
            && args.progress_reward == 0.0
            && args.corridor == CorridorMeasure::Goal
            && args.finger_contact == FingerContact::End)
            || matches!(args.task, Task::Approach),
        "--action-repeat, --progress-reward, --corridor and --finger-contact apply to the approach task only"
    );
    for &seed in &args.seeds {
        let dir = args
            .out
            .join(args.task.name())
            .join(args.label.as_deref().unwrap_or(args.algo.name()))
            .join(format!("seed{seed}"));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        train_seed(&args, seed, &dir).with_context(|| format!("seed {seed}"))?;
    }
    Ok(())
}

/// What a finger touching the target during the approach does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FingerContact {
    /// Ends the episode (a termination).
    End,
    /// Costs the contact penalty on that control step; the episode goes on.
    Penalty,
}

/// The hyperparameters: the `oac-reference` preset, SAC with the shift off, the task's warm-up.
fn agent_config(args: &LearnArgs, seed: u64) -> OacConfig {
    let mut cfg = OacConfig::oac_reference();
    cfg.seed = seed;
    cfg.warmup_steps = args.warmup.unwrap_or(match args.task {
        Task::Reacher => 1000,
        Task::Approach => cfg.warmup_steps,
    });
    cfg.buffer_capacity = cfg.buffer_capacity.min(args.steps.max(cfg.batch_size));
    if let Some(gamma) = args.gamma {
        cfg.gamma = gamma;
    }
    if let Some(target) = args.target_entropy {
        cfg.target_entropy = Some(target);
    }
    match args.algo {
        Algo::Sac => (cfg.beta_ub, cfg.delta) = (0.0, 0.0),
        Algo::Oac => {
            cfg.beta_ub = args.beta_ub.unwrap_or(cfg.beta_ub);
            cfg.delta = args.delta.unwrap_or(cfg.delta);
        }
    }
    cfg
}

fn make_env(args: &LearnArgs) -> anyhow::Result<Box<dyn Environment>> {
    Ok(match args.task {
        Task::Reacher => Box::new(Reacher::new(ReacherConfig::default())?),
        Task::Approach => {
            let mut config = TaskConfig {
                time_limit_s: args.approach_time_limit_s,
                ..TaskConfig::default()
            };
            config.action.arm = args.arm_action;
            config.reward.corridor_measure = args.corridor;
            config.stage.end_on_finger_contact_in_approach =
                args.finger_contact == FingerContact::End;
            Box::new(
                ApproachEnv::new(config, scenario::find(&args.scenario, &[])?)?
                    .with_action_repeat(args.action_repeat)?
                    .with_progress_reward(args.progress_reward)?,
            )
        }
    })
}

/// Seed of training episode `episode` of environment `index` (evaluation uses its own range).
fn episode_seed(seed: u64, index: usize, episode: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((index as u64) << 40) ^ episode
}

/// Evaluation episode seeds: the same for every evaluation and every training seed.
const EVAL_SEED_BASE: u64 = 1 << 62;

/// Writes one JSON object per line, flushed at once.
struct Metrics(File);

impl Metrics {
    fn write(&mut self, value: serde_json::Value) -> anyhow::Result<()> {
        writeln!(self.0, "{value}")?;
        self.0.flush()?;
        Ok(())
    }
}

/// Sums of update metrics between two evaluations.
#[derive(Debug, Default)]
struct UpdateTotals {
    count: u64,
    critic_loss: f64,
    policy_loss: f64,
    alpha: f64,
    entropy: f64,
    mean_q: f64,
}

impl UpdateTotals {
    fn mean(&self, total: f64) -> Option<f64> {
        (self.count > 0).then(|| total / self.count as f64)
    }
}

fn train_seed(args: &LearnArgs, seed: u64, dir: &Path) -> anyhow::Result<()> {
    let cfg = agent_config(args, seed);
    let mut envs = (0..args.envs)
        .map(|_| make_env(args))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut eval_env = make_env(args)?;
    let dims = Dims {
        obs_dim: envs[0].obs_dim(),
        act_dim: envs[0].act_dim(),
    };
    let eval_every = args.eval_every.unwrap_or(match args.task {
        Task::Reacher => 1000,
        Task::Approach => 2000,
    });
    let eval_episodes = args.eval_episodes.unwrap_or(match args.task {
        Task::Reacher => 10,
        Task::Approach => 1,
    });
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string_pretty(&json!({
            "task": args.task.name(), "algo": args.algo.name(), "label": args.label,
            "seed": seed,
            "steps": args.steps, "envs": args.envs, "eval_every": eval_every,
            "eval_episodes": eval_episodes, "refresh_every": args.refresh_every,
            "threads": args.threads, "learner_backend": args.learner_backend,
            "scenario": args.scenario,
            "approach_time_limit_s": args.approach_time_limit_s,
            "arm_action": args.arm_action, "action_repeat": args.action_repeat,
            "progress_reward": args.progress_reward, "corridor": args.corridor,
            "finger_contact": args.finger_contact, "demonstrators": args.demonstrators,
            "agent": cfg,
        }))?,
    )?;
    let mut metrics = Metrics(File::create(dir.join("metrics.jsonl"))?);
    let mut learner = Engine::new(args.learner_backend, &cfg, dims)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0FAC_7105);
    let mut refreshes = 0u64;
    let mut actor = FusedActor::from_bytes(&learner.actor_bytes()?, &cfg, dims, seed)?;
    let mut replay = Replay::new(dims, cfg.buffer_capacity);
    let mut batch = Batch::default();
    let mut totals = UpdateTotals::default();
    let start = Instant::now();

    let k = envs.len();
    let mut episodes = vec![0u64; k];
    let mut returns = vec![0.0f64; k];
    let mut lengths = vec![0usize; k];
    let mut obs = Vec::with_capacity(k * dims.obs_dim);
    for (index, env) in envs.iter_mut().enumerate() {
        obs.extend(env.reset(episode_seed(seed, index, 0))?);
        if index < args.demonstrators {
            anyhow::ensure!(
                env.demonstration().is_some(),
                "the {} task has no scripted expert for --demonstrators",
                args.task.name()
            );
        }
    }
    let mut env_steps = 0usize;
    let mut next_eval = 0usize;
    let mut best = Best::new(dir);
    while env_steps < args.steps {
        if env_steps >= next_eval {
            let eval = evaluate(eval_env.as_mut(), &learner, &cfg, dims, eval_episodes)?;
            let is_best = best.offer(eval.mean_return, &learner)?;
            metrics.write(eval_line(
                &eval, env_steps, &learner, &totals, &start, false, is_best,
            ))?;
            totals = UpdateTotals::default();
            next_eval += eval_every;
        }
        let mut actions = if env_steps < cfg.warmup_steps {
            (0..k * dims.act_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect()
        } else {
            actor.explore(&obs)?
        };
        for (index, env) in envs.iter_mut().enumerate().take(args.demonstrators) {
            let demonstration = env
                .demonstration()
                .context("the scripted expert gave no action")?;
            actions[index * dims.act_dim..(index + 1) * dims.act_dim]
                .copy_from_slice(&demonstration);
        }
        for (index, env) in envs.iter_mut().enumerate() {
            let (o, a) = (index * dims.obs_dim, index * dims.act_dim);
            let action = &actions[a..a + dims.act_dim];
            let t = env.step(action)?;
            replay.push(
                &obs[o..o + dims.obs_dim],
                action,
                t.reward as f32,
                &t.observation,
                t.terminated,
            );
            returns[index] += t.reward;
            lengths[index] += 1;
            env_steps += 1;
            let next = if t.done() {
                let kind = if index < args.demonstrators {
                    "demonstration"
                } else {
                    "episode"
                };
                metrics.write(json!({
                    "kind": kind, "env_steps": env_steps, "episode_return": returns[index],
                    "episode_length": lengths[index], "success": t.success,
                    "terminated": t.terminated, "wall_s": start.elapsed().as_secs_f64(),
                }))?;
                episodes[index] += 1;
                (returns[index], lengths[index]) = (0.0, 0);
                env.reset(episode_seed(seed, index, episodes[index]))?
            } else {
                t.observation
            };
            obs[o..o + dims.obs_dim].copy_from_slice(&next);
        }
        if env_steps >= cfg.warmup_steps && replay.len() >= cfg.batch_size {
            for _ in 0..k {
                replay.sample_into(&mut rng, cfg.batch_size, &mut batch);
                let m = learner.update(&batch)?;
                totals.count += 1;
                totals.critic_loss += m.critic_loss;
                totals.policy_loss += m.policy_loss;
                totals.alpha += m.alpha;
                totals.entropy += m.entropy;
                totals.mean_q += m.mean_q;
                if learner.updates().is_multiple_of(args.refresh_every.max(1)) {
                    refreshes += 1;
                    let noise_seed = seed ^ refreshes.wrapping_mul(0xA24B_AED4_963E_E407);
                    actor =
                        FusedActor::from_bytes(&learner.actor_bytes()?, &cfg, dims, noise_seed)?;
                }
            }
        }
    }
    let eval = evaluate(eval_env.as_mut(), &learner, &cfg, dims, eval_episodes)?;
    let is_best = best.offer(eval.mean_return, &learner)?;
    metrics.write(eval_line(
        &eval, env_steps, &learner, &totals, &start, true, is_best,
    ))?;
    learner.save(&dir.join("learner.safetensors"))?;
    tracing::info!(
        task = args.task.name(),
        algo = args.algo.name(),
        seed,
        env_steps,
        eval_return = eval.mean_return,
        wall_s = start.elapsed().as_secs_f64(),
        "seed finished"
    );
    Ok(())
}

/// The learner of the best evaluation so far, kept in `best.safetensors`: the evaluation return
/// of a policy near a goal can swing from one evaluation to the next, so the final learner is
/// not always the one to keep.
struct Best {
    path: PathBuf,
    return_: f64,
}

impl Best {
    fn new(dir: &Path) -> Self {
        Self {
            path: dir.join("best.safetensors"),
            return_: f64::NEG_INFINITY,
        }
    }

    /// Saves `learner` when `eval_return` beats every earlier one; says whether it did.
    fn offer(&mut self, eval_return: f64, learner: &Engine) -> anyhow::Result<bool> {
        // False for NaN too: a non-finite return is never kept.
        let better = eval_return > self.return_;
        if !better {
            return Ok(false);
        }
        learner
            .save(&self.path)
            .with_context(|| format!("writing {}", self.path.display()))?;
        self.return_ = eval_return;
        Ok(true)
    }
}

/// The metrics line of an evaluation, with the update metrics averaged since the last one.
fn eval_line(
    eval: &Evaluation,
    env_steps: usize,
    learner: &Engine,
    totals: &UpdateTotals,
    start: &Instant,
    last: bool,
    best: bool,
) -> serde_json::Value {
    json!({
        "kind": "eval", "env_steps": env_steps, "updates": learner.updates(),
        "eval_return": eval.mean_return, "eval_success_rate": eval.success_rate,
        "eval_length": eval.mean_length,
        "eval_end_d_p_m": eval.end_errors.map(|e| e.0),
        "eval_end_o_p_rad": eval.end_errors.map(|e| e.1),
        "critic_loss": totals.mean(totals.critic_loss),
        "policy_loss": totals.mean(totals.policy_loss),
        "alpha": totals.mean(totals.alpha).or(learner.alpha().ok()),
        "entropy": totals.mean(totals.entropy), "mean_q": totals.mean(totals.mean_q),
        "wall_s": start.elapsed().as_secs_f64(), "final": last, "best": best,
    })
}

/// What one evaluation measured.
#[derive(Debug)]
struct Evaluation {
    mean_return: f64,
    mean_length: f64,
    /// Fraction of successful episodes, for tasks with a goal.
    success_rate: Option<f64>,
    /// Mean (position, attitude) error from the goal pose where the episodes ended, for tasks
    /// with one.
    end_errors: Option<(f64, f64)>,
}

/// Deterministic episodes tanh(μ_T) of the learner's current policy on fixed seeds.
fn evaluate(
    env: &mut dyn Environment,
    learner: &Engine,
    cfg: &OacConfig,
    dims: Dims,
    episodes: usize,
) -> anyhow::Result<Evaluation> {
    let actor = Actor::from_bytes(
        learner.actor_bytes()?,
        cfg,
        dims,
        &candle_core::Device::Cpu,
        0,
    )?;
    let (mut total, mut steps, mut successes, mut has_goal) = (0.0, 0usize, 0usize, false);
    let mut end_errors: Option<(f64, f64)> = None;
    for episode in 0..episodes {
        let mut obs = env.reset(EVAL_SEED_BASE + episode as u64)?;
        loop {
            let t = env.step(&actor.deterministic(&obs)?)?;
            total += t.reward;
            steps += 1;
            if t.done() {
                has_goal |= t.success.is_some();
                successes += usize::from(t.success == Some(true));
                if let Some((d, o)) = env.goal_errors(&t.observation) {
                    let sum = end_errors.unwrap_or_default();
                    end_errors = Some((sum.0 + d, sum.1 + o));
                }
                break;
            }
            obs = t.observation;
        }
    }
    let n = episodes.max(1) as f64;
    Ok(Evaluation {
        mean_return: total / n,
        mean_length: steps as f64 / n,
        success_rate: has_goal.then(|| successes as f64 / n),
        end_errors: end_errors.map(|(d, o)| (d / n, o / n)),
    })
}
