//! What a cluster runs in this process.

use capture_actor::ActorConfig;
use capture_agent::OacConfig;
use capture_learner::LearnerConfig;
use capture_replay::config::ReplayConfig;
use capture_sim::task::{ACT_DIM, OBS_DIM};

/// The replay server, and where it listens (host:port; port 0 lets the OS pick).
#[derive(Debug, Clone)]
pub struct ReplayRole {
    pub config: ReplayConfig,
    pub listen: String,
}

/// The learner's parameters server, where it listens, and whether the learner itself runs
/// beside it (`learn`; without it the server hands out no weights, and actors act randomly).
#[derive(Debug, Clone)]
pub struct LearnerRole {
    pub config: LearnerConfig,
    pub listen: String,
    pub learn: bool,
}

/// The roles a [`crate::Cluster`] runs here. A role left out runs elsewhere: then the
/// addresses in the configs of those that run here name it.
#[derive(Debug, Clone, Default)]
pub struct ClusterSpec {
    pub replay: Option<ReplayRole>,
    pub learner: Option<LearnerRole>,
    pub actors: Vec<ActorConfig>,
}

/// Where every role of an in-process cluster listens: a loopback port the OS picks.
pub const LOOPBACK: &str = "127.0.0.1:0";

impl ClusterSpec {
    /// Every role in this process on loopback ports the OS picks: the replay server, the
    /// learner with its parameters server, and `actors`.
    pub fn in_process(
        replay: ReplayConfig,
        learner: LearnerConfig,
        actors: Vec<ActorConfig>,
    ) -> Self {
        Self {
            replay: Some(ReplayRole {
                config: replay,
                listen: LOOPBACK.into(),
            }),
            learner: Some(LearnerRole {
                config: learner,
                listen: LOOPBACK.into(),
                learn: true,
            }),
            actors,
        }
    }

    /// A replay server and a parameters server that never learns (so it serves no weights and
    /// the actors' policy environments act randomly), with `actors`, all on 127.0.0.1.
    pub fn without_learning(replay: ReplayConfig, actors: Vec<ActorConfig>) -> Self {
        let mut spec = Self::in_process(replay, LearnerConfig::default(), actors);
        if let Some(learner) = spec.learner.as_mut() {
            learner.learn = false;
        }
        spec
    }
}

/// The replay server of a training run: `oac`'s capacity, the task's sizes, and the rate
/// limiter at `updates_per_step` gradient steps per environment step, serving samples from
/// `oac.warmup_steps` transitions on (`capture bench cluster` measures with the same).
pub fn training_replay(oac: &OacConfig, updates_per_step: f64, seed: u64) -> ReplayConfig {
    let mut replay = ReplayConfig {
        capacity: oac.buffer_capacity as u64,
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        seed,
        ..ReplayConfig::default()
    };
    replay.rate_limiter.samples_per_insert = updates_per_step * oac.batch_size as f64;
    replay.rate_limiter.min_size_to_sample = (oac.warmup_steps as u64).max(oac.batch_size as u64);
    replay.rate_limiter.tolerance = 1000.0 * oac.batch_size as f64;
    replay
}
