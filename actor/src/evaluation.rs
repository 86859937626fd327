//! The one evaluator of published weights: the deterministic policy of a weights blob scored
//! on a held-out set of scenarios. `capture train`'s periodic evaluations, `capture evaluate
//! --watch` and `capture imitate`'s held-out checks all score through [`score_weights`].

use crate::error::ActorError;
use crate::policy::{BasePolicy, BasePolicyConfig, DeterministicPolicy};
use capture_agent::{Dims, OacConfig};
use capture_sim::CapturePlanner;
use capture_sim::task::evaluate::{self, EvaluationReport};
use capture_sim::task::{ACT_DIM, OBS_DIM, ScenarioSpec, TaskConfig};
use std::sync::Arc;

/// The held-out set an evaluation scores: the scenarios of a `--scenarios` set (a fixed
/// scenario runs once), `episodes` draws of each random one, picked by `seed`.
#[derive(Debug, Clone)]
pub struct HeldOut {
    pub specs: Vec<ScenarioSpec>,
    pub episodes: usize,
    pub seed: u64,
}

impl HeldOut {
    /// `episodes` draws of each scenario of the `--scenarios` set `set` (`all`: every
    /// target type), picked by `seed`.
    pub fn of_set(set: &str, episodes: usize, seed: u64) -> Result<Self, ActorError> {
        Ok(Self {
            specs: evaluate::scenario_set(set, &[])?,
            episodes,
            seed,
        })
    }
}

/// Scores published weights (a safetensors blob holding the policy) with the deterministic
/// policy on `held_out`, as a residual on `base` where the policy was trained on one.
/// Blocking: run it off an async runtime.
pub fn score_weights(
    blob: Vec<u8>,
    oac: &OacConfig,
    base: Option<&BasePolicyConfig>,
    label: &str,
    task: &TaskConfig,
    planner: Arc<dyn CapturePlanner>,
    held_out: &HeldOut,
) -> Result<EvaluationReport, ActorError> {
    let dims = Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let mut policy = DeterministicPolicy::from_bytes(blob, oac, dims)?;
    if let Some(base) = base {
        policy = policy.on_base(BasePolicy::load(base)?);
    }
    Ok(evaluate::evaluate_scenarios(
        &mut policy,
        label,
        task,
        planner,
        &held_out.specs,
        held_out.episodes,
        held_out.seed,
    )?)
}
