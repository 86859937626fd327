//! Single-process off-policy training of OAC or SAC on a small task, seed after seed:
//! `capture experiment learn`, the learning-curve suite beside the capture service.
//!
//! Per seed: K environments ([`capture_sim::control::Environment`]: the two-link reacher or
//! the capture task's approach stage); uniformly random actions for the warm-up steps, then the
//! exploration policy (OAC's optimistic shift, or plain SAC sampling when β_UB = δ = 0) from a
//! [`FusedActor`] refreshed from the learner every `refresh_every` updates; the replay
//! server's own [`RingBuffer`], in this process; one learner update (fused or candle, the
//! learner role's [`Engine`]) per environment step once the warm-up is over (UTD 1). The
//! environments and the updates take turns on one thread, so a seed's run is reproducible.
//! Terminations mask the bootstrap, truncations do not (`next_obs` is the true final
//! observation either way). With `demonstrators` N, the first N environments act with the
//! task's scripted expert from the first step on (`Environment::demonstration`), and their
//! transitions go into the same replay: learning from demonstrations, as the distributed
//! actors' `demonstrators` do. Every `eval_every` steps, deterministic episodes tanh(μ) on fixed
//! evaluation seeds; the learner of the best one so far is kept in `best.safetensors` (its line
//! says `"best":true`), the final one in `learner.safetensors`. Every line of `metrics.jsonl`
//! is flushed as it is written.
//!
//! This loop is not yet the one of [`crate::training`]: its actors step the capture task only.

use std::path::{Path, PathBuf};

use capture_sim::task::action::ArmAction;
use capture_sim::task::config::CorridorMeasure;
use serde::Serialize;

use crate::error::ClusterError;

mod evaluation;
mod seed;

type Result<T> = std::result::Result<T, ClusterError>;

/// The experiment tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// The two-link planar reacher (50-step episodes).
    Reacher,
    /// The capture task's approach stage (terminates with success at the switch to enclose).
    Approach,
}

impl Task {
    /// The directory name.
    pub fn name(self) -> &'static str {
        match self {
            Task::Reacher => "reacher",
            Task::Approach => "approach",
        }
    }
}

/// The algorithms compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Optimistic Actor-Critic with the preset's β_UB and δ.
    Oac,
    /// Soft Actor-Critic: the same learner with β_UB = δ = 0 (no exploration shift).
    Sac,
}

impl Algo {
    /// The directory name.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Oac => "oac",
            Algo::Sac => "sac",
        }
    }
}

/// What a finger touching the target during the approach does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FingerContact {
    /// Ends the episode (a termination).
    End,
    /// Costs the contact penalty on that control step; the episode goes on.
    Penalty,
}

impl std::str::FromStr for FingerContact {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "end" => Ok(Self::End),
            "penalty" => Ok(Self::Penalty),
            other => Err(format!(
                "unknown finger contact `{other}`: use end or penalty"
            )),
        }
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "reacher" => Ok(Self::Reacher),
            "approach" => Ok(Self::Approach),
            other => Err(format!("unknown task `{other}`: use reacher or approach")),
        }
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "oac" => Ok(Self::Oac),
            "sac" => Ok(Self::Sac),
            other => Err(format!("unknown algorithm `{other}`: use oac or sac")),
        }
    }
}

/// The approach task's settings (ignored by the reacher).
#[derive(Debug, Clone, Serialize)]
pub struct ApproachOptions {
    /// The scenario.
    pub scenario: String,
    /// The episode's time limit, s.
    pub time_limit_s: f64,
    /// What the arm part of the action commands.
    pub arm_action: ArmAction,
    /// Control periods each action is held for (1: every period is a decision).
    pub action_repeat: usize,
    /// Weight w of the progress term w·(e(s) − e(s′)) (0: the capture task's reward alone).
    pub progress_reward: f64,
    /// What the corridor distance d_c measures.
    pub corridor: CorridorMeasure,
    /// What a finger touching the target does.
    pub finger_contact: FingerContact,
}

/// One experiment: a task, an algorithm and its settings, run for each of `seeds`.
#[derive(Debug, Clone)]
pub struct Experiment {
    pub task: Task,
    pub algo: Algo,
    pub seeds: Vec<u64>,
    /// Environment steps per seed (all K environments together).
    pub steps: usize,
    /// Output directory; each seed writes `out/<task>/<label>/seed<k>/`.
    pub out: PathBuf,
    /// Random-action steps before the first update (default: 1000 for the reacher, the
    /// preset's for the approach).
    pub warmup: Option<usize>,
    /// K: environments stepped side by side.
    pub envs: usize,
    /// How many of the K environments act with the task's scripted expert (fewer than K).
    pub demonstrators: usize,
    /// Environment steps between evaluations (default: 1000 reacher, 2000 approach).
    pub eval_every: Option<usize>,
    /// Deterministic episodes per evaluation (default: 10 reacher, 1 approach).
    pub eval_episodes: Option<usize>,
    /// Updates between refreshes of the exploration actor from the learner.
    pub refresh_every: u64,
    /// Threads for the learner's matrix products (recorded; the caller sets them).
    pub threads: usize,
    /// What runs the updates.
    pub learner_backend: capture_learner::config::Backend,
    /// Overrides of the preset's β_UB and δ (OAC only; SAC keeps 0).
    pub beta_ub: Option<f64>,
    pub delta: Option<f64>,
    /// Directory name of this variant under `out/<task>/` (default: the algorithm's name).
    pub label: Option<String>,
    pub approach: ApproachOptions,
    /// Overrides the preset's discount γ (per decision).
    pub gamma: Option<f64>,
    /// Target entropy of the temperature loss (default −|A|).
    pub target_entropy: Option<f64>,
}

impl Experiment {
    /// Checks the settings, then trains every seed in turn.
    pub fn run(&self) -> Result<()> {
        let refuse = |message: String| Err(ClusterError::Run(message));
        if self.envs == 0 || self.steps == 0 {
            return refuse("envs and steps must be positive".into());
        }
        if self.demonstrators >= self.envs {
            return refuse(format!(
                "demonstrators ({}) must be fewer than envs ({}): some environments must explore",
                self.demonstrators, self.envs
            ));
        }
        let a = &self.approach;
        let approach_only = a.action_repeat != 1
            || a.progress_reward != 0.0
            || a.corridor != CorridorMeasure::Goal
            || a.finger_contact != FingerContact::End;
        if approach_only && self.task != Task::Approach {
            return refuse(
                "the action repeat, progress reward, corridor and finger contact apply to the \
                 approach task only"
                    .into(),
            );
        }
        for &seed in &self.seeds {
            let dir = self
                .out
                .join(self.task.name())
                .join(self.label.as_deref().unwrap_or(self.algo.name()))
                .join(format!("seed{seed}"));
            std::fs::create_dir_all(&dir).map_err(|e| io_error(&dir, e))?;
            seed::train_seed(self, seed, &dir)
                .map_err(|e| ClusterError::Run(format!("seed {seed}: {e}")))?;
        }
        Ok(())
    }
}

fn io_error(path: &Path, error: impl std::fmt::Display) -> ClusterError {
    ClusterError::Run(format!("{}: {error}", path.display()))
}
