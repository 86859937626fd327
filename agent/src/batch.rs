//! [`Batch`]: a minibatch of transitions as named f32 columns.

use candle_core::{Device, Tensor};

use crate::config::Dims;
use crate::error::{AgentError, Result};

/// B transitions (s, a, r, s', terminated), each column flat and row-major.
///
/// Only true terminations mask the bootstrap: a transition cut by a time limit (truncation) has
/// `terminated = 0` and `next_obs` = the real final observation.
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
}

impl Batch {
    /// B, the number of transitions (the length of `reward`).
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether the batch holds no transitions.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Checks every column's length against `dims`, that all values are finite and that
    /// `terminated` holds only 0 or 1.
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
        for (column, values, expected) in columns {
            if values.len() != expected {
                return Err(AgentError::Shape {
                    column,
                    expected,
                    got: values.len(),
                });
            }
            check_finite(column, values)?;
        }
        if let Some((index, &value)) = self
            .terminated
            .iter()
            .enumerate()
            .find(|(_, flag)| **flag != 0.0 && **flag != 1.0)
        {
            return Err(AgentError::NotAFlag { index, value });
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
        })
    }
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
