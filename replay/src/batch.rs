//! [`Transitions`]: decoded, validated columns of a batch, and the conversion
//! from and to the wire [`TransitionBatch`].

use bytes::Bytes;
use capture_proto::TRANSITION_SPEC_VERSION;
use capture_proto::columns::{F32_BYTES, pack_f32, unpack_f32_into};
use capture_proto::replay::v1::TransitionBatch;

use crate::error::ReplayError;

/// What a batch must match to be accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchLimits {
    /// Accepted `spec_version`.
    pub spec_version: u32,
    /// Accepted `obs_dim`.
    pub obs_dim: u32,
    /// Accepted `act_dim`.
    pub act_dim: u32,
    /// Largest accepted `count`.
    pub max_batch: u32,
}

impl BatchLimits {
    /// Limits of the current spec version for the given dimensions.
    pub fn new(obs_dim: u32, act_dim: u32, max_batch: u32) -> Self {
        Self {
            spec_version: TRANSITION_SPEC_VERSION,
            obs_dim,
            act_dim,
            max_batch,
        }
    }
}

/// Columns of `count` transitions; row `i` of `obs` is
/// `obs[i * obs_dim..(i + 1) * obs_dim]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transitions {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// `count * obs_dim` observations before the action.
    pub obs: Vec<f32>,
    /// `count * act_dim` actions.
    pub action: Vec<f32>,
    /// `count` rewards.
    pub reward: Vec<f32>,
    /// `count * obs_dim` observations after the action.
    pub next_obs: Vec<f32>,
    /// `count` flags, 1.0 where the episode terminated.
    pub terminated: Vec<f32>,
    /// `count` flags, 1.0 where the episode was truncated.
    pub truncated: Vec<f32>,
}

/// One transition, borrowed, for [`Transitions::push`].
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// Observation before the action, `obs_dim` values.
    pub obs: &'a [f32],
    /// Action, `act_dim` values.
    pub action: &'a [f32],
    /// Reward.
    pub reward: f32,
    /// Observation after the action, `obs_dim` values.
    pub next_obs: &'a [f32],
    /// True at a real end of the task.
    pub terminated: bool,
    /// True at a time limit or other cut.
    pub truncated: bool,
}

impl Transitions {
    /// An empty batch of the given dimensions.
    pub fn with_capacity(obs_dim: usize, act_dim: usize, count: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(count * obs_dim),
            action: Vec::with_capacity(count * act_dim),
            reward: Vec::with_capacity(count),
            next_obs: Vec::with_capacity(count * obs_dim),
            terminated: Vec::with_capacity(count),
            truncated: Vec::with_capacity(count),
        }
    }

    /// Number of transitions.
    pub fn count(&self) -> usize {
        self.reward.len()
    }

    /// Appends one transition; refuses slices of the wrong length.
    pub fn push(&mut self, transition: Transition<'_>) -> Result<(), ReplayError> {
        let dimension = |field, got: usize, expected: usize| ReplayError::Dimension {
            field,
            got: u32::try_from(got).unwrap_or(u32::MAX),
            expected: u32::try_from(expected).unwrap_or(u32::MAX),
        };
        if transition.obs.len() != self.obs_dim {
            return Err(dimension("obs_dim", transition.obs.len(), self.obs_dim));
        }
        if transition.next_obs.len() != self.obs_dim {
            return Err(dimension(
                "obs_dim",
                transition.next_obs.len(),
                self.obs_dim,
            ));
        }
        if transition.action.len() != self.act_dim {
            return Err(dimension("act_dim", transition.action.len(), self.act_dim));
        }
        self.obs.extend_from_slice(transition.obs);
        self.action.extend_from_slice(transition.action);
        self.reward.push(transition.reward);
        self.next_obs.extend_from_slice(transition.next_obs);
        self.terminated.push(flag(transition.terminated));
        self.truncated.push(flag(transition.truncated));
        Ok(())
    }

    /// Packs the columns into the wire message.
    pub fn to_proto(&self) -> TransitionBatch {
        let to_u32 = |value: usize| u32::try_from(value).unwrap_or(u32::MAX);
        TransitionBatch {
            spec_version: TRANSITION_SPEC_VERSION,
            obs_dim: to_u32(self.obs_dim),
            act_dim: to_u32(self.act_dim),
            count: to_u32(self.count()),
            obs: Bytes::from(pack_f32(&self.obs)),
            action: Bytes::from(pack_f32(&self.action)),
            reward: Bytes::from(pack_f32(&self.reward)),
            next_obs: Bytes::from(pack_f32(&self.next_obs)),
            terminated: Bytes::from(pack_f32(&self.terminated)),
            truncated: Bytes::from(pack_f32(&self.truncated)),
        }
    }

    /// Decodes and validates a wire batch. Every check runs before anything is
    /// returned, so a refused batch leaves no trace: spec version, dimensions,
    /// `count` in `1..=max_batch`, byte lengths, finite values, 0/1 flags.
    pub fn from_proto(batch: &TransitionBatch, limits: &BatchLimits) -> Result<Self, ReplayError> {
        if batch.spec_version != limits.spec_version {
            return Err(ReplayError::SpecVersion {
                got: batch.spec_version,
                expected: limits.spec_version,
            });
        }
        if batch.obs_dim != limits.obs_dim {
            return Err(ReplayError::Dimension {
                field: "obs_dim",
                got: batch.obs_dim,
                expected: limits.obs_dim,
            });
        }
        if batch.act_dim != limits.act_dim {
            return Err(ReplayError::Dimension {
                field: "act_dim",
                got: batch.act_dim,
                expected: limits.act_dim,
            });
        }
        if batch.count == 0 {
            return Err(ReplayError::EmptyBatch);
        }
        if batch.count > limits.max_batch {
            return Err(ReplayError::BatchTooLarge {
                count: batch.count,
                max: limits.max_batch,
            });
        }
        let columns: [(&'static str, &Bytes, u32); 6] = [
            ("obs", &batch.obs, batch.obs_dim),
            ("action", &batch.action, batch.act_dim),
            ("reward", &batch.reward, 1),
            ("next_obs", &batch.next_obs, batch.obs_dim),
            ("terminated", &batch.terminated, 1),
            ("truncated", &batch.truncated, 1),
        ];
        for (column, bytes, width) in columns {
            let expected = u64::from(batch.count) * u64::from(width) * F32_BYTES as u64;
            if bytes.len() as u64 != expected {
                return Err(ReplayError::ColumnLength {
                    column,
                    got: bytes.len(),
                    expected,
                    count: batch.count,
                    width,
                });
            }
        }
        let count = batch.count as usize;
        let mut transitions =
            Self::with_capacity(batch.obs_dim as usize, batch.act_dim as usize, count);
        decode_finite("obs", &batch.obs, transitions.obs_dim, &mut transitions.obs)?;
        decode_finite(
            "action",
            &batch.action,
            transitions.act_dim,
            &mut transitions.action,
        )?;
        decode_finite("reward", &batch.reward, 1, &mut transitions.reward)?;
        decode_finite(
            "next_obs",
            &batch.next_obs,
            transitions.obs_dim,
            &mut transitions.next_obs,
        )?;
        decode_flags("terminated", &batch.terminated, &mut transitions.terminated)?;
        decode_flags("truncated", &batch.truncated, &mut transitions.truncated)?;
        Ok(transitions)
    }
}

fn flag(value: bool) -> f32 {
    if value { 1.0 } else { 0.0 }
}

fn decode_finite(
    column: &'static str,
    bytes: &[u8],
    width: usize,
    values: &mut Vec<f32>,
) -> Result<(), ReplayError> {
    let ragged = |_| ReplayError::ColumnLength {
        column,
        got: bytes.len(),
        expected: 0,
        count: 0,
        width: 0,
    };
    unpack_f32_into(bytes, values).map_err(ragged)?;
    if let Some(position) = values.iter().position(|value| !value.is_finite()) {
        return Err(ReplayError::NonFinite {
            column,
            row: position / width.max(1),
            element: position % width.max(1),
            value: values[position],
        });
    }
    Ok(())
}

fn decode_flags(
    column: &'static str,
    bytes: &[u8],
    values: &mut Vec<f32>,
) -> Result<(), ReplayError> {
    decode_finite(column, bytes, 1, values)?;
    if let Some(row) = values
        .iter()
        .position(|&value| value != 0.0 && value != 1.0)
    {
        return Err(ReplayError::FlagNotBinary {
            column,
            row,
            value: values[row],
        });
    }
    Ok(())
}
