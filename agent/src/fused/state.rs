//! Exact resume of a [`FusedLearner`]: beside the 31 tensors of the learner blob, a checkpoint
//! holds the Adam moments of the policy, both critics and log α, named
//! `adam.{policy|q1|q2}.fcN.{weight|bias}.{m|v}` (`[out, in]` like the weights) and
//! `adam.log_alpha.{m|v}` `[1]`, and in the safetensors header (`__metadata__`, key
//! [`AGENT_STATE_KEY`]) a JSON record of the Adam step counts, the update count and the state
//! of the noise RNG (ChaCha8 seed, stream and word position). Restoring it and updating on the
//! same batches gives the same parameters, bit for bit, as the learner that wrote it.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};

use super::{FusedLearner, Net, export_flat, load_flat};
use crate::error::{AgentError, Result};
use crate::weights::{self, LOG_ALPHA, POLICY, Q1, Q2};

/// The header key of the learner's optimiser and RNG state.
pub const AGENT_STATE_KEY: &str = "capture.agent.state";
/// Version of the record under [`AGENT_STATE_KEY`].
const STATE_FORMAT: u32 = 1;
/// Prefix of the Adam moment tensors.
const ADAM: &str = "adam";
/// Suffixes of the first and second moments.
const MOMENTS: [&str; 2] = [".m", ".v"];

/// Adam step counts (they set the bias corrections).
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AdamSteps {
    policy: i32,
    q1: i32,
    q2: i32,
    log_alpha: i32,
}

/// The ChaCha8 noise stream, exactly: seed, stream and the position of its next word.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RngState {
    seed: [u8; 32],
    stream: u64,
    /// A u128, as a decimal string (JSON numbers stop at 2⁶⁴ in most readers).
    word_pos: String,
}

/// What the header records under [`AGENT_STATE_KEY`].
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentState {
    format: u32,
    updates: u64,
    adam_steps: AdamSteps,
    rng: RngState,
}

fn state_error(message: impl std::fmt::Display) -> AgentError {
    AgentError::Weights(format!("checkpoint state: {message}"))
}

/// The `__metadata__` map of a safetensors blob (empty when it has none); a blob that is not
/// safetensors is [`AgentError::Weights`].
pub fn checkpoint_metadata(bytes: &[u8]) -> Result<HashMap<String, String>> {
    let (_, metadata) = SafeTensors::read_metadata(bytes)
        .map_err(|e| AgentError::Weights(format!("not a readable safetensors blob: {e}")))?;
    Ok(metadata.metadata().clone().unwrap_or_default())
}

/// The Adam moments `[m, v]` of `net` loaded from `tensors`, checked finite (and v ≥ 0).
fn load_moments(net: &Net, prefix: &str, tensors: &[(String, Tensor)]) -> Result<[Vec<f32>; 2]> {
    let prefix = format!("{ADAM}.{prefix}");
    let mut moments = [vec![0.0; net.layout.len], vec![0.0; net.layout.len]];
    for (values, suffix) in moments.iter_mut().zip(MOMENTS) {
        load_flat(&net.layout, values, &prefix, suffix, tensors)?;
    }
    check_moments(&prefix, &moments)?;
    Ok(moments)
}

/// Checks Adam moments read from a checkpoint: m finite, v finite and ≥ 0.
pub(crate) fn check_moments(prefix: &str, [m, v]: &[Vec<f32>; 2]) -> Result<()> {
    if let Some(bad) = m.iter().find(|x| !x.is_finite()) {
        return Err(state_error(format!("{prefix} first moment holds {bad}")));
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
        return Err(state_error(format!("{prefix} second moment holds {bad}")));
    }
    Ok(())
}

/// What a checkpoint's header records under [`AGENT_STATE_KEY`], for either learner.
pub(crate) struct TrainingState {
    pub updates: u64,
    /// Adam step counts of the policy, Q1, Q2 and log α.
    pub adam_steps: [i32; 4],
    pub rng: ChaCha8Rng,
}

/// Adds `state`'s record to `metadata` under [`AGENT_STATE_KEY`], which `metadata` must not
/// hold yet.
pub(crate) fn insert_state(
    metadata: &mut HashMap<String, String>,
    state: &TrainingState,
) -> Result<()> {
    let [policy, q1, q2, log_alpha] = state.adam_steps;
    let record = AgentState {
        format: STATE_FORMAT,
        updates: state.updates,
        adam_steps: AdamSteps {
            policy,
            q1,
            q2,
            log_alpha,
        },
        rng: RngState {
            seed: state.rng.get_seed(),
            stream: state.rng.get_stream(),
            word_pos: state.rng.get_word_pos().to_string(),
        },
    };
    let json = serde_json::to_string(&record).map_err(state_error)?;
    if metadata.insert(AGENT_STATE_KEY.to_owned(), json).is_some() {
        return Err(state_error(format!(
            "the caller's metadata may not use the key {AGENT_STATE_KEY}"
        )));
    }
    Ok(())
}

/// The record under [`AGENT_STATE_KEY`] of a checkpoint's `metadata`, checked.
pub(crate) fn read_state(metadata: &HashMap<String, String>) -> Result<TrainingState> {
    let record = metadata.get(AGENT_STATE_KEY).ok_or_else(|| {
        state_error(format!(
            "the blob has no {AGENT_STATE_KEY} record (a weights-only learner blob?)"
        ))
    })?;
    let state: AgentState = serde_json::from_str(record).map_err(state_error)?;
    if state.format != STATE_FORMAT {
        return Err(state_error(format!(
            "format {} (this build reads format {STATE_FORMAT})",
            state.format
        )));
    }
    let steps = &state.adam_steps;
    let adam_steps = [steps.policy, steps.q1, steps.q2, steps.log_alpha];
    if adam_steps.iter().any(|s| *s < 0) {
        return Err(state_error(format!(
            "negative Adam step count in {steps:?}"
        )));
    }
    let word_pos: u128 = state
        .rng
        .word_pos
        .parse()
        .map_err(|e| state_error(format!("rng word_pos {:?}: {e}", state.rng.word_pos)))?;
    let mut rng = ChaCha8Rng::from_seed(state.rng.seed);
    rng.set_stream(state.rng.stream);
    rng.set_word_pos(word_pos);
    Ok(TrainingState {
        updates: state.updates,
        adam_steps,
        rng,
    })
}

impl FusedLearner {
    /// The Adam moments as named CPU tensors (see the module docs for the names).
    pub fn optimizer_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (prefix, net) in [(POLICY, &self.policy), (Q1, &self.q1), (Q2, &self.q2)] {
            let prefix = format!("{ADAM}.{prefix}");
            out.extend(export_flat(&net.layout, &net.adam.m, &prefix, MOMENTS[0])?);
            out.extend(export_flat(&net.layout, &net.adam.v, &prefix, MOMENTS[1])?);
        }
        for (values, suffix) in [&self.alpha_adam.m, &self.alpha_adam.v]
            .into_iter()
            .zip(MOMENTS)
        {
            out.push((
                format!("{ADAM}.{LOG_ALPHA}{suffix}"),
                Tensor::from_vec(values.clone(), 1, &Device::Cpu)?,
            ));
        }
        Ok(out)
    }

    /// A checkpoint blob: the learner blob's tensors, the Adam moments, and in the header
    /// `metadata` plus the optimiser and RNG record under [`AGENT_STATE_KEY`] (which
    /// `metadata` must not hold).
    pub fn checkpoint_bytes(&self, mut metadata: HashMap<String, String>) -> Result<Vec<u8>> {
        let state = TrainingState {
            updates: self.updates,
            adam_steps: [
                self.policy.adam.step,
                self.q1.adam.step,
                self.q2.adam.step,
                self.alpha_adam.step,
            ],
            rng: self.rng.clone(),
        };
        insert_state(&mut metadata, &state)?;
        let mut tensors = self.tensors()?;
        tensors.extend(self.optimizer_tensors()?);
        weights::to_safetensors_with_metadata(&tensors, Some(metadata))
    }

    /// Restores everything [`checkpoint_bytes`](Self::checkpoint_bytes) wrote and returns the
    /// header's metadata. A blob without the optimiser record (a plain learner blob), a
    /// missing tensor, a wrong shape (another network size) or a non-finite moment is
    /// [`AgentError::Weights`] and leaves the learner as it was.
    pub fn restore_checkpoint(&mut self, bytes: &[u8]) -> Result<HashMap<String, String>> {
        let metadata = checkpoint_metadata(bytes)?;
        let state = read_state(&metadata)?;
        let tensors: Vec<(String, Tensor)> = weights::from_safetensors(bytes, &Device::Cpu)?
            .into_iter()
            .map(|(n, t)| Ok((n, t.to_dtype(candle_core::DType::F32)?)))
            .collect::<Result<_>>()?;
        let policy = load_moments(&self.policy, POLICY, &tensors)?;
        let q1 = load_moments(&self.q1, Q1, &tensors)?;
        let q2 = load_moments(&self.q2, Q2, &tensors)?;
        let mut alpha = [Vec::new(), Vec::new()];
        for (values, suffix) in alpha.iter_mut().zip(MOMENTS) {
            let name = format!("{ADAM}.{LOG_ALPHA}{suffix}");
            let tensor = tensors
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| t)
                .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
            if tensor.dims() != [1] {
                return Err(AgentError::Weights(format!(
                    "tensor {name} has shape {:?}, expected [1]",
                    tensor.dims()
                )));
            }
            *values = tensor.to_vec1::<f32>()?;
        }
        check_moments(&format!("{ADAM}.{LOG_ALPHA}"), &alpha)?;
        // Everything is read and checked: only now does the learner change.
        self.load_bytes(bytes)?;
        let [policy_step, q1_step, q2_step, alpha_step] = state.adam_steps;
        for (net, [m, v], step) in [
            (&mut self.policy, policy, policy_step),
            (&mut self.q1, q1, q1_step),
            (&mut self.q2, q2, q2_step),
        ] {
            (net.adam.m, net.adam.v, net.adam.step) = (m, v, step);
        }
        let [m, v] = alpha;
        (self.alpha_adam.m, self.alpha_adam.v) = (m, v);
        self.alpha_adam.step = alpha_step;
        self.rng = state.rng;
        self.updates = state.updates;
        Ok(metadata)
    }
}
