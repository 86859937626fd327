//! The metrics record of a training run: what its roles report, every few seconds, with the
//! counters carried over every invocation of the run (a `--resume` goes on from the last record).

use capture_actor::ActorStatus;
use capture_learner::LearnerStatus;
use serde::{Deserialize, Serialize};

/// Episodes by how they ended ([`capture_actor::EndCounts`], whose fields and order these
/// are), counted over every invocation of a run: a resumed run adds its actor's counts to
/// those of the record it resumed from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Ends {
    pub enclosed: u64,
    pub captured: u64,
    pub success: u64,
    pub arm_contact: u64,
    pub palm_contact: u64,
    pub finger_contact: u64,
    pub target_lost: u64,
    pub diverged: u64,
    pub time_limit: u64,
}

impl Ends {
    /// These counts (the earlier invocations') plus `counts` (this invocation's actor's).
    pub fn plus(self, counts: capture_actor::EndCounts) -> Self {
        // Every field named: a count added to `EndCounts` fails to compile here until it is
        // added to the metrics too.
        let capture_actor::EndCounts {
            enclosed,
            captured,
            success,
            arm_contact,
            palm_contact,
            finger_contact,
            target_lost,
            diverged,
            time_limit,
        } = counts;
        Self {
            enclosed: self.enclosed + enclosed,
            captured: self.captured + captured,
            success: self.success + success,
            arm_contact: self.arm_contact + arm_contact,
            palm_contact: self.palm_contact + palm_contact,
            finger_contact: self.finger_contact + finger_contact,
            target_lost: self.target_lost + target_lost,
            diverged: self.diverged + diverged,
            time_limit: self.time_limit + time_limit,
        }
    }

    /// Episodes counted: one end reason each.
    pub fn episodes(&self) -> u64 {
        self.success
            + self.arm_contact
            + self.palm_contact
            + self.finger_contact
            + self.target_lost
            + self.diverged
            + self.time_limit
    }
}

/// One metrics record of a training run (a JSONL line and a CSV row; [`crate::metrics_files`]). The counters run over
/// every invocation of the run: a `--resume` continues them from the last record.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Record {
    /// Seconds of training over every invocation of the run.
    pub wall_s: f64,
    pub env_steps: u64,
    /// Of `env_steps`, those whose action came from the scripted controller (demonstrators and
    /// guided roll-ins).
    pub expert_env_steps: u64,
    /// Training episodes of the policy (not the demonstrators' or the guided ones).
    pub episodes: u64,
    pub updates: u64,
    pub updates_per_s: f64,
    pub env_steps_per_s: f64,
    pub learner_wait_fraction: f64,
    pub weights_version: u64,
    pub replay_size: u64,
    pub train_return: Option<f64>,
    pub train_success_rate: Option<f64>,
    /// Share of training episodes that reached the enclose stage.
    pub train_enclose_rate: Option<f64>,
    pub critic_loss: Option<f64>,
    pub policy_loss: Option<f64>,
    pub alpha: Option<f64>,
    /// −E[log π(a|s)] over the last update's batch, nats.
    pub entropy: Option<f64>,
    /// Mean Q over the last update's batch.
    pub mean_q: Option<f64>,
    /// Σ w ‖tanh μ − â‖² / Σ w over the last update's batch (0 without expert labels).
    pub bc_error: Option<f64>,
    pub eval_success_rate: Option<f64>,
    /// How the training episodes ended (cumulative).
    pub ends: Ends,
    /// How the demonstrators' episodes ended (cumulative; `--demonstrators`).
    pub demonstration_ends: Ends,
    /// How the policy's episodes that began with a guided roll-in ended (cumulative;
    /// `--roll-in-steps`).
    pub guided_ends: Ends,
    /// Of `guided_ends`, the episodes handed over to the policy before they ended.
    pub handed_over_ends: Ends,
    /// The roll-ins' hand-over horizon, in decisions (`--roll-in-curriculum-step` moves it
    /// back); a resumed run starts from it.
    pub roll_in_horizon: Option<usize>,
}

impl Record {
    /// A record of the roles' latest status, `wall_s` into this invocation, whose counters go
    /// on from `before` (the last record of the run this one resumes; the default otherwise).
    pub fn from_status(
        wall_s: f64,
        before: &Record,
        actor: &ActorStatus,
        learner: &LearnerStatus,
        [train_return, train_success_rate, train_enclose_rate]: [Option<f64>; 3],
        eval_success_rate: Option<f64>,
    ) -> Self {
        // Until the resumed learner has published and the replay server has answered, the
        // last values they reported stand (a new run's are 0).
        let learner_reported = learner.updates > 0 || learner.version > 0;
        Self {
            wall_s: before.wall_s + wall_s,
            env_steps: before.env_steps + actor.env_steps,
            expert_env_steps: before.expert_env_steps + actor.expert_env_steps,
            episodes: before.episodes + actor.episodes,
            updates: if learner_reported {
                learner.updates
            } else {
                before.updates
            },
            updates_per_s: learner.updates_per_s,
            env_steps_per_s: actor.env_steps_per_s,
            learner_wait_fraction: learner.wait_fraction,
            weights_version: if learner_reported {
                learner.version
            } else {
                before.weights_version
            },
            replay_size: if actor.replay_size > 0 {
                actor.replay_size
            } else {
                before.replay_size
            },
            train_return,
            train_success_rate,
            train_enclose_rate,
            critic_loss: learner.last.as_ref().map(|m| m.critic_loss),
            policy_loss: learner.last.as_ref().map(|m| m.policy_loss),
            alpha: learner.last.as_ref().map(|m| m.alpha),
            entropy: learner.last.as_ref().map(|m| m.entropy),
            mean_q: learner.last.as_ref().map(|m| m.mean_q),
            bc_error: learner.last.as_ref().map(|m| m.bc_error),
            eval_success_rate,
            ends: before.ends.plus(actor.ends),
            demonstration_ends: before.demonstration_ends.plus(actor.demonstration_ends),
            guided_ends: before.guided_ends.plus(actor.guided_ends),
            handed_over_ends: before.handed_over_ends.plus(actor.handed_over_ends),
            roll_in_horizon: if actor.env_steps > 0 {
                Some(actor.roll_in_horizon)
            } else {
                before.roll_in_horizon
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Record;

    #[test]
    fn the_csv_carries_every_count_the_jsonl_does() -> Result<(), crate::ClusterError> {
        let columns = crate::metrics_files::csv_columns(&Record::default())?;
        for column in [
            "wall_s",
            "episodes",
            "bc_error",
            "expert_env_steps",
            "ends_captured",
            "demonstration_ends_captured",
            "demonstration_ends_time_limit",
            "guided_ends_success",
        ] {
            assert!(columns.iter().any(|c| c == column), "{column}: {columns:?}");
        }
        Ok(())
    }

    #[test]
    fn a_resumed_record_goes_on_from_the_last_one() {
        let before = Record {
            wall_s: 100.0,
            env_steps: 19_108,
            episodes: 40,
            updates: 4_000,
            weights_version: 40,
            replay_size: 19_108,
            ..Record::default()
        };
        let actor = capture_actor::ActorStatus {
            env_steps: 10,
            episodes: 2,
            ..Default::default()
        };
        let record =
            Record::from_status(5.0, &before, &actor, &Default::default(), [None; 3], None);
        assert_eq!(record.wall_s, 105.0);
        assert_eq!(record.env_steps, 19_118);
        assert_eq!(record.episodes, 42);
        // The learner and the replay have not reported yet: their last values stand.
        assert_eq!(
            (record.updates, record.weights_version, record.replay_size),
            (4_000, 40, 19_108)
        );
        let learner = capture_learner::LearnerStatus {
            updates: 4_100,
            version: 41,
            ..Default::default()
        };
        let record = Record::from_status(5.0, &before, &actor, &learner, [None; 3], None);
        assert_eq!((record.updates, record.weights_version), (4_100, 41));
    }
}
