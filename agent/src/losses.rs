//! The losses of paper eqs. (9)–(14) as pure functions of tensors, and the Polyak update.

use candle_core::{Tensor, Var};

use crate::error::Result;

/// Critic target y = r + γ (1 − terminated) (min(Q̄1, Q̄2)(s', a') − α log π(a'|s')), a' ~ π(·|s').
///
/// All inputs and the output are `[B, 1]`: `next_q_lb` = min(Q̄1, Q̄2)(s', a'), `next_log_prob`
/// = log π(a'|s'). Only `terminated = 1` drops the bootstrap; truncated transitions carry
/// `terminated = 0` and bootstrap.
pub fn critic_target(
    reward: &Tensor,
    terminated: &Tensor,
    next_q_lb: &Tensor,
    next_log_prob: &Tensor,
    alpha: f64,
    gamma: f64,
) -> Result<Tensor> {
    let soft_value = (next_q_lb - (next_log_prob * alpha)?)?;
    let continuing = terminated.affine(-gamma, gamma)?;
    Ok((reward + (continuing * soft_value)?)?)
}

/// J_Q = ½ (mean (Q1 − y)² + mean (Q2 − y)²); `q1`, `q2`, `target` `[B, 1]`; scalar output.
pub fn critic_loss(q1: &Tensor, q2: &Tensor, target: &Tensor) -> Result<Tensor> {
    let mse1 = (q1 - target)?.sqr()?.mean_all()?;
    let mse2 = (q2 - target)?.sqr()?.mean_all()?;
    Ok(((mse1 + mse2)? * 0.5)?)
}

/// J_π = mean(α log π(a|s) − Q_LB(s, a)), a ~ π reparameterised; inputs `[B, 1]`; scalar.
pub fn policy_loss(log_prob: &Tensor, q_lb: &Tensor, alpha: f64) -> Result<Tensor> {
    Ok(((log_prob * alpha)? - q_lb)?.mean_all()?)
}

/// λ_a · mean ‖a‖² over the batch (`action` `[B, act]`; scalar): the pull of
/// `OacConfig::action_penalty` towards a = 0, which in a residual action space is the base.
pub fn action_penalty(action: &Tensor, weight: f64) -> Result<Tensor> {
    Ok((action.sqr()?.sum_keepdim(1)?.mean_all()? * weight)?)
}

/// Behaviour cloning of the deterministic action: Σ_rj w_rj (m_rj − â_rj)² / B, with
/// `mean_action` m = tanh(μ_T), `expert_action` â and `expert_weight` w, all `[B, act]`;
/// scalar. The caller scales it by λ_BC · q̄ (`OacConfig::bc_weight`).
pub fn behaviour_cloning(
    mean_action: &Tensor,
    expert_action: &Tensor,
    expert_weight: &Tensor,
) -> Result<Tensor> {
    let squared = (mean_action - expert_action)?.sqr()?;
    Ok(((squared * expert_weight)?.sum_all()? / mean_action.dim(0)? as f64)?)
}

/// J(α) = −mean(log α · (log π + target_entropy)) with log π held constant; `log_alpha` `[1]`,
/// `log_prob` `[B, 1]`; scalar. Its gradient in log α is −(mean log π + target_entropy).
pub fn alpha_loss(log_alpha: &Tensor, log_prob: &Tensor, target_entropy: f64) -> Result<Tensor> {
    let gap = log_prob.detach().mean_all()?.affine(1.0, target_entropy)?;
    Ok((log_alpha.sum_all()? * gap)?.neg()?)
}

/// w̄ ← τ w + (1 − τ) w̄ for each `(online, target)` pair.
pub fn polyak_update(pairs: &[(Var, Var)], tau: f64) -> Result<()> {
    for (online, target) in pairs {
        let mixed = ((online.as_tensor() * tau)? + (target.as_tensor() * (1.0 - tau))?)?;
        target.set(&mixed)?;
    }
    Ok(())
}

/// √(Σ_v ‖∂L/∂v‖²) over `vars` (variables without a gradient count as zero).
pub fn grad_norm(grads: &candle_core::backprop::GradStore, vars: &[Var]) -> Result<f64> {
    let mut total = 0.0f64;
    for var in vars {
        if let Some(grad) = grads.get(var.as_tensor()) {
            total += grad
                .sqr()?
                .sum_all()?
                .to_dtype(candle_core::DType::F64)?
                .to_scalar::<f64>()?;
        }
    }
    Ok(total.sqrt())
}
