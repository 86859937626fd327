//! What runs the updates ([`Backend`]): the fused CPU kernels or candle's autograd on
//! `capture_agent::default_device()`. Both take the same batches, return the same metrics and
//! publish the same actor blob, so the rest of the learner does not know which one runs.

use crate::LearnerError;
use crate::config::Backend;
use capture_agent::{Batch, Dims, FusedLearner, Learner, OacConfig, UpdateMetrics};

/// One of the two learners.
pub enum Engine {
    Fused(Box<FusedLearner>),
    Candle(Box<Learner>),
}

impl Engine {
    /// A fresh learner of `backend` (both draw the same initial networks from `cfg.seed`).
    pub fn new(backend: Backend, cfg: &OacConfig, dims: Dims) -> Result<Self, LearnerError> {
        Ok(match backend {
            Backend::Fused => Self::Fused(Box::new(FusedLearner::new(cfg, dims)?)),
            Backend::Candle => {
                let device = capture_agent::default_device()?;
                Self::Candle(Box::new(Learner::new(cfg, dims, &device)?))
            }
        })
    }

    /// Which backend this is.
    pub fn backend(&self) -> Backend {
        match self {
            Self::Fused(_) => Backend::Fused,
            Self::Candle(_) => Backend::Candle,
        }
    }

    /// Where the updates run: `cpu` or `cuda`.
    pub fn device(&self) -> &'static str {
        match self {
            Self::Candle(learner) if learner.device().is_cuda() => "cuda",
            _ => "cpu",
        }
    }

    /// One OAC update on `batch` (checked against the learner's shapes).
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateMetrics, LearnerError> {
        Ok(match self {
            Self::Fused(learner) => learner.update(batch)?,
            Self::Candle(learner) => learner.update(batch)?,
        })
    }

    /// Updates run so far.
    pub fn updates(&self) -> u64 {
        match self {
            Self::Fused(learner) => learner.updates(),
            Self::Candle(learner) => learner.updates(),
        }
    }

    /// The entropy temperature α.
    pub fn alpha(&self) -> Result<f64, LearnerError> {
        Ok(match self {
            Self::Fused(learner) => learner.alpha(),
            Self::Candle(learner) => learner.alpha()?,
        })
    }

    /// Writes the learner's weights (safetensors) to `path`.
    pub fn save(&self, path: &std::path::Path) -> Result<(), LearnerError> {
        match self {
            Self::Fused(learner) => learner.save(path)?,
            Self::Candle(learner) => learner.save(path)?,
        }
        Ok(())
    }

    /// Replaces every parameter with those of a learner blob (31 tensors).
    pub fn load_bytes(&mut self, bytes: &[u8]) -> Result<(), LearnerError> {
        match self {
            Self::Fused(learner) => learner.load_bytes(bytes)?,
            Self::Candle(learner) => learner.load_bytes(bytes)?,
        }
        Ok(())
    }

    /// The actor blob the actors and evaluators load (policy, q1, q2).
    pub fn actor_bytes(&self) -> Result<Vec<u8>, LearnerError> {
        Ok(match self {
            Self::Fused(learner) => learner.actor_bytes()?,
            Self::Candle(learner) => learner.actor_bytes()?,
        })
    }
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("backend", &self.backend())
            .field("device", &self.device())
            .finish_non_exhaustive()
    }
}
