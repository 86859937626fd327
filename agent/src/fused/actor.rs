//! [`FusedActor`]: [`crate::Actor`]'s optimistic exploration by hand on flat CPU buffers (no
//! autograd graph per call), for the same actor blob and the same noise stream.

use candle_core::{DType, Device, Tensor};
use gemm::Parallelism;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::Net;
use super::dense::{Cache, Layout, Scratch, Wants, backward, forward};
use crate::batch::check_finite;
use crate::config::{Dims, OacConfig};
use crate::error::{AgentError, Result};
use crate::exploration::GRAD_NORM_EPS;
use crate::noise::standard_normal_values;
use crate::weights::{self, POLICY, Q1, Q2};

/// Acts like [`crate::Actor::explore`] (same formulas, same RNG draws) on the CPU in f32.
#[derive(Debug)]
pub struct FusedActor {
    dims: Dims,
    policy: Net,
    q1: Net,
    q2: Net,
    bounds: (f32, f32),
    beta_ub: f32,
    delta: f32,
    rng: ChaCha8Rng,
    policy_cache: Cache,
    q1_cache: Cache,
    q2_cache: Cache,
    scratch: Scratch,
}

impl FusedActor {
    /// Loads an actor blob (see [`crate::weights`]); errors as [`crate::Actor::from_bytes`].
    pub fn from_bytes(bytes: &[u8], cfg: &OacConfig, dims: Dims, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut loaded = weights::from_safetensors(bytes, &Device::Cpu)?;
        let tensors: Vec<(String, Tensor)> = weights::actor_tensor_names()
            .into_iter()
            .filter_map(|n| loaded.remove(&n).map(|t| (n, t)))
            .map(|(n, t)| Ok((n, t.to_dtype(DType::F32)?)))
            .collect::<Result<_>>()?;
        let hidden = cfg.hidden_sizes;
        let mut policy = Net::new(Layout::new(dims.obs_dim, hidden, 2 * dims.act_dim), 0.0);
        policy.load(POLICY, &tensors)?;
        let critic_layout = Layout::new(dims.obs_dim + dims.act_dim, hidden, 1);
        let mut q1 = Net::new(critic_layout, 0.0);
        q1.load(Q1, &tensors)?;
        let mut q2 = Net::new(critic_layout, 0.0);
        q2.load(Q2, &tensors)?;
        Ok(Self {
            dims,
            policy,
            q1,
            q2,
            bounds: (cfg.log_std_min as f32, cfg.log_std_max as f32),
            beta_ub: cfg.beta_ub as f32,
            delta: cfg.delta as f32,
            rng: ChaCha8Rng::seed_from_u64(seed),
            policy_cache: Cache::default(),
            q1_cache: Cache::default(),
            q2_cache: Cache::default(),
            scratch: Scratch::default(),
        })
    }

    /// Optimistic exploration actions for B observations (B × obs_dim in, B × act_dim out).
    pub fn explore(&mut self, obs: &[f32]) -> Result<Vec<f32>> {
        let (obs_dim, act) = (self.dims.obs_dim, self.dims.act_dim);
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
        let rows = obs.len() / obs_dim;
        let eps = standard_normal_values(&mut self.rng, rows * act);
        let par = Parallelism::None;

        // μ_T, σ_T and a = tanh(μ_T).
        self.policy_cache.prepare(&self.policy.layout, rows);
        self.policy_cache.x.copy_from_slice(obs);
        forward(
            &self.policy.layout,
            &self.policy.params,
            &mut self.policy_cache,
            par,
        );
        let out = &self.policy_cache.y;
        let mean = |r: usize, j: usize| out[r * 2 * act + j];
        let std = |r: usize, j: usize| {
            out[r * 2 * act + act + j]
                .clamp(self.bounds.0, self.bounds.1)
                .exp()
        };
        let layout = self.q1.layout;
        let width = layout.input();
        for cache in [&mut self.q1_cache, &mut self.q2_cache] {
            cache.prepare(&layout, rows);
            for r in 0..rows {
                let x = &mut cache.x[r * width..(r + 1) * width];
                x[..obs_dim].copy_from_slice(&obs[r * obs_dim..(r + 1) * obs_dim]);
                for j in 0..act {
                    x[obs_dim + j] = mean(r, j).tanh();
                }
            }
        }
        forward(&layout, &self.q1.params, &mut self.q1_cache, par);
        forward(&layout, &self.q2.params, &mut self.q2_cache, par);

        // ∂Q_UB/∂a with Q_UB = (Q1 + Q2)/2 + β_UB |Q1 − Q2|/2, then through tanh.
        let mut d_action = vec![0.0f32; rows * act];
        let input_only = Wants {
            params: false,
            accumulate: false,
            input: true,
        };
        for first in [true, false] {
            let dy: Vec<f32> = (0..rows)
                .map(|r| {
                    let gap = self.q1_cache.y[r] - self.q2_cache.y[r];
                    let sign = if gap > 0.0 {
                        1.0
                    } else if gap < 0.0 {
                        -1.0
                    } else {
                        0.0
                    };
                    let side = if first { sign } else { -sign };
                    0.5 + 0.5 * self.beta_ub * side
                })
                .collect();
            let (net, cache) = if first {
                (&self.q1, &self.q1_cache)
            } else {
                (&self.q2, &self.q2_cache)
            };
            backward(
                &layout,
                &net.params,
                &mut [],
                cache,
                &dy,
                &mut self.scratch,
                input_only,
                par,
            );
            for r in 0..rows {
                for j in 0..act {
                    d_action[r * act + j] += self.scratch.dx[r * width + obs_dim + j];
                }
            }
        }

        // μ_E = μ_T + √(2δ) Σ g / ‖g‖_Σ (no shift below GRAD_NORM_EPS); a = tanh(μ_E + σ ε).
        let scale = (2.0 * self.delta).sqrt();
        let mut actions = vec![0.0f32; rows * act];
        for r in 0..rows {
            let mut norm_sq = 0.0f32;
            for j in 0..act {
                let a = mean(r, j).tanh();
                let g = d_action[r * act + j] * (1.0 - a * a);
                d_action[r * act + j] = g;
                let s = std(r, j);
                norm_sq += s * s * g * g;
            }
            let norm = norm_sq.sqrt();
            let step = if norm >= GRAD_NORM_EPS as f32 {
                scale / norm
            } else {
                0.0
            };
            for j in 0..act {
                let s = std(r, j);
                let mu_e = mean(r, j) + s * s * d_action[r * act + j] * step;
                actions[r * act + j] = (mu_e + s * eps[r * act + j]).tanh();
            }
        }
        Ok(actions)
    }
}
