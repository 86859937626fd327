//! The evaluator as a long-running service (`capture evaluate --parameters ADDR --watch`): it
//! follows the learner's weights stream (reconnecting when the learner restarts), scores each
//! new version on a held-out set with [`crate::evaluation::score_weights`] and writes
//! `evaluation-v<version>.json`, the version zero-padded to 9 digits so that the files sort by
//! version (`evaluation-v000000636.json`); versions published while an evaluation runs are
//! skipped and the newest is scored next.

use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use capture_agent::OacConfig;
use capture_replay::parameters::WeightsVersion;
use capture_sim::CapturePlanner;
use capture_sim::task::TaskConfig;
use tokio::sync::watch;

use crate::error::ActorError;
use crate::evaluation::{HeldOut, score_weights};
use crate::weights::{WeightsSource, watch_versions};

/// Describes the evaluator's metrics and sets them to zero.
pub fn describe_metrics() {
    let gauges = [
        (
            "capture_evaluator_weights_version",
            "Weights version of the latest evaluation.",
        ),
        (
            "capture_evaluator_training_step",
            "Learner updates behind the latest evaluated weights.",
        ),
        (
            "capture_evaluator_success_rate",
            "Held-out success rate of the latest evaluation.",
        ),
    ];
    for (name, help) in gauges {
        metrics::describe_gauge!(name, help);
        metrics::gauge!(name).set(0.0);
    }
}

/// What the evaluator follows and how it scores.
pub struct Follow {
    /// The learner's parameters service, and the address it is named by in labels.
    pub source: WeightsSource,
    pub address: String,
    pub held_out: HeldOut,
    /// The network sizes and the task (action space included) the weights are scored with.
    pub oac: OacConfig,
    pub task: TaskConfig,
    pub planner: Arc<dyn CapturePlanner>,
    /// Score only versions newer than this one (`None`: from the latest).
    pub newer_than: Option<u64>,
    /// The command line, recorded in each evaluation file.
    pub command: Option<String>,
    /// Where the evaluation files go (`None`: none are written).
    pub out: Option<PathBuf>,
}

impl std::fmt::Debug for Follow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Follow")
            .field("address", &self.address)
            .field("held_out", &self.held_out)
            .field("newer_than", &self.newer_than)
            .field("out", &self.out)
            .finish_non_exhaustive()
    }
}

/// What the evaluator did, as it did it.
#[derive(Debug)]
pub enum FollowEvent<'a> {
    /// A new version arrived and is being scored.
    Fetched {
        version: u64,
        training_step: u64,
        bytes: usize,
    },
    /// It was scored (and written to `written`, where files are written).
    Scored {
        version: u64,
        training_step: u64,
        successes: usize,
        episodes: usize,
        written: Option<&'a Path>,
    },
}

/// Aborts the weights watcher whichever way [`follow`] returns.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Follows the weights until `stop` completes, scoring every new version; fails when a
/// version cannot be scored (for example weights whose sizes do not match `oac`) or its file
/// cannot be written. Sets the evaluator's metrics after each evaluation.
pub async fn follow(
    follow: Follow,
    stop: impl Future<Output = ()>,
    mut on_event: impl FnMut(FollowEvent<'_>),
) -> Result<(), ActorError> {
    let Follow {
        source,
        address,
        held_out,
        oac,
        task,
        planner,
        newer_than,
        command,
        out,
    } = follow;
    let (sender, mut receiver) = watch::channel::<Option<WeightsVersion>>(None);
    let _watcher = AbortOnDrop(tokio::spawn(watch_versions(source, sender)));
    tokio::pin!(stop);
    let mut last_scored = newer_than;
    loop {
        tokio::select! {
            _ = &mut stop => return Ok(()),
            changed = receiver.changed() => {
                changed.map_err(|_| ActorError::Parameters("the weights watcher stopped".into()))?;
            }
        }
        let Some(weights) = receiver.borrow_and_update().clone() else {
            continue;
        };
        if last_scored.is_some_and(|version| weights.version <= version) {
            continue;
        }
        last_scored = Some(weights.version);
        on_event(FollowEvent::Fetched {
            version: weights.version,
            training_step: weights.training_step,
            bytes: weights.blob.len(),
        });
        let name = format!("{address}@v{}", weights.version);
        let (oac, task, held_out) = (oac.clone(), task.clone(), held_out.clone());
        let blob = weights.blob.to_vec();
        let planner = planner.clone();
        let scoring = tokio::task::spawn_blocking(move || {
            score_weights(blob, &oac, None, &name, &task, planner, &held_out)
        });
        let mut report = tokio::select! {
            _ = &mut stop => return Ok(()),
            report = scoring => report.map_err(|e| ActorError::Thread(e.to_string()))??,
        };
        report.command = command.clone();
        let (successes, episodes) = report.overall();
        let success_rate = successes as f64 / episodes.max(1) as f64;
        metrics::gauge!("capture_evaluator_weights_version").set(weights.version as f64);
        metrics::gauge!("capture_evaluator_training_step").set(weights.training_step as f64);
        metrics::gauge!("capture_evaluator_success_rate").set(success_rate);
        let written = match &out {
            Some(out) => {
                let path = out.join(format!("evaluation-v{:09}.json", weights.version));
                let write_error = |e: &dyn std::fmt::Display| ActorError::Evaluation {
                    path: path.clone(),
                    message: e.to_string(),
                };
                let json = serde_json::to_vec_pretty(&report).map_err(|e| write_error(&e))?;
                std::fs::write(&path, json).map_err(|e| write_error(&e))?;
                Some(path)
            }
            None => None,
        };
        on_event(FollowEvent::Scored {
            version: weights.version,
            training_step: weights.training_step,
            successes,
            episodes,
            written: written.as_deref(),
        });
    }
}
