//! [`FusedLearner`]: the same OAC update as [`Learner::update`](crate::Learner::update), on the
//! CPU in f32, written by hand over flat buffers: `gemm` called directly on a gemm-friendly
//! weight layout, bias + ReLU fused into the forward pass, one-pass Adam and Polyak over each
//! network's flat buffer, and activation buffers reused across updates (no per-op allocation).
//!
//! It starts from a [`Learner`] (same initial parameters, same noise stream), produces the same
//! numbers up to float rounding (tested against it), and writes the same weight blobs.

mod dense;

use candle_core::{Device, Tensor};
use gemm::Parallelism;
use rand_chacha::ChaCha8Rng;

use crate::batch::Batch;
use crate::config::{Dims, OacConfig};
use crate::error::{AgentError, Result};
use crate::learner::Learner;
use crate::noise::standard_normal;
use crate::policy::HALF_LN_2PI;
use crate::update::UpdateMetrics;
use crate::weights::{self, LOG_ALPHA, POLICY, Q1, Q1_TARGET, Q2, Q2_TARGET};
use dense::{Adam, Cache, Layout, Scratch, Wants, backward, forward};

/// One network: flat parameters (see `dense`), gradients and Adam moments.
#[derive(Debug, Clone)]
struct Net {
    layout: Layout,
    params: Vec<f32>,
    grads: Vec<f32>,
    adam: Adam,
}

impl Net {
    fn new(layout: Layout, lr: f64) -> Self {
        Self {
            layout,
            params: vec![0.0; layout.len],
            grads: vec![0.0; layout.len],
            adam: Adam::new(layout.len, lr),
        }
    }

    /// Loads `{prefix}.fcN.weight` `[out, in]` / `.bias` from named tensors (transposing).
    fn load(&mut self, prefix: &str, tensors: &[(String, Tensor)]) -> Result<()> {
        let find = |name: String| -> Result<Vec<f32>> {
            let tensor = tensors
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| t)
                .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
            Ok(tensor.flatten_all()?.to_vec1::<f32>()?)
        };
        for (index, layer) in self.layout.layers.iter().enumerate() {
            let name = format!("{prefix}.fc{}", index + 1);
            let weight = find(format!("{name}.weight"))?;
            let bias = find(format!("{name}.bias"))?;
            if weight.len() != layer.in_dim * layer.out_dim || bias.len() != layer.out_dim {
                return Err(AgentError::Weights(format!("{name} has the wrong size")));
            }
            for o in 0..layer.out_dim {
                for i in 0..layer.in_dim {
                    self.params[layer.w_off + i * layer.out_dim + o] = weight[o * layer.in_dim + i];
                }
            }
            self.params[layer.b_off..layer.b_off + layer.out_dim].copy_from_slice(&bias);
        }
        Ok(())
    }

    /// `{prefix}.fcN.weight` `[out, in]` and `.bias` `[out]` as CPU tensors.
    fn export(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::with_capacity(6);
        for (index, layer) in self.layout.layers.iter().enumerate() {
            let name = format!("{prefix}.fc{}", index + 1);
            let mut weight = vec![0.0f32; layer.in_dim * layer.out_dim];
            for o in 0..layer.out_dim {
                for i in 0..layer.in_dim {
                    weight[o * layer.in_dim + i] = self.params[layer.w_off + i * layer.out_dim + o];
                }
            }
            let bias = self.params[layer.b_off..layer.b_off + layer.out_dim].to_vec();
            let (o, i) = (layer.out_dim, layer.in_dim);
            out.push((format!("{name}.weight"), Tensor::from_vec(weight, (o, i), &Device::Cpu)?));
            out.push((format!("{name}.bias"), Tensor::from_vec(bias, o, &Device::Cpu)?));
        }
        Ok(out)
    }
}

/// Reused per-update buffers.
#[derive(Debug, Default)]
struct Buffers {
    policy: Cache,
    policy_next: Cache,
    q1: Cache,
    q2: Cache,
    q1_pi: Cache,
    q2_pi: Cache,
    scratch: Scratch,
    /// Per element of `[B, act_dim]`: ε, then u = μ + σε, a = tanh u, σ, clamp pass-through.
    eps: Vec<f32>,
    pre_tanh: Vec<f32>,
    action: Vec<f32>,
    std: Vec<f32>,
    clamp_open: Vec<bool>,
    log_prob: Vec<f32>,
    next_action: Vec<f32>,
    next_log_prob: Vec<f32>,
    target: Vec<f32>,
    dy: Vec<f32>,
    dy2: Vec<f32>,
    d_policy_out: Vec<f32>,
}

/// The fused CPU learner (see the module docs). Build it from a [`Learner`].
#[derive(Debug)]
pub struct FusedLearner {
    cfg: OacConfig,
    dims: Dims,
    policy: Net,
    q1: Net,
    q2: Net,
    q1_target: Vec<f32>,
    q2_target: Vec<f32>,
    log_alpha: f32,
    alpha_adam: Adam,
    target_entropy: f64,
    rng: ChaCha8Rng,
    buffers: Buffers,
    par: Parallelism,
    updates: u64,
}

/// Policy sample for `rows` rows from the policy output `out` `[rows, 2A]` and `eps`.
#[allow(clippy::too_many_arguments)]
fn sample_policy(
    out: &[f32],
    eps: &[f32],
    act_dim: usize,
    bounds: (f32, f32),
    pre_tanh: &mut [f32],
    action: &mut [f32],
    std: &mut [f32],
    clamp_open: &mut [bool],
    log_prob: &mut [f32],
) {
    let ln2 = std::f32::consts::LN_2;
    for (row, lp) in log_prob.iter_mut().enumerate() {
        let mut total = 0.0f32;
        for j in 0..act_dim {
            let k = row * act_dim + j;
            let mean = out[row * 2 * act_dim + j];
            let raw = out[row * 2 * act_dim + act_dim + j];
            let log_std = raw.clamp(bounds.0, bounds.1);
            let sigma = log_std.exp();
            let u = mean + sigma * eps[k];
            let softplus = (-2.0 * u).max(0.0) + (-(2.0 * u).abs()).exp().ln_1p();
            let log_one_minus_tanh_sq = 2.0 * (ln2 - u - softplus);
            total += -0.5 * eps[k] * eps[k] - log_std - HALF_LN_2PI as f32 - log_one_minus_tanh_sq;
            pre_tanh[k] = u;
            action[k] = u.tanh();
            std[k] = sigma;
            clamp_open[k] = raw >= bounds.0 && raw <= bounds.1;
        }
        *lp = total;
    }
}

/// Fills `cache.x` with `[obs | action]` rows.
fn critic_input(cache: &mut Cache, layout: &Layout, obs: &[f32], action: &[f32], dims: Dims, rows: usize) {
    cache.prepare(layout, rows);
    for r in 0..rows {
        let dst = &mut cache.x[r * layout.input()..(r + 1) * layout.input()];
        dst[..dims.obs_dim].copy_from_slice(&obs[r * dims.obs_dim..(r + 1) * dims.obs_dim]);
        dst[dims.obs_dim..].copy_from_slice(&action[r * dims.act_dim..(r + 1) * dims.act_dim]);
    }
}

fn mean(values: &[f32]) -> f64 {
    values.iter().map(|v| *v as f64).sum::<f64>() / values.len().max(1) as f64
}

fn norm(values: &[f32]) -> f64 {
    values.iter().map(|v| (*v as f64) * (*v as f64)).sum::<f64>()
}

impl FusedLearner {
    /// Copies parameters, α, configuration and the noise RNG state of `learner` (Adam moments
    /// start at zero, as in a fresh learner).
    pub fn from_learner(learner: &Learner) -> Result<Self> {
        let cfg = learner.cfg.clone();
        let dims = learner.dims;
        let hidden = cfg.hidden_sizes;
        let policy_layout = Layout::new(dims.obs_dim, hidden, 2 * dims.act_dim);
        let critic_layout = Layout::new(dims.obs_dim + dims.act_dim, hidden, 1);
        let tensors = weights::collect(&learner.varmap, &weights::learner_tensor_names())?;
        let tensors: Vec<(String, Tensor)> = tensors
            .into_iter()
            .map(|(n, t)| Ok((n, t.to_device(&Device::Cpu)?.to_dtype(candle_core::DType::F32)?)))
            .collect::<Result<_>>()?;
        let mut policy = Net::new(policy_layout, cfg.policy_lr);
        policy.load(POLICY, &tensors)?;
        let mut q1 = Net::new(critic_layout, cfg.critic_lr);
        q1.load(Q1, &tensors)?;
        let mut q2 = Net::new(critic_layout, cfg.critic_lr);
        q2.load(Q2, &tensors)?;
        let mut target = Net::new(critic_layout, cfg.critic_lr);
        target.load(Q1_TARGET, &tensors)?;
        let q1_target = target.params.clone();
        target.load(Q2_TARGET, &tensors)?;
        let q2_target = target.params;
        let threads = candle_core::utils::get_num_threads();
        Ok(Self {
            log_alpha: learner.alpha()?.ln() as f32,
            alpha_adam: Adam::new(1, cfg.alpha_lr),
            target_entropy: learner.target_entropy,
            rng: learner.rng.clone(),
            cfg,
            dims,
            policy,
            q1,
            q2,
            q1_target,
            q2_target,
            buffers: Buffers::default(),
            par: if threads > 1 {
                Parallelism::Rayon(threads)
            } else {
                Parallelism::None
            },
            updates: 0,
        })
    }

    /// A fresh learner, as `Learner::new(cfg, dims, &Device::Cpu)` would build it.
    pub fn new(cfg: &OacConfig, dims: Dims) -> Result<Self> {
        Self::from_learner(&Learner::new(cfg, dims, &Device::Cpu)?)
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// α = exp(log α).
    pub fn alpha(&self) -> f64 {
        (self.log_alpha as f64).exp()
    }

    /// All 31 named tensors of the learner blob, on the CPU (`[out, in]` weights).
    pub fn tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.policy.export(POLICY)?;
        out.extend(self.q1.export(Q1)?);
        out.extend(self.q2.export(Q2)?);
        let mut target = self.q1.clone();
        target.params.clone_from(&self.q1_target);
        out.extend(target.export(Q1_TARGET)?);
        target.params.clone_from(&self.q2_target);
        out.extend(target.export(Q2_TARGET)?);
        out.push((LOG_ALPHA.to_owned(), Tensor::new(&[self.log_alpha], &Device::Cpu)?));
        Ok(out)
    }

    /// The learner blob (same names and layout as [`Learner::to_bytes`]).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        weights::to_safetensors(&self.tensors()?)
    }

    /// The actor blob (policy, q1, q2; same as [`Learner::actor_bytes`]).
    pub fn actor_bytes(&self) -> Result<Vec<u8>> {
        let names = weights::actor_tensor_names();
        let tensors: Vec<(String, Tensor)> = self
            .tensors()?
            .into_iter()
            .filter(|(n, _)| names.contains(n))
            .collect();
        weights::to_safetensors(&tensors)
    }

    /// One update, the same steps as [`Learner::update`].
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateMetrics> {
        batch.validate(self.dims)?;
        let dims = self.dims;
        let (rows, act) = (batch.len(), dims.act_dim);
        let par = self.par;
        let bounds = (self.cfg.log_std_min as f32, self.cfg.log_std_max as f32);
        let n = rows * act;
        let b = &mut self.buffers;
        let eps = standard_normal(&mut self.rng, rows, act, &Device::Cpu)?.flatten_all()?.to_vec1::<f32>()?;
        let eps_next = standard_normal(&mut self.rng, rows, act, &Device::Cpu)?.flatten_all()?.to_vec1::<f32>()?;
        for buffer in [&mut b.pre_tanh, &mut b.action, &mut b.std, &mut b.next_action, &mut b.dy2] {
            buffer.resize(n, 0.0);
        }
        b.clamp_open.resize(n, false);
        for buffer in [&mut b.log_prob, &mut b.next_log_prob, &mut b.target, &mut b.dy] {
            buffer.resize(rows, 0.0);
        }
        b.eps = eps;

        // a ~ π(·|s).
        b.policy.prepare(&self.policy.layout, rows);
        b.policy.x.copy_from_slice(&batch.obs);
        forward(&self.policy.layout, &self.policy.params, &mut b.policy, par);
        sample_policy(
            &b.policy.y, &b.eps, act, bounds, &mut b.pre_tanh, &mut b.action, &mut b.std,
            &mut b.clamp_open, &mut b.log_prob,
        );
        let alpha = (self.log_alpha as f64).exp();

        // Temperature: ∂J/∂log α = −(mean log π + target entropy).
        let gap = mean(&b.log_prob) + self.target_entropy;
        let alpha_loss = -(self.log_alpha as f64) * gap;
        let mut log_alpha = [self.log_alpha];
        self.alpha_adam.step(&mut log_alpha, &[-gap as f32]);
        self.log_alpha = log_alpha[0];

        // Bootstrap target with a' ~ π(·|s').
        b.policy_next.prepare(&self.policy.layout, rows);
        b.policy_next.x.copy_from_slice(&batch.next_obs);
        forward(&self.policy.layout, &self.policy.params, &mut b.policy_next, par);
        let mut scratch = vec![0.0f32; n];
        let mut scratch_std = vec![0.0f32; n];
        let mut scratch_open = vec![false; n];
        sample_policy(
            &b.policy_next.y, &eps_next, act, bounds, &mut scratch, &mut b.next_action,
            &mut scratch_std, &mut scratch_open, &mut b.next_log_prob,
        );
        let critic_layout = self.q1.layout;
        critic_input(&mut b.q1_pi, &critic_layout, &batch.next_obs, &b.next_action, dims, rows);
        forward(&critic_layout, &self.q1_target, &mut b.q1_pi, par);
        critic_input(&mut b.q2_pi, &critic_layout, &batch.next_obs, &b.next_action, dims, rows);
        forward(&critic_layout, &self.q2_target, &mut b.q2_pi, par);
        let gamma = self.cfg.gamma as f32;
        for r in 0..rows {
            let q_lb = b.q1_pi.y[r].min(b.q2_pi.y[r]);
            let soft = q_lb - b.next_log_prob[r] * alpha as f32;
            b.target[r] = batch.reward[r] + (gamma - gamma * batch.terminated[r]) * soft;
        }

        // Critics.
        critic_input(&mut b.q1, &critic_layout, &batch.obs, &batch.action, dims, rows);
        forward(&critic_layout, &self.q1.params, &mut b.q1, par);
        b.q2.prepare(&critic_layout, rows);
        b.q2.x.copy_from_slice(&b.q1.x);
        forward(&critic_layout, &self.q2.params, &mut b.q2, par);
        let inv_rows = 1.0 / rows as f32;
        let (mut mse1, mut mse2, mut q_sum) = (0.0f64, 0.0f64, 0.0f64);
        for r in 0..rows {
            let (e1, e2) = (b.q1.y[r] - b.target[r], b.q2.y[r] - b.target[r]);
            mse1 += (e1 * e1) as f64;
            mse2 += (e2 * e2) as f64;
            q_sum += 0.5 * (b.q1.y[r] + b.q2.y[r]) as f64;
            b.dy[r] = e1 * inv_rows;
            b.dy2[r] = e2 * inv_rows;
        }
        let critic_loss = 0.5 * (mse1 + mse2) / rows as f64;
        let wants = Wants { params: true, accumulate: false, input: false };
        backward(&critic_layout, &self.q1.params, &mut self.q1.grads, &b.q1, &b.dy, &mut b.scratch, wants, par);
        backward(&critic_layout, &self.q2.params, &mut self.q2.grads, &b.q2, &b.dy2[..rows], &mut b.scratch, wants, par);
        let critic_grad_norm = (norm(&self.q1.grads) + norm(&self.q2.grads)).sqrt();
        self.q1.adam.step(&mut self.q1.params, &self.q1.grads);
        self.q2.adam.step(&mut self.q2.params, &self.q2.grads);

        // Policy against the updated critics: J = mean(α log π − min(Q1, Q2)).
        critic_input(&mut b.q1_pi, &critic_layout, &batch.obs, &b.action, dims, rows);
        forward(&critic_layout, &self.q1.params, &mut b.q1_pi, par);
        b.q2_pi.prepare(&critic_layout, rows);
        b.q2_pi.x.copy_from_slice(&b.q1_pi.x);
        forward(&critic_layout, &self.q2.params, &mut b.q2_pi, par);
        let mut policy_loss = 0.0f64;
        for r in 0..rows {
            let first = b.q1_pi.y[r] <= b.q2_pi.y[r];
            let q_lb = if first { b.q1_pi.y[r] } else { b.q2_pi.y[r] };
            policy_loss += (alpha as f32 * b.log_prob[r] - q_lb) as f64;
            b.dy[r] = if first { -inv_rows } else { 0.0 };
            b.dy2[r] = if first { 0.0 } else { -inv_rows };
        }
        policy_loss /= rows as f64;
        // ∂J/∂a from the critic holding the minimum (the other one's dy rows are zero).
        let input_only = Wants { params: false, accumulate: false, input: true };
        let mut d_action = vec![0.0f32; n];
        for (cache, params, dy) in [(&b.q1_pi, &self.q1.params, &b.dy), (&b.q2_pi, &self.q2.params, &b.dy2)] {
            backward(&critic_layout, params, &mut [], cache, &dy[..rows], &mut b.scratch, input_only, par);
            for r in 0..rows {
                for j in 0..act {
                    d_action[r * act + j] += b.scratch.dx[r * critic_layout.input() + dims.obs_dim + j];
                }
            }
        }
        // Through a = tanh(u), u = μ + σε, and log π's terms.
        b.d_policy_out.resize(rows * 2 * act, 0.0);
        let alpha_over_rows = alpha as f32 * inv_rows;
        for r in 0..rows {
            for j in 0..act {
                let k = r * act + j;
                let a = b.action[k];
                // ∂(−log(1 − tanh²u))/∂u = 2 tanh u.
                let d_u = d_action[k] * (1.0 - a * a) + alpha_over_rows * 2.0 * a;
                let d_log_std = if b.clamp_open[k] {
                    d_u * b.std[k] * b.eps[k] - alpha_over_rows
                } else {
                    0.0
                };
                b.d_policy_out[r * 2 * act + j] = d_u;
                b.d_policy_out[r * 2 * act + act + j] = d_log_std;
            }
        }
        let params_only = Wants { params: true, accumulate: false, input: false };
        backward(
            &self.policy.layout, &self.policy.params, &mut self.policy.grads, &b.policy,
            &b.d_policy_out, &mut b.scratch, params_only, par,
        );
        let policy_grad_norm = norm(&self.policy.grads).sqrt();
        self.policy.adam.step(&mut self.policy.params, &self.policy.grads);

        // Polyak.
        let tau = self.cfg.tau as f32;
        for (target, online) in [(&mut self.q1_target, &self.q1.params), (&mut self.q2_target, &self.q2.params)] {
            for (t, w) in target.iter_mut().zip(online) {
                *t = *w * tau + *t * (1.0 - tau);
            }
        }
        self.updates += 1;
        Ok(UpdateMetrics {
            critic_loss,
            policy_loss,
            alpha_loss,
            alpha,
            mean_q: q_sum / rows as f64,
            entropy: -mean(&b.log_prob),
            critic_grad_norm,
            policy_grad_norm,
        })
    }
}
