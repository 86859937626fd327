//! Learner checkpoints, for an exact resume. `learner.safetensors` is the one file a resume
//! reads: the 31 tensors of the learner blob (every network, the targets and log α, with the
//! documented names, so evaluators and Python read it as before), the Adam moments of the
//! policy, both critics and log α (`adam.q1.fc1.weight.m`, …), and in its header the Adam step
//! counts, the noise RNG's state and the [`Counters`] (see `capture_agent::fused`). It is
//! written to a temporary file, flushed to disk and renamed over the old one, so a kill at any
//! moment leaves either the old checkpoint or the new one, never a mix. `learner.json` repeats
//! the counters for people and tools; it is written after the weights and never read back,
//! except from a checkpoint written before the optimiser state was saved.

use crate::LearnerError;
use capture_agent::fused::{AGENT_STATE_KEY, FusedLearner, checkpoint_metadata};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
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
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnerError> {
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
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e))?;
    let json = serde_json::to_string(counters).map_err(|e| error(dir, e))?;
    let metadata = HashMap::from([(COUNTERS_KEY.to_owned(), json)]);
    let weights = weights_path(dir);
    let bytes = learner
        .checkpoint_bytes(metadata)
        .map_err(|e| error(&weights, e))?;
    write_atomically(&weights, &bytes)?;
    let pretty = serde_json::to_vec_pretty(counters).map_err(|e| error(dir, e))?;
    write_atomically(&counters_path(dir), &pretty)
}

/// Restores `learner` from the checkpoint in `dir` and returns its counters; `None` (and the
/// learner untouched) when `dir` holds none. A checkpoint that does not fit `learner` (other
/// network sizes, a missing or malformed tensor, a corrupt file) is an error naming the file.
pub fn restore(dir: &Path, learner: &mut FusedLearner) -> Result<Option<Counters>, LearnerError> {
    let weights = weights_path(dir);
    if !weights.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(&weights).map_err(|e| error(&weights, e))?;
    let metadata = checkpoint_metadata(&bytes).map_err(|e| error(&weights, e))?;
    let Some(record) = metadata.get(COUNTERS_KEY) else {
        return restore_weights_only(dir, &bytes, &metadata, learner).map(Some);
    };
    let counters: Counters = serde_json::from_str(record)
        .map_err(|e| error(&weights, format!("{COUNTERS_KEY}: {e}")))?;
    learner
        .restore_checkpoint(&bytes)
        .map_err(|e| error(&weights, e))?;
    Ok(Some(counters))
}

/// A checkpoint from before the optimiser state was saved: weights from `learner.safetensors`,
/// counters from `learner.json`; the Adam moments and the noise stream start afresh.
fn restore_weights_only(
    dir: &Path,
    bytes: &[u8],
    metadata: &HashMap<String, String>,
    learner: &mut FusedLearner,
) -> Result<Counters, LearnerError> {
    let weights = weights_path(dir);
    if metadata.contains_key(AGENT_STATE_KEY) {
        return Err(error(
            &weights,
            format!("has the optimiser state but no {COUNTERS_KEY} record"),
        ));
    }
    let counters_file = counters_path(dir);
    let text = std::fs::read(&counters_file).map_err(|e| error(&counters_file, e))?;
    let counters: Counters = serde_json::from_slice(&text).map_err(|e| error(&counters_file, e))?;
    learner.load_bytes(bytes).map_err(|e| error(&weights, e))?;
    warn!(
        path = %weights.display(),
        "checkpoint without optimiser state (written by an older version): \
         Adam moments and the noise stream start afresh"
    );
    Ok(counters)
}
