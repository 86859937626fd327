//! [`Learner::update`]: one OAC/SAC gradient step on a batch, returning [`UpdateMetrics`].

use candle_core::{DType, Tensor};
use serde::Serialize;

use crate::batch::{Batch, BatchTensors};
use crate::error::Result;
use crate::learner::Learner;
use crate::losses;
use crate::noise::standard_normal;
use crate::weights::{LOG_ALPHA, POLICY, Q1, Q2};

/// What one update measured (all on the batch it was given).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UpdateMetrics {
    /// J_Q = ½ (MSE(Q1, y) + MSE(Q2, y)) before the critic step.
    pub critic_loss: f64,
    /// J_π = mean(α log π − Q_LB) (+ λ_a mean ‖a‖², `OacConfig::action_penalty`, + the
    /// behaviour-cloning term, `OacConfig::bc_weight`) before the policy step.
    pub policy_loss: f64,
    /// J(α) before the temperature step.
    pub alpha_loss: f64,
    /// α used in this update's losses (before the temperature step).
    pub alpha: f64,
    /// mean over the batch of (Q1 + Q2)/2 at the stored (s, a).
    pub mean_q: f64,
    /// −mean log π(a|s) of the policy's samples.
    pub entropy: f64,
    /// ‖∇ J_Q‖₂ over both critics' parameters.
    pub critic_grad_norm: f64,
    /// ‖∇ J_π‖₂ over the policy's parameters.
    pub policy_grad_norm: f64,
    /// Σ w (tanh(μ_T(s)) − â)² / Σ w over the labelled entries: the mean squared distance of
    /// the deterministic action from the expert's, per weighted action entry (0 when the batch
    /// has no labels), before the policy step.
    pub bc_error: f64,
}

/// Σ w (m − â)² / Σ w from the batch sum `bc_mean` = Σ w (m − â)² / B (0 without weight).
pub(crate) fn bc_error(bc_mean: f64, rows: usize, weight_sum: f64) -> f64 {
    if weight_sum > 0.0 {
        bc_mean * rows as f64 / weight_sum
    } else {
        0.0
    }
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_dtype(DType::F64)?.to_scalar::<f64>()?)
}

impl Learner {
    /// The gradient of every variable of `networks` in each store, by name, on the CPU (zeros
    /// for a variable the loss does not reach).
    fn named_gradients(
        &self,
        stores: &[(&candle_core::backprop::GradStore, &[&str])],
    ) -> Result<Vec<(String, Tensor)>> {
        let data = self.varmap.data().lock().map_err(|_| {
            crate::error::AgentError::Weights("the variable map's lock is poisoned".into())
        })?;
        let mut out = Vec::new();
        for (store, networks) in stores {
            let mut names: Vec<&String> = data
                .keys()
                .filter(|name| {
                    networks.iter().any(|network| {
                        name.as_str() == *network || name.starts_with(&format!("{network}."))
                    })
                })
                .collect();
            names.sort();
            for name in names {
                let var = &data[name];
                let grad = match store.get(var.as_tensor()) {
                    Some(grad) => grad.to_device(&candle_core::Device::Cpu)?,
                    None => var
                        .as_tensor()
                        .zeros_like()?
                        .to_device(&candle_core::Device::Cpu)?,
                };
                out.push((name.clone(), grad));
            }
        }
        Ok(out)
    }
}

impl Learner {
    /// Validates `batch` (see [`Batch::validate`]), then one update of temperature, critics,
    /// policy and targets (critics and targets alone during `OacConfig::critic_burn_in_updates`).
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateMetrics> {
        let tensors = batch.to_tensors(self.dims, &self.device)?;
        self.update_tensors(&tensors)
    }

    /// One update from a batch already on the device (shapes as in [`BatchTensors`]; not
    /// re-validated).
    pub fn update_tensors(&mut self, batch: &BatchTensors) -> Result<UpdateMetrics> {
        let rows = batch.obs.dim(0)?;
        let act_dim = self.dims.act_dim;
        let eps = standard_normal(&mut self.rng, rows, act_dim, &self.device)?;
        let eps_next = standard_normal(&mut self.rng, rows, act_dim, &self.device)?;

        // a ~ π(·|s), reparameterised; its graph feeds the policy loss below.
        let sample = self.policy.sample(&batch.obs, &eps)?;
        let alpha = self.alpha()?;
        // During the critic burn-in the policy and α stay as they are.
        let train_policy = self.updates >= self.cfg.critic_burn_in_updates;

        // Temperature, eq. (14).
        let alpha_loss = losses::alpha_loss(
            self.log_alpha.as_tensor(),
            &sample.log_prob,
            self.target_entropy,
        )?;
        let alpha_grads = alpha_loss.backward()?;
        if train_policy {
            self.alpha_opt.step(&alpha_grads)?;
        }

        // Bootstrap target, eqs. (10)/(13), with a' ~ π(·|s') and no gradient.
        let next = self.policy.sample_frozen(&batch.next_obs, &eps_next)?;
        let next_q_lb = self
            .q1_target
            .forward_frozen(&batch.next_obs, &next.action)?
            .minimum(
                &self
                    .q2_target
                    .forward_frozen(&batch.next_obs, &next.action)?,
            )?;
        let target = losses::critic_target(
            &batch.reward,
            &batch.terminated,
            &next_q_lb,
            &next.log_prob,
            alpha,
            self.cfg.gamma,
        )?
        .detach();

        // Critics, eq. (11).
        let q1 = self.q1.forward(&batch.obs, &batch.action)?;
        let q2 = self.q2.forward(&batch.obs, &batch.action)?;
        let mean_q = ((&q1 + &q2)? * 0.5)?.mean_all()?;
        let critic_loss = losses::critic_loss(&q1, &q2, &target)?;
        let critic_grads = critic_loss.backward()?;
        let critic_grad_norm = losses::grad_norm(&critic_grads, &self.critic_vars)?;
        self.critic_opt.step(&critic_grads)?;

        // Policy, eq. (12), against the updated critics held constant.
        let q_lb = self
            .q1
            .forward_frozen(&batch.obs, &sample.action)?
            .minimum(&self.q2.forward_frozen(&batch.obs, &sample.action)?)?;
        let mut policy_loss = losses::policy_loss(&sample.log_prob, &q_lb, alpha)?;
        if self.cfg.action_penalty > 0.0 {
            policy_loss =
                (policy_loss + losses::action_penalty(&sample.action, self.cfg.action_penalty)?)?;
        }
        let mut bc_error = 0.0;
        if let Some((expert_action, expert_weight)) = &batch.expert {
            let bc = losses::behaviour_cloning(&sample.mean_action, expert_action, expert_weight)?;
            bc_error = self::bc_error(scalar(&bc)?, rows, scalar(&expert_weight.sum_all()?)?);
            if self.cfg.bc_weight > 0.0 {
                // q̄ = max(1, mean |Q_LB|), held constant.
                let q_scale = scalar(&q_lb.abs()?.mean_all()?)?.max(1.0);
                policy_loss = (policy_loss + (bc * (self.cfg.bc_weight * q_scale))?)?;
            }
        }
        let policy_grads = policy_loss.backward()?;
        let policy_grad_norm = losses::grad_norm(&policy_grads, &self.policy_vars)?;
        if self.last_gradients.is_some() {
            self.last_gradients = Some(self.named_gradients(&[
                (&alpha_grads, &[LOG_ALPHA][..]),
                (&critic_grads, &[Q1, Q2][..]),
                (&policy_grads, &[POLICY][..]),
            ])?);
        }
        if train_policy {
            self.policy_opt.step(&policy_grads)?;
        }

        // Targets, eq. (13'): w̄ ← τ w + (1 − τ) w̄.
        losses::polyak_update(&self.target_pairs, self.cfg.tau)?;
        self.updates += 1;

        Ok(UpdateMetrics {
            critic_loss: scalar(&critic_loss)?,
            policy_loss: scalar(&policy_loss)?,
            alpha_loss: scalar(&alpha_loss)?,
            alpha,
            mean_q: scalar(&mean_q)?,
            entropy: -scalar(&sample.log_prob.mean_all()?)?,
            critic_grad_norm,
            policy_grad_norm,
            bc_error,
        })
    }
}
