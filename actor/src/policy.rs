//! The agent's policies as the actor service and the evaluator run them: the exploring
//! policy of an actor on its configured backend, the deterministic policy tanh(μ_T) as a
//! controller for evaluation, an ensemble of such policies, and the frozen network a policy
//! may be a residual on.

use std::path::PathBuf;

use capture_agent::{Actor, Backend, Dims, FusedActor, OacConfig};
use capture_sim::task::evaluate::Controller;
use capture_sim::task::{ACT_DIM, CaptureEnv, OBS_DIM};
use serde::{Deserialize, Serialize};

use crate::ActorError;

/// An actor's exploring policy (OAC's optimistic actions, or SAC's where β_UB = δ = 0) on the
/// backend of `ActorConfig::backend`. Both backends draw the same noise stream from `seed`.
#[derive(Debug)]
pub enum ExploringPolicy {
    Fused(Box<FusedActor>),
    Candle(Box<Actor>),
}

impl ExploringPolicy {
    /// Loads an actor blob on `backend`; errors as `capture_agent::Actor::from_bytes`.
    pub fn from_bytes(
        backend: Backend,
        bytes: &[u8],
        oac: &OacConfig,
        dims: Dims,
        seed: u64,
    ) -> Result<Self, capture_agent::error::AgentError> {
        Ok(match backend {
            Backend::Fused => {
                Self::Fused(Box::new(FusedActor::from_bytes(bytes, oac, dims, seed)?))
            }
            Backend::Candle => Self::Candle(Box::new(Actor::from_bytes(
                bytes.to_vec(),
                oac,
                dims,
                &capture_agent::default_device()?,
                seed,
            )?)),
        })
    }

    /// Exploratory actions for B observations (B × obs_dim in, B × act_dim out).
    pub fn explore(&mut self, obs: &[f32]) -> Result<Vec<f32>, capture_agent::error::AgentError> {
        match self {
            Self::Fused(actor) => actor.explore(obs),
            Self::Candle(actor) => actor.explore(obs),
        }
    }
}

/// A frozen policy network the trained policy's action is a residual on (residual RL on a
/// learned base, as in Policy Decorator, Yuan et al. 2024): the environment applies
/// clamp(tanh μ_base(s) + k·a, −1, 1), where a is the trained policy's action, the one the
/// replay stores and the critics judge. The base is a learner checkpoint (a behaviour
/// clone of `capture imitate`); no scripted controller runs. Both networks read the same
/// observation, so the pair is one policy of the paper's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasePolicyConfig {
    /// The base's learner checkpoint (safetensors with `policy.*`). Each process that acts
    /// (actors, evaluators) reads it from this path.
    pub weights: PathBuf,
    /// Widths of the base's two hidden layers (its run's `oac.hidden_sizes`).
    pub hidden_sizes: [usize; 2],
    /// k, the weight of the trained policy's action, in (0, 2].
    pub scale: f64,
    /// Control periods each residual is held for, 1 to [`MAX_ACTION_REPEAT`]: the trained
    /// policy decides every `action_repeat` periods, the base at every one. One transition
    /// spans a decision, with its periods' rewards summed at `oac.gamma^(1/action_repeat)`
    /// per period: `oac.gamma`, the same in the actors' and the learner's configs, is the
    /// discount of one decision (`capture train --action-repeat` sets it to γ per period to
    /// this power).
    #[serde(default = "one")]
    pub action_repeat: usize,
}

/// The longest hold of a residual, in control periods.
pub const MAX_ACTION_REPEAT: usize = 100;

fn one() -> usize {
    1
}

/// The loaded [`BasePolicyConfig`].
#[derive(Debug)]
pub struct BasePolicy {
    actor: Actor,
    scale: f32,
    action_repeat: usize,
}

impl BasePolicy {
    /// Reads the base's weights; errors if the file is missing or not a policy of these sizes,
    /// or if the scale is outside (0, 2].
    pub fn load(config: &BasePolicyConfig) -> Result<Self, ActorError> {
        if !(config.scale.is_finite() && config.scale > 0.0 && config.scale <= 2.0) {
            return Err(ActorError::Config(format!(
                "base policy scale {} must be in (0, 2]",
                config.scale
            )));
        }
        if !(1..=MAX_ACTION_REPEAT).contains(&config.action_repeat) {
            return Err(ActorError::Config(format!(
                "the residual's action_repeat {} must be in 1..={MAX_ACTION_REPEAT}",
                config.action_repeat
            )));
        }
        let bytes = std::fs::read(&config.weights).map_err(|e| {
            ActorError::Config(format!(
                "cannot read the base policy {}: {e}",
                config.weights.display()
            ))
        })?;
        let oac = OacConfig {
            hidden_sizes: config.hidden_sizes,
            ..OacConfig::oac_reference()
        };
        let dims = Dims {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
        };
        let actor = Actor::from_bytes(bytes, &oac, dims, &candle_device(), 0).map_err(|e| {
            ActorError::Config(format!(
                "{} is not a usable base policy: {e}",
                config.weights.display()
            ))
        })?;
        Ok(Self {
            actor,
            scale: config.scale as f32,
            action_repeat: config.action_repeat,
        })
    }

    /// Control periods each residual is held for.
    pub fn action_repeat(&self) -> usize {
        self.action_repeat
    }

    /// The actions the environments apply for B observations and the trained policy's B
    /// actions: clamp(tanh μ_base + k·a, −1, 1), row-major B × act_dim.
    pub fn compose(&self, obs: &[f32], residual: &[f32]) -> Result<Vec<f32>, ActorError> {
        let mut action = self.actor.deterministic(obs)?;
        if action.len() != residual.len() {
            return Err(ActorError::Config(format!(
                "{} residual entries for {} base actions",
                residual.len(),
                action.len()
            )));
        }
        for (a, r) in action.iter_mut().zip(residual) {
            *a = (*a + self.scale * r).clamp(-1.0, 1.0);
        }
        Ok(action)
    }
}

/// Deterministic evaluation policy from a weights blob (policy + both critics), on a frozen
/// base network where the policy was trained as a residual on one.
#[derive(Debug)]
pub struct DeterministicPolicy {
    actor: Actor,
    base: Option<BasePolicy>,
    /// As a [`Controller`] on a base with an action repeat: the residual held, and the
    /// control periods since the episode began.
    held: Vec<f32>,
    age: usize,
}

impl DeterministicPolicy {
    pub fn from_bytes(
        bytes: Vec<u8>,
        oac: &OacConfig,
        dims: Dims,
    ) -> Result<Self, capture_agent::error::AgentError> {
        let actor = Actor::from_bytes(bytes, oac, dims, &candle_device(), 0)?;
        Ok(Self {
            actor,
            base: None,
            held: Vec::new(),
            age: 0,
        })
    }

    /// The policy acting as a residual on `base`: clamp(tanh μ_base + k·tanh μ_T, −1, 1).
    pub fn on_base(mut self, base: BasePolicy) -> Self {
        self.base = Some(base);
        self
    }

    /// The actions for B observations, each residual decided afresh (the [`Controller`] holds
    /// one for the base's action repeat).
    pub fn act(&self, observation: &[f32]) -> Result<Vec<f32>, ActorError> {
        let action = self.actor.deterministic(observation)?;
        match &self.base {
            Some(base) => base.compose(observation, &action),
            None => Ok(action),
        }
    }
}

/// Several deterministic policies acting as one: at each control period every member decides
/// from the same observation and the environment applies the mean of their actions (an
/// ensemble of behaviour clones trained from different seeds, whose errors are partly
/// independent). Every member must act in the same action space; the caller checks that.
#[derive(Debug)]
pub struct EnsemblePolicy {
    members: Vec<DeterministicPolicy>,
}

impl EnsemblePolicy {
    /// An ensemble of at least one member.
    pub fn new(members: Vec<DeterministicPolicy>) -> Result<Self, ActorError> {
        if members.is_empty() {
            return Err(ActorError::Config(
                "an ensemble needs at least one policy".into(),
            ));
        }
        Ok(Self { members })
    }
}

/// The entry-wise mean of the members' action vectors; an error where their lengths differ.
fn mean_action(actions: &[Vec<f32>]) -> Result<Vec<f32>, ActorError> {
    let mut mean = vec![0.0f32; actions[0].len()];
    for action in actions {
        if action.len() != mean.len() {
            return Err(ActorError::Config(format!(
                "ensemble members gave actions of {} and {} entries",
                mean.len(),
                action.len()
            )));
        }
        for (m, a) in mean.iter_mut().zip(action) {
            *m += a;
        }
    }
    let n = actions.len() as f32;
    mean.iter_mut().for_each(|m| *m /= n);
    Ok(mean)
}

impl Controller for EnsemblePolicy {
    fn reset(&mut self) {
        self.members.iter_mut().for_each(Controller::reset);
    }
    fn act(&mut self, env: &CaptureEnv, observation: &[f32]) -> capture_sim::Result<Vec<f32>> {
        let actions = self
            .members
            .iter_mut()
            .map(|member| Controller::act(member, env, observation))
            .collect::<capture_sim::Result<Vec<_>>>()?;
        mean_action(&actions).map_err(|e| capture_sim::SimError::Config(e.to_string()))
    }
}

fn candle_device() -> candle_core::Device {
    candle_core::Device::Cpu
}

impl Controller for DeterministicPolicy {
    fn reset(&mut self) {
        self.age = 0;
    }
    fn act(&mut self, _env: &CaptureEnv, observation: &[f32]) -> capture_sim::Result<Vec<f32>> {
        let failed =
            |e: ActorError| capture_sim::SimError::Config(format!("policy inference failed: {e}"));
        let Some(base) = self.base.as_ref().filter(|b| b.action_repeat() > 1) else {
            return DeterministicPolicy::act(self, observation).map_err(failed);
        };
        if self.age.is_multiple_of(base.action_repeat()) {
            self.held = self
                .actor
                .deterministic(observation)
                .map_err(|e| failed(e.into()))?;
        }
        self.age += 1;
        base.compose(observation, &self.held).map_err(failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_action_is_entry_wise_and_refuses_ragged_members() {
        let mean = mean_action(&[vec![1.0, -1.0, 0.5], vec![0.0, 1.0, 0.25]]).expect("same sizes");
        assert_eq!(mean, vec![0.5, 0.0, 0.375]);
        let error = mean_action(&[vec![1.0, 0.0], vec![1.0]]).expect_err("ragged");
        assert!(error.to_string().contains("2 and 1 entries"), "{error}");
        assert!(EnsemblePolicy::new(Vec::new()).is_err());
    }
}
