//! [`Policy`]: the tanh-Gaussian actor, and its tanh-corrected log-probability.

use candle_core::Tensor;
use candle_nn::VarBuilder;

use crate::error::Result;
use crate::mlp::Mlp;

/// ½ ln(2π), the per-dimension constant of a Gaussian log-density.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// π_θ(a|s): `obs → hidden[0] → hidden[1] → (μ_T, log σ_T)`, a = tanh(μ_T + σ_T ε).
///
/// Parameters (under prefix `policy`): `fc1`, `fc2`, `fc3` as in [`Mlp`]; `fc3` has
/// `2·act_dim` outputs, the first `act_dim` are μ_T and the last `act_dim` are log σ_T before
/// clamping to `[log_std_min, log_std_max]` (default [−20, 2], as in the OAC reference and
/// Stable-Baselines3).
#[derive(Debug, Clone)]
pub struct Policy {
    net: Mlp,
    act_dim: usize,
    log_std_min: f64,
    log_std_max: f64,
}

/// The policy's Gaussian in pre-tanh space for B observations.
#[derive(Debug, Clone)]
pub struct PolicyOutput {
    /// μ_T, pre-tanh mean: `[B, act_dim]`.
    pub mean: Tensor,
    /// log σ_T after clamping: `[B, act_dim]`.
    pub log_std: Tensor,
}

/// A reparameterised sample: `action = tanh(μ + σ ε)` and its log-density.
#[derive(Debug, Clone)]
pub struct PolicySample {
    /// a ∈ (−1, 1): `[B, act_dim]`.
    pub action: Tensor,
    /// log π(a|s), tanh-corrected: `[B, 1]`.
    pub log_prob: Tensor,
    /// The deterministic action tanh(μ_T) of the same forward pass: `[B, act_dim]`.
    pub mean_action: Tensor,
}

impl Policy {
    /// Builds the network under `vb` (pass `vb.pp("policy")`).
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: [usize; 2],
        log_std_bounds: (f64, f64),
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(Self {
            net: Mlp::new(obs_dim, hidden, 2 * act_dim, vb)?,
            act_dim,
            log_std_min: log_std_bounds.0,
            log_std_max: log_std_bounds.1,
        })
    }

    /// `obs [B, obs_dim]` → μ_T and clamped log σ_T, each `[B, act_dim]`.
    pub fn forward(&self, obs: &Tensor) -> Result<PolicyOutput> {
        self.split(self.net.forward(obs)?)
    }

    /// As [`Policy::forward`] with the parameters held constant (acting, bootstrap targets).
    pub fn forward_frozen(&self, obs: &Tensor) -> Result<PolicyOutput> {
        self.split(self.net.forward_frozen(obs)?)
    }

    fn split(&self, out: Tensor) -> Result<PolicyOutput> {
        let mean = out.narrow(1, 0, self.act_dim)?;
        let log_std = out
            .narrow(1, self.act_dim, self.act_dim)?
            .clamp(self.log_std_min, self.log_std_max)?;
        Ok(PolicyOutput { mean, log_std })
    }

    /// Reparameterised sample with given standard-normal noise `eps [B, act_dim]`; gradients
    /// flow to the parameters through μ and log σ.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> Result<PolicySample> {
        reparameterise(&self.forward(obs)?, eps)
    }

    /// As [`Policy::sample`] with the parameters held constant.
    pub fn sample_frozen(&self, obs: &Tensor, eps: &Tensor) -> Result<PolicySample> {
        reparameterise(&self.forward_frozen(obs)?, eps)
    }

    /// The deterministic evaluation action tanh(μ_T): `[B, act_dim]`.
    pub fn deterministic(&self, obs: &Tensor) -> Result<Tensor> {
        Ok(self.forward_frozen(obs)?.mean.tanh()?)
    }

    /// |A|.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
}

/// a = tanh(μ + σ ε) and log π(a) from a policy output and noise `eps [B, act_dim]`.
pub fn reparameterise(out: &PolicyOutput, eps: &Tensor) -> Result<PolicySample> {
    let pre_tanh = (&out.mean + out.log_std.exp()?.mul(eps)?)?;
    let log_prob = tanh_gaussian_log_prob(eps, &pre_tanh, &out.log_std)?;
    Ok(PolicySample {
        action: pre_tanh.tanh()?,
        log_prob,
        mean_action: out.mean.tanh()?,
    })
}

/// log π(a) for a = tanh(u), u = μ + σ ε ~ N(μ, σ²), summed over action dimensions: `[B, 1]`.
///
/// `eps`, `pre_tanh` (u) and `log_std` are `[B, act_dim]`. The Gaussian term is written with ε
/// (−½ε² − log σ − ½ ln 2π), which equals log N(u; μ, σ) with the same gradients for fixed ε.
/// The change of variables subtracts log(1 − tanh²u), computed as 2(ln 2 − u − softplus(−2u)),
/// which stays finite where tanh saturates (no 1e-6 fudge).
pub fn tanh_gaussian_log_prob(eps: &Tensor, pre_tanh: &Tensor, log_std: &Tensor) -> Result<Tensor> {
    let gaussian = (eps.sqr()?.affine(-0.5, -HALF_LN_2PI)? - log_std)?;
    let correction = log_one_minus_tanh_sq(pre_tanh)?;
    Ok((gaussian - correction)?.sum_keepdim(1)?)
}

/// log(1 − tanh²u) = 2(ln 2 − u − softplus(−2u)), elementwise.
pub fn log_one_minus_tanh_sq(u: &Tensor) -> Result<Tensor> {
    let softplus = softplus(&u.affine(-2.0, 0.0)?)?;
    Ok((u + softplus)?.affine(-2.0, 2.0 * std::f64::consts::LN_2)?)
}

/// softplus(x) = max(x, 0) + ln(1 + e^(−|x|)), elementwise and overflow-free.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    let tail = x.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    Ok((x.relu()? + tail)?)
}
