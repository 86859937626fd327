//! Optimistic exploration (Ciosek et al. 2019, paper §3.4; microsoft/oac-explore
//! `optimistic_exploration.py`), batched over B observations.
//!
//! At state s with the policy's pre-tanh Gaussian N(μ_T, Σ_T), Σ_T = diag(σ_T²):
//! μ_Q = (Q1 + Q2)/2 and σ_Q = |Q1 − Q2|/2 at a = tanh(μ_T); Q_UB = μ_Q + β_UB σ_Q;
//! g = ∇_{μ_T} Q_UB (through tanh); μ_E = μ_T + √(2δ) Σ_T g / √(gᵀ Σ_T g); Σ_E = Σ_T.
//! The shift solves max E_{a ~ N(μ, Σ)} Q_UB(s, a) (linearised) s.t. KL(N(μ_E, Σ_T) ‖ N(μ_T, Σ_T)) ≤ δ, with
//! equality.

use candle_core::{Tensor, Var};

use crate::critic::Critic;
use crate::error::Result;
use crate::policy::Policy;

/// Below this ‖g‖_Σ = √(gᵀ Σ_T g) the shift is zero (μ_E = μ_T) instead of 0/0. The OAC
/// reference adds `10e-6` to the denominator; here the threshold replaces that, so that above it
/// KL = δ exactly.
pub const GRAD_NORM_EPS: f64 = 1e-5;

/// Q_UB and its gradient at a = tanh(μ_T), for B rows.
#[derive(Debug, Clone)]
pub struct UpperBound {
    /// μ_Q = (Q1 + Q2)/2: `[B, 1]`.
    pub mu_q: Tensor,
    /// σ_Q = |Q1 − Q2|/2: `[B, 1]`.
    pub sigma_q: Tensor,
    /// Q_UB = μ_Q + β_UB σ_Q: `[B, 1]`.
    pub q_ub: Tensor,
    /// g = ∂Q_UB/∂μ_T, one row per observation: `[B, act_dim]`.
    pub grad: Tensor,
}

/// Q_UB(s, tanh(μ)) and ∇_μ Q_UB for `obs [B, obs_dim]`, pre-tanh `mean [B, act_dim]`.
///
/// The critics' parameters are held constant; rows are independent, so the gradient of the sum
/// over rows gives every row's gradient.
pub fn upper_bound(
    q1: &Critic,
    q2: &Critic,
    obs: &Tensor,
    mean: &Tensor,
    beta_ub: f64,
) -> Result<UpperBound> {
    let mean_var = Var::from_tensor(&mean.detach())?;
    let action = mean_var.as_tensor().tanh()?;
    let obs = obs.detach();
    let q1_value = q1.forward_frozen(&obs, &action)?;
    let q2_value = q2.forward_frozen(&obs, &action)?;
    let mu_q = ((&q1_value + &q2_value)? * 0.5)?;
    let sigma_q = ((&q1_value - &q2_value)?.abs()? * 0.5)?;
    let q_ub = (&mu_q + (&sigma_q * beta_ub)?)?;
    let grads = q_ub.sum_all()?.backward()?;
    let grad = match grads.get(mean_var.as_tensor()) {
        Some(grad) => grad.clone(),
        None => mean.zeros_like()?,
    };
    Ok(UpperBound {
        mu_q: mu_q.detach(),
        sigma_q: sigma_q.detach(),
        q_ub: q_ub.detach(),
        grad,
    })
}

/// μ_E = μ_T + √(2δ) Σ_T g / √(gᵀ Σ_T g), row by row; rows with ‖g‖_Σ < [`GRAD_NORM_EPS`] keep
/// μ_E = μ_T. All inputs and the output are `[B, act_dim]`; `std` is σ_T (Σ_T = diag(σ_T²)).
pub fn shifted_mean(mean: &Tensor, std: &Tensor, grad: &Tensor, delta: f64) -> Result<Tensor> {
    let sigma_grad = (std.sqr()? * grad)?;
    let norm = (&sigma_grad * grad)?.sum_keepdim(1)?.sqrt()?;
    let active = norm.ge(GRAD_NORM_EPS)?.to_dtype(norm.dtype())?;
    let scale = (active / norm.maximum(GRAD_NORM_EPS)?)?.affine((2.0 * delta).sqrt(), 0.0)?;
    Ok((mean + sigma_grad.broadcast_mul(&scale)?)?)
}

/// KL(N(μ_a, Σ) ‖ N(μ_b, Σ)) = ½ Σ_j (μ_a − μ_b)_j² / σ_j² per row: inputs `[B, act_dim]`,
/// output `[B, 1]`.
pub fn kl_same_covariance(mean_a: &Tensor, mean_b: &Tensor, std: &Tensor) -> Result<Tensor> {
    let diff = (mean_a - mean_b)?;
    Ok((diff.sqr()? / std.sqr()?)?
        .sum_keepdim(1)?
        .affine(0.5, 0.0)?)
}

/// One exploration action per row: a = tanh(μ_E + σ_T ε), with `obs [B, obs_dim]` and
/// standard-normal `eps [B, act_dim]`; output `[B, act_dim]`. With β_UB = δ = 0 this is exactly
/// the SAC sample tanh(μ_T + σ_T ε).
pub fn optimistic_action(
    policy: &Policy,
    q1: &Critic,
    q2: &Critic,
    obs: &Tensor,
    eps: &Tensor,
    beta_ub: f64,
    delta: f64,
) -> Result<Tensor> {
    let out = policy.forward_frozen(obs)?;
    let std = out.log_std.exp()?;
    let bound = upper_bound(q1, q2, obs, &out.mean, beta_ub)?;
    let mu_e = shifted_mean(&out.mean, &std, &bound.grad, delta)?;
    Ok((mu_e + (std * eps)?)?.tanh()?)
}
