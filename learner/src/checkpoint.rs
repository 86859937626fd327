//! Learner checkpoints: `learner.safetensors` (every network, the targets and log α, with the
//! documented names) beside `learner.json` (update counter, published version, RNG seed).
//! Both are written to temporary files and renamed, so a crash never leaves half a checkpoint.

use crate::LearnerError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The counters saved beside the weights.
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

/// Writes both files atomically (weights first, so the counters never point past them).
pub fn save(dir: &Path, weights: &[u8], counters: &Counters) -> Result<(), LearnerError> {
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e))?;
    let write = |path: PathBuf, bytes: &[u8]| -> Result<(), LearnerError> {
        let temporary = path.with_extension("tmp");
        std::fs::write(&temporary, bytes).map_err(|e| error(&temporary, e))?;
        std::fs::rename(&temporary, &path).map_err(|e| error(&path, e))
    };
    write(weights_path(dir), weights)?;
    let json = serde_json::to_vec_pretty(counters).map_err(|e| error(dir, e))?;
    write(counters_path(dir), &json)
}

/// Reads a checkpoint if one exists.
pub fn load(dir: &Path) -> Result<Option<(Vec<u8>, Counters)>, LearnerError> {
    let counters_file = counters_path(dir);
    if !counters_file.exists() {
        return Ok(None);
    }
    let text = std::fs::read(&counters_file).map_err(|e| error(&counters_file, e))?;
    let counters: Counters = serde_json::from_slice(&text).map_err(|e| error(&counters_file, e))?;
    let weights_file = weights_path(dir);
    let weights = std::fs::read(&weights_file).map_err(|e| error(&weights_file, e))?;
    Ok(Some((weights, counters)))
}
