//! [`Batch`]: a minibatch of transitions as named f32 columns.

use candle_core::{Device, Tensor};

use crate::config::Dims;
use crate::error::{AgentError, Result};

/// B transitions (s, a, r, s', terminated), each column flat and row-major, with optional expert
/// labels for behaviour cloning.
///
/// Only true terminations mask the bootstrap: a transition cut by a time limit (truncation) has
/// `terminated = 0` and `next_obs` = the real final observation.
///
/// `expert_action` and `expert_weight` are either both empty (no labels) or both full: â, what
/// an expert would have commanded in s (not necessarily the action taken, as in DAgger, Ross et
/// al. 2011), and w ∈ [0, 1] per action dimension, how much each entry of the label counts (0:
/// none; the capture task weighs the finger entries 0 during the approach, where the
/// environment holds the hand open whatever the action says). They feed
/// only the behaviour-cloning term of the policy loss (`OacConfig::bc_weight`); the critics and
/// the policy's input never see them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// s: `[B, obs_dim]`.
    pub obs: Vec<f32>,
    /// a (in [−1, 1] after tanh): `[B, act_dim]`.
    pub action: Vec<f32>,
    /// r: `[B]`.
    pub reward: Vec<f32>,
    /// s': `[B, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// 1.0 where s' is terminal (no bootstrap), 0.0 otherwise, truncations included: `[B]`.
    pub terminated: Vec<f32>,
    /// â, the expert's action in s: `[B, act_dim]`, or empty.
    pub expert_action: Vec<f32>,
    /// w, the weight of each label entry in [0, 1]: `[B, act_dim]`, or empty.
    pub expert_weight: Vec<f32>,
}

/// A validated batch on a device: `obs`/`next_obs` `[B, obs_dim]`, `action` `[B, act_dim]`,
/// `reward`/`terminated` `[B, 1]`.
#[derive(Debug, Clone)]
pub struct BatchTensors {
    /// `[B, obs_dim]`.
    pub obs: Tensor,
    /// `[B, act_dim]`.
    pub action: Tensor,
    /// `[B, 1]`.
    pub reward: Tensor,
    /// `[B, obs_dim]`.
    pub next_obs: Tensor,
    /// `[B, 1]`.
    pub terminated: Tensor,
    /// (â `[B, act_dim]`, w `[B, act_dim]`) where the batch has expert labels.
    pub expert: Option<(Tensor, Tensor)>,
}

/// Extras per row that carry an expert label in the replay (`capture_replay`'s `extras`
/// column): â (`act_dim` values), then w (`act_dim` values). The actor writes this layout and
/// [`Batch::set_expert_extras`] reads it.
pub const fn expert_extras_dim(dims: Dims) -> usize {
    2 * dims.act_dim
}

impl Batch {
    /// Fills `expert_action` and `expert_weight` from `extras` rows laid out as
    /// [`expert_extras_dim`]: `[B, 2·act_dim]`, each row â then w.
    pub fn set_expert_extras(&mut self, extras: &[f32], dims: Dims) -> Result<()> {
        let width = expert_extras_dim(dims);
        let rows = self.len();
        if extras.len() != rows * width {
            return Err(AgentError::Shape {
                column: "extras",
                expected: rows * width,
                got: extras.len(),
            });
        }
        self.expert_action = Vec::with_capacity(rows * dims.act_dim);
        self.expert_weight = Vec::with_capacity(rows * dims.act_dim);
        for row in extras.chunks_exact(width) {
            self.expert_action.extend_from_slice(&row[..dims.act_dim]);
            self.expert_weight.extend_from_slice(&row[dims.act_dim..]);
        }
        Ok(())
    }

    /// B, the number of transitions (the length of `reward`).
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether the batch holds no transitions.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Whether the batch carries expert labels.
    pub fn has_expert(&self) -> bool {
        !self.expert_weight.is_empty()
    }

    /// Checks every column's length against `dims`, that all values are finite, that
    /// `terminated` holds only 0 or 1, and that the expert columns are both empty or both full
    /// with weights in [0, 1].
    pub fn validate(&self, dims: Dims) -> Result<()> {
        let rows = self.len();
        if rows == 0 {
            return Err(AgentError::Empty("batch"));
        }
        let columns: [(&'static str, &[f32], usize); 5] = [
            ("obs", &self.obs, rows * dims.obs_dim),
            ("action", &self.action, rows * dims.act_dim),
            ("reward", &self.reward, rows),
            ("next_obs", &self.next_obs, rows * dims.obs_dim),
            ("terminated", &self.terminated, rows),
        ];
        check_columns(&columns)?;
        if let Some((index, &value)) = self
            .terminated
            .iter()
            .enumerate()
            .find(|(_, flag)| **flag != 0.0 && **flag != 1.0)
        {
            return Err(AgentError::NotAFlag { index, value });
        }
        if self.expert_action.is_empty() && self.expert_weight.is_empty() {
            return Ok(());
        }
        check_columns(&[
            ("expert_action", &self.expert_action, rows * dims.act_dim),
            ("expert_weight", &self.expert_weight, rows * dims.act_dim),
        ])?;
        if let Some((index, &value)) = self
            .expert_weight
            .iter()
            .enumerate()
            .find(|(_, w)| !(0.0..=1.0).contains(*w))
        {
            return Err(AgentError::NotAWeight { index, value });
        }
        Ok(())
    }

    /// Validates, then copies the columns to `device` as tensors.
    pub fn to_tensors(&self, dims: Dims, device: &Device) -> Result<BatchTensors> {
        self.validate(dims)?;
        let rows = self.len();
        Ok(BatchTensors {
            obs: Tensor::from_slice(&self.obs, (rows, dims.obs_dim), device)?,
            action: Tensor::from_slice(&self.action, (rows, dims.act_dim), device)?,
            reward: Tensor::from_slice(&self.reward, (rows, 1), device)?,
            next_obs: Tensor::from_slice(&self.next_obs, (rows, dims.obs_dim), device)?,
            terminated: Tensor::from_slice(&self.terminated, (rows, 1), device)?,
            expert: if self.has_expert() {
                Some((
                    Tensor::from_slice(&self.expert_action, (rows, dims.act_dim), device)?,
                    Tensor::from_slice(&self.expert_weight, (rows, dims.act_dim), device)?,
                ))
            } else {
                None
            },
        })
    }
}

/// Checks each `(name, values, expected length)`: the length, then that every value is finite.
fn check_columns(columns: &[(&'static str, &[f32], usize)]) -> Result<()> {
    for &(column, values, expected) in columns {
        if values.len() != expected {
            return Err(AgentError::Shape {
                column,
                expected,
                got: values.len(),
            });
        }
        check_finite(column, values)?;
    }
    Ok(())
}

/// Fails with [`AgentError::NonFinite`] at the first NaN or infinity.
pub(crate) fn check_finite(column: &'static str, values: &[f32]) -> Result<()> {
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((index, &value)) => Err(AgentError::NonFinite {
            column,
            index,
            value,
        }),
        None => Ok(()),
    }
}
