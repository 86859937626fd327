//! An experiment's evaluations: deterministic episodes on fixed seeds, their metrics line, and
//! the best learner so far.

use std::path::{Path, PathBuf};
use std::time::Instant;

use capture_agent::{Actor, Dims, OacConfig};
use capture_learner::engine::Engine;
use capture_sim::control::Environment;
use serde_json::json;

use super::Result;

/// Evaluation episode seeds: the same for every evaluation and every training seed.
const EVAL_SEED_BASE: u64 = 1 << 62;

/// Sums of update metrics between two evaluations.
#[derive(Debug, Default)]
pub(super) struct UpdateTotals {
    pub count: u64,
    pub critic_loss: f64,
    pub policy_loss: f64,
    pub alpha: f64,
    pub entropy: f64,
    pub mean_q: f64,
}

impl UpdateTotals {
    fn mean(&self, total: f64) -> Option<f64> {
        (self.count > 0).then(|| total / self.count as f64)
    }
}

/// The learner of the best evaluation so far, kept in `best.safetensors`: the evaluation return
/// of a policy near a goal can swing from one evaluation to the next, so the final learner is
/// not always the one to keep.
pub(super) struct Best {
    path: PathBuf,
    return_: f64,
}

impl Best {
    pub(super) fn new(dir: &Path) -> Self {
        Self {
            path: dir.join("best.safetensors"),
            return_: f64::NEG_INFINITY,
        }
    }

    /// Saves `learner` when `eval_return` beats every earlier one; says whether it did.
    pub(super) fn offer(&mut self, eval_return: f64, learner: &Engine) -> Result<bool> {
        // False for NaN too: a non-finite return is never kept.
        let better = eval_return > self.return_;
        if !better {
            return Ok(false);
        }
        learner.save(&self.path)?;
        self.return_ = eval_return;
        Ok(true)
    }
}

/// The metrics line of an evaluation, with the update metrics averaged since the last one.
pub(super) fn eval_line(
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
pub(super) struct Evaluation {
    pub mean_return: f64,
    mean_length: f64,
    /// Fraction of successful episodes, for tasks with a goal.
    success_rate: Option<f64>,
    /// Mean (position, attitude) error from the goal pose where the episodes ended, for tasks
    /// with one.
    end_errors: Option<(f64, f64)>,
}

/// Deterministic episodes tanh(μ_T) of the learner's current policy on fixed seeds.
pub(super) fn evaluate(
    env: &mut dyn Environment,
    learner: &Engine,
    cfg: &OacConfig,
    dims: Dims,
    episodes: usize,
) -> Result<Evaluation> {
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
