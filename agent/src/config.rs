//! [`OacConfig`]: every hyperparameter of the agent in one typed, documented struct, and the two
//! [`Preset`]s.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};

/// Sizes fixed by the environment, not by the hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dims {
    /// Observation length (66 for the capture task, `capture_sim::task::OBS_DIM`).
    pub obs_dim: usize,
    /// Action length |A| (14 for the capture task: 6 arm joints and 8 finger joints).
    pub act_dim: usize,
}

/// The capture task's sizes: obs 66, act 14. The agent does not depend on capture-sim;
/// `tests/tests/dims.rs` keeps the two equal.
pub const CAPTURE_DIMS: Dims = Dims {
    obs_dim: 66,
    act_dim: 14,
};

/// All OAC hyperparameters (paper §3.3–3.4, Table 2; Ciosek et al. 2019).
///
/// Every field is required in a config file except `target_entropy`; unknown fields are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OacConfig {
    /// Widths of the two hidden ReLU layers of the policy and of each critic.
    pub hidden_sizes: [usize; 2],
    /// η1: Adam learning rate of the policy.
    pub policy_lr: f64,
    /// η2: Adam learning rate of both critics (one optimiser over Q1 and Q2).
    pub critic_lr: f64,
    /// Adam learning rate of log α.
    pub alpha_lr: f64,
    /// γ: reward discount factor.
    pub gamma: f64,
    /// τ: Polyak coefficient, w̄ ← τ w + (1 − τ) w̄.
    pub tau: f64,
    /// m: transitions per update.
    pub batch_size: usize,
    /// N: replay buffer capacity in transitions.
    pub buffer_capacity: usize,
    /// Target entropy of the temperature loss; `None` means −|A|.
    #[serde(default)]
    pub target_entropy: Option<f64>,
    /// α at the start; the learner stores log α.
    pub initial_alpha: f64,
    /// β_UB: weight of σ_Q in Q_UB = μ_Q + β_UB σ_Q (0 turns optimism off).
    pub beta_ub: f64,
    /// δ: KL budget of the exploration shift, KL(N(μ_E, Σ) ‖ N(μ_T, Σ)) = δ (0 turns the shift off).
    pub delta: f64,
    /// Environment steps with uniformly random actions before the first update (the replay
    /// buffer's pre-training fill).
    pub warmup_steps: usize,
    /// K: training episodes.
    pub episodes: usize,
    /// Lower clamp of the policy's log σ (pre-tanh).
    pub log_std_min: f64,
    /// Upper clamp of the policy's log σ (pre-tanh).
    pub log_std_max: f64,
    /// Seed of parameter initialisation and of all noise the agent draws.
    pub seed: u64,
    /// When set, the policy's output layer starts at zero weights with bias 0 for μ_T and this
    /// value for log σ_T, so that the untrained policy is N(0, e^v) in every state and its
    /// deterministic action tanh(μ_T) is exactly 0: a residual policy starts as its base
    /// (Silver et al. 2018). `None` (the default) draws the layer like the others.
    #[serde(default)]
    pub initial_log_std: Option<f64>,
    /// Updates at the start in which only the critics (and their targets) learn; the policy
    /// and α stay as they are, so that the critics have learned the value of acting with it
    /// before the policy follows their gradient (the critic burn-in of residual RL). 0 (the
    /// default) updates everything from the first step.
    #[serde(default)]
    pub critic_burn_in_updates: u64,
    /// λ_a: weight of mean ‖a‖² added to the policy loss. In a residual action space a = 0 is
    /// the base controller, so this keeps the policy near it unless the critics pay for the
    /// difference (the behaviour-cloning term of TD3+BC, Fujimoto & Gu 2021, with the base as
    /// the demonstrator). 0 (the default) is the plain loss of eq. (12).
    #[serde(default)]
    pub action_penalty: f64,
    /// λ_BC: weight of the behaviour-cloning term added to the policy loss on rows with expert
    /// labels (`Batch::expert_action`), λ_BC · q̄ · mean_r w_r ‖tanh(μ_T(s_r)) − â_r‖², with
    /// q̄ = max(1, mean |Q_LB(s, a_π)|) held constant, so that the term keeps its weight
    /// against the critics' as their values grow (TD3+BC, Fujimoto & Gu 2021, whose α = 2.5
    /// is λ_BC = 0.4). It pulls the deterministic action the evaluator takes towards the
    /// expert's while the RL terms keep shaping it. 0 (the default) is the plain loss.
    #[serde(default)]
    pub bc_weight: f64,
}

/// The named hyperparameter sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Table 2 of Peng & Wang (2024), with the OAC reference β_UB and δ (Table 2 omits them).
    Paper,
    /// The defaults of microsoft/oac-explore (Ciosek et al. 2019).
    OacReference,
}

impl Preset {
    /// Every preset, for listings.
    pub const ALL: [Preset; 2] = [Preset::Paper, Preset::OacReference];

    /// The preset's name as written in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::OacReference => "oac-reference",
        }
    }

    /// The preset's configuration.
    pub fn config(self) -> OacConfig {
        match self {
            Preset::Paper => OacConfig::paper(),
            Preset::OacReference => OacConfig::oac_reference(),
        }
    }
}

impl FromStr for Preset {
    type Err = AgentError;

    fn from_str(name: &str) -> Result<Self> {
        Preset::ALL
            .into_iter()
            .find(|preset| preset.name() == name)
            .ok_or_else(|| AgentError::UnknownPreset(name.to_owned()))
    }
}

/// β_UB of the OAC reference implementation (Ciosek et al. 2019, Humanoid setting).
pub const OAC_REFERENCE_BETA_UB: f64 = 4.66;
/// δ of the OAC reference implementation.
pub const OAC_REFERENCE_DELTA: f64 = 23.53;

impl OacConfig {
    /// Table 2: η1 = η2 = 0.003, γ = 0.99, τ = 0.005, m = 256, N = 10⁶, K = 3500.
    ///
    /// Choices where the paper is silent: β_UB = 4.66 and δ = 23.53 (the OAC reference values),
    /// α's learning rate equal to η1 (as the OAC reference trainer does), α₀ = 1, target entropy
    /// −|A| (§3.4 calls ν "typically the dimensionality of the action space"), 10 000 random
    /// warm-up steps (the OAC reference pre-training count), log σ ∈ [−20, 2].
    pub fn paper() -> Self {
        Self {
            hidden_sizes: [256, 256],
            policy_lr: 0.003,
            critic_lr: 0.003,
            alpha_lr: 0.003,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            buffer_capacity: 1_000_000,
            target_entropy: None,
            initial_alpha: 1.0,
            beta_ub: OAC_REFERENCE_BETA_UB,
            delta: OAC_REFERENCE_DELTA,
            warmup_steps: 10_000,
            episodes: 3500,
            log_std_min: -20.0,
            log_std_max: 2.0,
            seed: 0,
            initial_log_std: None,
            critic_burn_in_updates: 0,
            action_penalty: 0.0,
            bc_weight: 0.0,
        }
    }

    /// microsoft/oac-explore defaults: all learning rates 3e-4, β_UB = 4.66, δ = 23.53,
    /// 10 000 warm-up steps; the rest as [`OacConfig::paper`].
    pub fn oac_reference() -> Self {
        Self {
            policy_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            ..Self::paper()
        }
    }

    /// The temperature loss's target entropy: `target_entropy`, or −|A| when it is `None`.
    pub fn target_entropy_for(&self, act_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(act_dim as f64))
    }

    /// Checks ranges; the learner calls this before building anything.
    pub fn validate(&self) -> Result<()> {
        let fail = |message: String| Err(AgentError::Config(message));
        if self.hidden_sizes.contains(&0) {
            return fail(format!(
                "hidden_sizes {:?} must be positive",
                self.hidden_sizes
            ));
        }
        for (name, lr) in [
            ("policy_lr", self.policy_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return fail(format!("{name} = {lr} must be positive"));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return fail(format!("gamma = {} must lie in [0, 1]", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return fail(format!("tau = {} must lie in (0, 1]", self.tau));
        }
        if self.batch_size == 0 || self.buffer_capacity < self.batch_size {
            return fail(format!(
                "batch_size = {} must be positive and at most buffer_capacity = {}",
                self.batch_size, self.buffer_capacity
            ));
        }
        if !(self.initial_alpha.is_finite() && self.initial_alpha > 0.0) {
            return fail(format!(
                "initial_alpha = {} must be positive",
                self.initial_alpha
            ));
        }
        if !(self.beta_ub.is_finite() && self.beta_ub >= 0.0) {
            return fail(format!("beta_ub = {} must be ≥ 0", self.beta_ub));
        }
        if !(self.delta.is_finite() && self.delta >= 0.0) {
            return fail(format!("delta = {} must be ≥ 0", self.delta));
        }
        if !(self.log_std_min.is_finite() && self.log_std_min < self.log_std_max) {
            return fail(format!(
                "log_std bounds [{}, {}] must be finite and increasing",
                self.log_std_min, self.log_std_max
            ));
        }
        if let Some(entropy) = self.target_entropy
            && !entropy.is_finite()
        {
            return fail(format!("target_entropy = {entropy} must be finite"));
        }
        if !(self.action_penalty.is_finite() && self.action_penalty >= 0.0) {
            return fail(format!(
                "action_penalty = {} must be finite and ≥ 0",
                self.action_penalty
            ));
        }
        if !(self.bc_weight.is_finite() && self.bc_weight >= 0.0) {
            return fail(format!(
                "bc_weight = {} must be finite and ≥ 0",
                self.bc_weight
            ));
        }
        if let Some(v) = self.initial_log_std
            && !(v.is_finite() && (self.log_std_min..=self.log_std_max).contains(&v))
        {
            return fail(format!(
                "initial_log_std = {v} must be finite and within [{}, {}]",
                self.log_std_min, self.log_std_max
            ));
        }
        Ok(())
    }
}

impl Default for OacConfig {
    /// [`OacConfig::paper`].
    fn default() -> Self {
        Self::paper()
    }
}
