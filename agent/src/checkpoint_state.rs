//! The training state a learner checkpoint carries, in the format both learners (the candle
//! [`crate::Learner`] and the [`crate::FusedLearner`]) write and read: beside the 31 tensors of
//! the learner blob, a checkpoint holds the Adam moments of the policy, both critics and log α, named
//! `adam.{policy|q1|q2}.fcN.{weight|bias}.{m|v}` (`[out, in]` like the weights) and
//! `adam.log_alpha.{m|v}` `[1]`, and in the safetensors header (`__metadata__`, key
//! [`AGENT_STATE_KEY`]) a JSON record of the Adam step counts, the update count and the state
//! of the noise RNG (ChaCha8 seed, stream and word position). Restoring it and updating on the
//! same batches gives the same parameters, bit for bit, as the learner that wrote it.
//!
//! Each learner writes its own tensors; this module holds the names and the header record.

use std::collections::HashMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::SafeTensors;
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, Result};

/// The header key of the learner's optimiser and RNG state.
pub const AGENT_STATE_KEY: &str = "capture.agent.state";
/// The header key of the run manifest (the `config.json` of the run that wrote the file, as
/// JSON): with it a checkpoint file says by itself which network sizes (`oac`), action space
/// and robot (`train_task`) and base network (`base_policy`) its policy was trained with.
pub const RUN_CONFIG_KEY: &str = "capture.run_config";
/// Version of the record under [`AGENT_STATE_KEY`].
const STATE_FORMAT: u32 = 1;
/// Prefix of the Adam moment tensors.
pub(crate) const ADAM: &str = "adam";
/// Suffixes of the first and second moments.
pub(crate) const MOMENTS: [&str; 2] = [".m", ".v"];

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
