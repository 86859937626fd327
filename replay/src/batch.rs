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
    /// Accepted `extras_dim`; 0 accepts no extras.
    pub extras_dim: u32,
    /// Largest accepted `count`.
    pub max_batch: u32,
}

impl BatchLimits {
    /// Limits of the current spec version for the given dimensions, with no
    /// extras (`extras_dim` 0).
    pub fn new(obs_dim: u32, act_dim: u32, max_batch: u32) -> Self {
        Self::with_extras(obs_dim, act_dim, 0, max_batch)
    }

    /// Limits of the current spec version for the given dimensions, with
    /// `extras_dim` extras per row.
    pub fn with_extras(obs_dim: u32, act_dim: u32, extras_dim: u32, max_batch: u32) -> Self {
        Self {
            spec_version: TRANSITION_SPEC_VERSION,
            obs_dim,
            act_dim,
            extras_dim,
            max_batch,
        }
    }
}

/// Columns of `count` transitions; row `i` of `obs` is
/// `obs[i * obs_dim..(i + 1) * obs_dim]`.
///
/// `extras` are per-row values the learner may train on that are not part of
/// the observation the policy sees — for example an expert's action label for
/// behaviour cloning, or privileged simulator state for an asymmetric critic.
/// The replay stores them without reading them; `extras_dim` 0 means none.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transitions {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Extras length; 0 when the rows carry none.
    pub extras_dim: usize,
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
    /// `count * extras_dim` extras; empty when `extras_dim` is 0.
    pub extras: Vec<f32>,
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
    /// Extras of the row, `extras_dim` values (`&[]` when `extras_dim` is 0).
    pub extras: &'a [f32],
}

impl Transitions {
    /// An empty batch of the given dimensions with no extras (`extras_dim` 0),
    /// room for `count` rows.
    pub fn with_capacity(obs_dim: usize, act_dim: usize, count: usize) -> Self {
        Self::with_extras(obs_dim, act_dim, 0, count)
    }

    /// An empty batch of the given dimensions with `extras_dim` extras per
    /// row, room for `count` rows.
    pub fn with_extras(obs_dim: usize, act_dim: usize, extras_dim: usize, count: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            extras_dim,
            obs: Vec::with_capacity(count * obs_dim),
            action: Vec::with_capacity(count * act_dim),
            reward: Vec::with_capacity(count),
            next_obs: Vec::with_capacity(count * obs_dim),
            terminated: Vec::with_capacity(count),
            truncated: Vec::with_capacity(count),
            extras: Vec::with_capacity(count * extras_dim),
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
        if transition.extras.len() != self.extras_dim {
            return Err(dimension(
                "extras_dim",
                transition.extras.len(),
                self.extras_dim,
            ));
        }
        self.obs.extend_from_slice(transition.obs);
        self.action.extend_from_slice(transition.action);
        self.reward.push(transition.reward);
        self.next_obs.extend_from_slice(transition.next_obs);
        self.terminated.push(flag(transition.terminated));
        self.truncated.push(flag(transition.truncated));
        self.extras.extend_from_slice(transition.extras);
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
            extras_dim: to_u32(self.extras_dim),
            extras: Bytes::from(pack_f32(&self.extras)),
        }
    }

    /// Decodes and validates a wire batch. Every check runs before anything is
    /// returned, so a refused batch leaves no trace: spec version, dimensions,
    /// `count` in `1..=max_batch`, byte lengths (`extras` included, empty when
    /// `extras_dim` is 0), finite values, 0/1 flags.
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
        if batch.extras_dim != limits.extras_dim {
            return Err(ReplayError::Dimension {
                field: "extras_dim",
                got: batch.extras_dim,
                expected: limits.extras_dim,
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
        let columns: [(&'static str, &Bytes, u32); 7] = [
            ("obs", &batch.obs, batch.obs_dim),
            ("action", &batch.action, batch.act_dim),
            ("reward", &batch.reward, 1),
            ("next_obs", &batch.next_obs, batch.obs_dim),
            ("terminated", &batch.terminated, 1),
            ("truncated", &batch.truncated, 1),
            ("extras", &batch.extras, batch.extras_dim),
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
        let mut transitions = Self::with_extras(
            batch.obs_dim as usize,
            batch.act_dim as usize,
            batch.extras_dim as usize,
            count,
        );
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
        decode_finite(
            "extras",
            &batch.extras,
            transitions.extras_dim,
            &mut transitions.extras,
        )?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn row(extras: &[f32]) -> Transition<'_> {
        Transition {
            obs: &[0.5, -0.5],
            action: &[0.25],
            reward: 1.0,
            next_obs: &[0.0, 1.0],
            terminated: false,
            truncated: true,
            extras,
        }
    }

    #[test]
    fn a_row_with_the_wrong_extras_length_is_refused() {
        let mut batch = Transitions::with_extras(2, 1, 2, 1);
        let pushed = batch.push(row(&[1.0]));
        assert!(
            matches!(
                pushed,
                Err(ReplayError::Dimension {
                    field: "extras_dim",
                    got: 1,
                    expected: 2
                })
            ),
            "{pushed:?}"
        );
        let mut without = Transitions::with_capacity(2, 1, 1);
        assert!(without.push(row(&[1.0])).is_err());
        assert_eq!((batch.count(), without.count()), (0, 0));
        assert!(batch.obs.is_empty() && batch.extras.is_empty());
    }

    #[test]
    fn extras_survive_encoding_and_decoding() -> Result<(), ReplayError> {
        let mut batch = Transitions::with_extras(2, 1, 3, 2);
        batch.push(row(&[1.0, 2.0, 3.0]))?;
        batch.push(row(&[-4.0, 5.5, 0.0]))?;
        let wire = batch.to_proto();
        assert_eq!((wire.extras_dim, wire.extras.len()), (3, 2 * 3 * F32_BYTES));
        let decoded = Transitions::from_proto(&wire, &BatchLimits::with_extras(2, 1, 3, 8))?;
        assert_eq!(decoded, batch);
        Ok(())
    }

    #[test]
    fn a_batch_without_extras_sends_an_empty_column() -> Result<(), ReplayError> {
        let mut batch = Transitions::with_capacity(2, 1, 1);
        batch.push(row(&[]))?;
        let wire = batch.to_proto();
        assert_eq!((wire.extras_dim, wire.extras.len()), (0, 0));
        assert_eq!(
            Transitions::from_proto(&wire, &BatchLimits::new(2, 1, 8))?,
            batch
        );
        Ok(())
    }
}
