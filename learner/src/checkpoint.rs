//! Learner checkpoints, for an exact resume. `learner.safetensors` is the one file a resume
//! reads: the 31 tensors of the learner blob (every network, the targets and log α, with the
//! documented names, so evaluators and Python read it as before), the Adam moments of the
//! policy, both critics and log α (`adam.q1.fc1.weight.m`, …), and in its header the Adam step
//! counts, the noise RNG's state and the [`Counters`] (see `capture_agent::fused`). It is
//! written to a temporary file, flushed to disk and renamed over the old one, so a kill at any
//! moment leaves either the old checkpoint or the new one, never a mix. `learner.json` repeats
//! the counters for people and tools; it is written after the weights and never read back,
//! except from a checkpoint written before the optimiser state was saved.
//!
//! The `candle` backend ([`save_engine`], [`restore_engine`]) writes and reads the same file,
//! moments and state included, so either backend resumes the other's checkpoint exactly (a
//! checkpoint written before the optimiser state was saved resumes its weights and counters,
//! and Adam and the noise stream start afresh).

use crate::LearnerError;
use crate::engine::Engine;
use capture_agent::FusedLearner;
use capture_agent::Learner;
use capture_agent::checkpoint_state::{AGENT_STATE_KEY, checkpoint_metadata};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use tracing::warn;

/// The header key of the learner's counters.
pub const COUNTERS_KEY: &str = "capture.learner.counters";

/// The counters saved with the weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    pub updates: u64,
    pub version: u64,
    pub seed: u64,
}

fn error(path: &Path, message: impl ToString) -> LearnerError {
    LearnerError::Checkpoint {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

pub fn weights_path(dir: &Path) -> PathBuf {
    dir.join("learner.safetensors")
}

pub fn counters_path(dir: &Path) -> PathBuf {
    dir.join("learner.json")
}

/// Writes `bytes` to `path` through `path.tmp`: written, synced, renamed, and the directory
/// synced, so that `path` holds either its old or its new content.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
    let mut name = path.as_os_str().to_owned();
    name.push(".tmp");
    let temporary = PathBuf::from(name);
    let mut file = std::fs::File::create(&temporary).map_err(|e| error(&temporary, e))?;
    file.write_all(bytes).map_err(|e| error(&temporary, e))?;
    file.sync_all().map_err(|e| error(&temporary, e))?;
    drop(file);
    std::fs::rename(&temporary, path).map_err(|e| error(path, e))?;
    if let Some(dir) = path.parent()
        && let Ok(dir) = std::fs::File::open(dir)
    {
        // Makes the rename durable; a file system that cannot sync a directory still renamed.
        let _ = dir.sync_all();
    }
    Ok(())
}

/// Writes the checkpoint of `learner` and `counters` into `dir`.
pub fn save(dir: &Path, learner: &FusedLearner, counters: &Counters) -> Result<(), LearnerError> {
    save_with(dir, counters, &BTreeMap::new(), |metadata| {
        learner.checkpoint_bytes(metadata)
    })
}

/// Writes the checkpoint of whichever learner `engine` runs.
pub fn save_engine(dir: &Path, engine: &Engine, counters: &Counters) -> Result<(), LearnerError> {
    save_engine_with(dir, engine, counters, &BTreeMap::new())
}

/// Refuses `LearnerConfig::checkpoint_metadata` that would take the keys of the checkpoint's
/// own records (the counters and the optimiser state); checked once, when the learner starts.
pub(crate) fn check_extra_metadata(extra: &BTreeMap<String, String>) -> Result<(), LearnerError> {
    match [COUNTERS_KEY, AGENT_STATE_KEY]
        .into_iter()
        .find(|key| extra.contains_key(*key))
    {
        Some(key) => Err(LearnerError::Config(format!(
            "checkpoint_metadata may not hold {key}: the checkpoint writes its own record there"
        ))),
        None => Ok(()),
    }
}

/// Writes the checkpoint of whichever learner `engine` runs, with `extra` entries in its
/// header (`LearnerConfig::checkpoint_metadata`, passed by [`check_extra_metadata`]).
pub(crate) fn save_engine_with(
    dir: &Path,
    engine: &Engine,
    counters: &Counters,
    extra: &BTreeMap<String, String>,
) -> Result<(), LearnerError> {
    match engine {
        Engine::Fused(learner) => save_with(dir, counters, extra, |metadata| {
            learner.checkpoint_bytes(metadata)
        }),
        Engine::Candle(learner) => save_with(dir, counters, extra, |metadata| {
            learner.checkpoint_bytes(metadata)
        }),
    }
}

/// Writes `learner.safetensors` from `bytes_of(header metadata)`, then `learner.json`.
fn save_with(
    dir: &Path,
    counters: &Counters,
    extra: &BTreeMap<String, String>,
    bytes_of: impl FnOnce(HashMap<String, String>) -> capture_agent::Result<Vec<u8>>,
) -> Result<(), LearnerError> {
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e))?;
    let json = serde_json::to_string(counters).map_err(|e| error(dir, e))?;
    let mut metadata: HashMap<String, String> = extra.clone().into_iter().collect();
    metadata.insert(COUNTERS_KEY.to_owned(), json);
    let weights = weights_path(dir);
    let bytes = bytes_of(metadata).map_err(|e| error(&weights, e))?;
    write_atomically(&weights, &bytes)?;
    let pretty = serde_json::to_vec_pretty(counters).map_err(|e| error(dir, e))?;
    write_atomically(&counters_path(dir), &pretty)
}

/// Restores whichever learner `engine` runs from the checkpoint in `dir` (see [`restore`]).
pub fn restore_engine(dir: &Path, engine: &mut Engine) -> Result<Option<Counters>, LearnerError> {
    match engine {
        Engine::Fused(learner) => restore_resumable(dir, learner.as_mut()),
        Engine::Candle(learner) => restore_resumable(dir, learner.as_mut()),
    }
}

/// A checkpoint as read from its folder.
struct Saved {
    weights: PathBuf,
    bytes: Vec<u8>,
    metadata: HashMap<String, String>,
    counters: Counters,
}

impl Saved {
    /// Whether the file holds the fused learner's Adam moments and noise state.
    fn has_optimizer_state(&self) -> bool {
        self.metadata.contains_key(AGENT_STATE_KEY)
    }
}

/// Reads the checkpoint in `dir`, `None` when it holds none. The counters come from the header,
/// or from `learner.json` for a file written before the header held them.
fn read_saved(dir: &Path) -> Result<Option<Saved>, LearnerError> {
    let weights = weights_path(dir);
    if !weights.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&weights).map_err(|e| error(&weights, e))?;
    let metadata = checkpoint_metadata(&bytes).map_err(|e| error(&weights, e))?;
    let counters = match metadata.get(COUNTERS_KEY) {
        Some(record) => serde_json::from_str(record)
            .map_err(|e| error(&weights, format!("{COUNTERS_KEY}: {e}")))?,
        None if metadata.contains_key(AGENT_STATE_KEY) => {
            return Err(error(
                &weights,
                format!("has the optimiser state but no {COUNTERS_KEY} record"),
            ));
        }
        None => {
            let counters_file = counters_path(dir);
            let text = std::fs::read(&counters_file).map_err(|e| error(&counters_file, e))?;
            serde_json::from_slice(&text).map_err(|e| error(&counters_file, e))?
        }
    };
    Ok(Some(Saved {
        weights,
        bytes,
        metadata,
        counters,
    }))
}

/// What a resume asks of either learner.
trait Resumable {
    /// Everything a checkpoint with the optimiser state holds.
    fn restore_exact(&mut self, bytes: &[u8]) -> capture_agent::Result<()>;
    /// The weights (and counters) of one without it.
    fn restore_weights(&mut self, bytes: &[u8], counters: &Counters) -> capture_agent::Result<()>;
}

impl Resumable for Learner {
    fn restore_exact(&mut self, bytes: &[u8]) -> capture_agent::Result<()> {
        self.restore_checkpoint(bytes).map(|_| ())
    }
    fn restore_weights(&mut self, bytes: &[u8], counters: &Counters) -> capture_agent::Result<()> {
        self.load_bytes(bytes)?;
        self.set_updates(counters.updates);
        Ok(())
    }
}

impl Resumable for FusedLearner {
    fn restore_exact(&mut self, bytes: &[u8]) -> capture_agent::Result<()> {
        self.restore_checkpoint(bytes).map(|_| ())
    }
    fn restore_weights(&mut self, bytes: &[u8], _counters: &Counters) -> capture_agent::Result<()> {
        self.load_bytes(bytes)
    }
}

/// Restores `learner` from the checkpoint in `dir` and returns its counters; `None` (and the
/// learner untouched) when `dir` holds none. A checkpoint that does not fit `learner` (other
/// network sizes, a missing or malformed tensor, a corrupt file) is an error naming the file.
/// One without the optimiser state (written by an older version) resumes its weights and
/// counters, and the Adam moments and noise stream start afresh.
pub fn restore(dir: &Path, learner: &mut FusedLearner) -> Result<Option<Counters>, LearnerError> {
    restore_resumable(dir, learner)
}

fn restore_resumable(
    dir: &Path,
    learner: &mut impl Resumable,
) -> Result<Option<Counters>, LearnerError> {
    let Some(saved) = read_saved(dir)? else {
        return Ok(None);
    };
    if saved.has_optimizer_state() {
        learner
            .restore_exact(&saved.bytes)
            .map_err(|e| error(&saved.weights, e))?;
    } else {
        learner
            .restore_weights(&saved.bytes, &saved.counters)
            .map_err(|e| error(&saved.weights, e))?;
        warn!(
            path = %saved.weights.display(),
            "checkpoint without optimiser state (an older version's): \
             Adam moments and the noise stream start afresh"
        );
    }
    Ok(Some(saved.counters))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extra_metadata_may_not_take_the_checkpoints_own_keys() {
        let extra = |key: &str| BTreeMap::from([(key.to_owned(), "{}".to_owned())]);
        assert!(check_extra_metadata(&extra("capture.run_config")).is_ok());
        for key in [COUNTERS_KEY, AGENT_STATE_KEY] {
            let error = check_extra_metadata(&extra(key)).expect_err("a reserved key");
            assert!(error.to_string().contains(key), "{error}");
        }
    }
}
