//! The agent's policies as the actor service and the evaluator run them: the exploring
//! policy of an actor on its configured backend, and the deterministic policy tanh(μ_T) as a
//! controller for evaluation.

use capture_agent::{Actor, Backend, Dims, FusedActor, OacConfig};
use capture_sim::task::CaptureEnv;
use capture_sim::task::evaluate::Controller;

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

/// Deterministic evaluation policy from a weights blob (policy + both critics).
#[derive(Debug)]
pub struct DeterministicPolicy {
    actor: Actor,
}

impl DeterministicPolicy {
    pub fn from_bytes(
        bytes: Vec<u8>,
        oac: &OacConfig,
        dims: Dims,
    ) -> Result<Self, capture_agent::error::AgentError> {
        let actor = Actor::from_bytes(bytes, oac, dims, &candle_device(), 0)?;
        Ok(Self { actor })
    }
}

fn candle_device() -> candle_core::Device {
    candle_core::Device::Cpu
}

impl Controller for DeterministicPolicy {
    fn reset(&mut self) {}
    fn act(&mut self, _env: &CaptureEnv, observation: &[f32]) -> capture_sim::Result<Vec<f32>> {
        self.actor
            .deterministic(observation)
            .map_err(|e| capture_sim::SimError::Config(format!("policy inference failed: {e}")))
    }
}
