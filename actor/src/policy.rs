//! The agent's deterministic policy tanh(μ_T) as a controller for evaluation.

use capture_agent::{Actor, Dims, OacConfig};
use capture_sim::task::CaptureEnv;
use capture_sim::task::evaluate::Controller;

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
