//! What a cluster runs in this process.

use capture_actor::ActorConfig;
use capture_learner::LearnerConfig;
use capture_replay::config::ReplayConfig;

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
}
