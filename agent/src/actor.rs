//! [`Actor`]: what an environment worker holds to act: the policy and both critics (the OAC
//! shift needs ∇Q), loaded from an actor blob, plus its own noise RNG.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::batch::check_finite;
use crate::config::{Dims, OacConfig};
use crate::critic::Critic;
use crate::error::{AgentError, Result};
use crate::exploration::optimistic_action;
use crate::noise::{standard_normal, uniform_actions};
use crate::policy::Policy;
use crate::weights::{POLICY, Q1, Q2};

/// Acts for B observations at a time (vectorised environments).
#[derive(Debug)]
pub struct Actor {
    policy: Policy,
    q1: Critic,
    q2: Critic,
    dims: Dims,
    beta_ub: f64,
    delta: f64,
    device: Device,
    rng: ChaCha8Rng,
}

impl Actor {
    /// Loads an actor blob (safetensors with `policy.*`, `q1.*`, `q2.*`; see
    /// [`crate::weights`]) through `VarBuilder::from_buffered_safetensors`. Missing tensors,
    /// wrong shapes or a malformed blob are [`AgentError::Weights`].
    pub fn from_bytes(
        bytes: Vec<u8>,
        cfg: &OacConfig,
        dims: Dims,
        device: &Device,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        let weights_error = |e: candle_core::Error| AgentError::Weights(e.to_string());
        let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, device)
            .map_err(weights_error)?;
        let (obs, act, hidden) = (dims.obs_dim, dims.act_dim, cfg.hidden_sizes);
        let bounds = (cfg.log_std_min, cfg.log_std_max);
        let build = || -> Result<(Policy, Critic, Critic)> {
            Ok((
                Policy::new(obs, act, hidden, bounds, vb.pp(POLICY))?,
                Critic::new(obs, act, hidden, vb.pp(Q1))?,
                Critic::new(obs, act, hidden, vb.pp(Q2))?,
            ))
        };
        let (policy, q1, q2) = build().map_err(|e| match e {
            AgentError::Candle(e) => AgentError::Weights(e.to_string()),
            other => other,
        })?;
        Ok(Self {
            policy,
            q1,
            q2,
            dims,
            beta_ub: cfg.beta_ub,
            delta: cfg.delta,
            device: device.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Reads an actor blob from a file.
    pub fn from_file(
        path: &Path,
        cfg: &OacConfig,
        dims: Dims,
        device: &Device,
        seed: u64,
    ) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| AgentError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(bytes, cfg, dims, device, seed)
    }

    /// `obs` (B × obs_dim values, row-major) as a `[B, obs_dim]` tensor, after checks.
    fn observations(&self, obs: &[f32]) -> Result<Tensor> {
        let obs_dim = self.dims.obs_dim;
        if obs.is_empty() {
            return Err(AgentError::Empty("observations"));
        }
        if !obs.len().is_multiple_of(obs_dim) {
            return Err(AgentError::Shape {
                column: "obs",
                expected: obs.len().div_ceil(obs_dim) * obs_dim,
                got: obs.len(),
            });
        }
        check_finite("obs", obs)?;
        Ok(Tensor::from_slice(
            obs,
            (obs.len() / obs_dim, obs_dim),
            &self.device,
        )?)
    }

    /// Optimistic exploration actions a = tanh(μ_E + σ_T ε) for B observations (B × obs_dim
    /// values in, B × act_dim out, row-major). Draws B × act_dim normals from the actor's RNG.
    pub fn explore(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        let obs = self.observations(obs)?;
        Ok(self.explore_tensor(&obs)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// As [`Actor::explore`] on a `[B, obs_dim]` tensor; returns `[B, act_dim]`.
    pub fn explore_tensor(&mut self, obs: &Tensor) -> Result<Tensor> {
        let rows = obs.dim(0)?;
        let eps = standard_normal(&mut self.rng, rows, self.dims.act_dim, &self.device)?;
        optimistic_action(
            &self.policy,
            &self.q1,
            &self.q2,
            obs,
            &eps,
            self.beta_ub,
            self.delta,
        )
    }

    /// Deterministic evaluation actions tanh(μ_T) (B × obs_dim in, B × act_dim out).
    pub fn deterministic(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let obs = self.observations(obs)?;
        Ok(self
            .policy
            .deterministic(&obs)?
            .flatten_all()?
            .to_vec1::<f32>()?)
    }

    /// Uniform random actions in [−1, 1) for `rows` environments (warm-up).
    pub fn random(&mut self, rows: usize) -> Vec<f32> {
        uniform_actions(&mut self.rng, rows, self.dims.act_dim)
    }

    /// The policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The critics (Q1, Q2).
    pub fn critics(&self) -> (&Critic, &Critic) {
        (&self.q1, &self.q2)
    }
}
