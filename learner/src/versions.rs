//! Weights versions that stay unique and increasing across crashes and restarts.
//!
//! A checkpoint records the last version published before it, but a learner that crashes
//! after publishing past its last checkpoint would, resumed from it, publish those numbers
//! again for other weights. So versions are handed out from blocks reserved on disk ahead of
//! use: before a version above the reservation is published, `learner.versions` in the
//! checkpoint folder is rewritten (atomically, synced) to reserve the next
//! [`VERSION_BLOCK`] versions. A restart continues above both the checkpoint's version and
//! the reservation, so it never reissues a number, whenever the previous run stopped. A clean
//! stop, after its final checkpoint, gives the unused rest of its block back
//! ([`Versions::release_unused`]), so that versions stay dense across clean restarts.
//!
//! Without a checkpoint folder nothing survives a restart, the weights included: versions
//! start again at 1.

use crate::LearnerError;
use crate::checkpoint::write_atomically;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Versions reserved by one write of `learner.versions`: at one publish per 100 updates, one
/// small synced write per 100,000 updates, and at most this many numbers skipped by a crash.
pub const VERSION_BLOCK: u64 = 1000;

/// The file of the reservation, in the checkpoint folder.
pub fn reservation_path(dir: &Path) -> PathBuf {
    dir.join("learner.versions")
}

/// What `learner.versions` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reservation {
    /// No version at or below this one may be published again.
    pub reserved_through: u64,
}

/// Reads the reservation in `dir`; `None` when there is none yet.
pub fn read_reservation(dir: &Path) -> Result<Option<Reservation>, LearnerError> {
    let path = reservation_path(dir);
    let failed = |message: String| LearnerError::Checkpoint {
        path: path.display().to_string(),
        message,
    };
    let text = match std::fs::read(&path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(error) => return Err(failed(error.to_string())),
    };
    serde_json::from_slice(&text)
        .map(Some)
        .map_err(|error| failed(error.to_string()))
}

/// Hands out weights versions, reserving them on disk ahead of use when a folder is given.
#[derive(Debug)]
pub struct Versions {
    dir: Option<PathBuf>,
    last: u64,
    reserved_through: u64,
}

impl Versions {
    /// Continues above `last_checkpointed` (the version in the checkpoint) and above the
    /// reservation in `dir`. A reservation that cannot be read is an error naming the file:
    /// going on without it could reissue versions.
    pub fn open(dir: Option<&Path>, last_checkpointed: u64) -> Result<Self, LearnerError> {
        let reserved_through = match dir {
            Some(dir) => read_reservation(dir)?.map_or(0, |saved| saved.reserved_through),
            None => 0,
        };
        let last = last_checkpointed.max(reserved_through);
        Ok(Self {
            dir: dir.map(Path::to_path_buf),
            last,
            reserved_through: last,
        })
    }

    /// The next version, reserved on disk before it is returned.
    pub fn issue(&mut self) -> Result<u64, LearnerError> {
        let version = self.last.checked_add(1).ok_or_else(|| {
            LearnerError::Config("weights versions are exhausted (u64::MAX reached)".into())
        })?;
        if version > self.reserved_through {
            self.reserve_through(version.saturating_add(VERSION_BLOCK - 1))?;
        }
        self.last = version;
        Ok(version)
    }

    /// The last version handed out (or, before the first, the one this run continues above).
    pub fn last(&self) -> u64 {
        self.last
    }

    /// Makes the next version exceed `version` (a version found in the store that this
    /// learner did not publish).
    pub fn skip_past(&mut self, version: u64) {
        self.last = self.last.max(version);
    }

    /// Shrinks the reservation to the last version handed out. Only for a run that publishes
    /// nothing more.
    pub fn release_unused(&mut self) -> Result<(), LearnerError> {
        if self.reserved_through > self.last {
            self.reserve_through(self.last)?;
        }
        Ok(())
    }

    fn reserve_through(&mut self, through: u64) -> Result<(), LearnerError> {
        if let Some(dir) = &self.dir {
            std::fs::create_dir_all(dir).map_err(|e| LearnerError::Checkpoint {
                path: dir.display().to_string(),
                message: e.to_string(),
            })?;
            let path = reservation_path(dir);
            let reservation = Reservation {
                reserved_through: through,
            };
            let bytes = serde_json::to_vec(&reservation).map_err(|e| LearnerError::Checkpoint {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
            write_atomically(&path, &bytes)?;
        }
        self.reserved_through = through;
        Ok(())
    }
}
