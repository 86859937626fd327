//! Periodic checkpoints, and the checkpoint to take when the process is told
//! to stop (the binary calls [`checkpoint_on_shutdown`] on SIGTERM, or lets
//! [`crate::serve`] do it when its shutdown future resolves).

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tracing::{error, info};

use crate::error::ReplayError;
use crate::table::{CheckpointReport, Table};

/// A running schedule; [`ScheduleHandle::stop`] ends it.
#[derive(Debug)]
pub struct ScheduleHandle {
    stop: oneshot::Sender<()>,
    task: JoinHandle<()>,
}

impl ScheduleHandle {
    /// Stops the schedule and waits for a checkpoint in progress to finish.
    pub async fn stop(self) {
        let _ = self.stop.send(());
        let _ = self.task.await;
    }
}

/// Checkpoints `table` every `interval`, the first one `interval` from now.
pub fn spawn(table: Arc<Table>, interval: Duration) -> ScheduleHandle {
    let (stop, mut stopped) = oneshot::channel();
    let task = tokio::spawn(async move {
        let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + interval, interval);
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = &mut stopped => return,
                _ = ticks.tick() => {
                    if let Err(failure) = table.checkpoint().await {
                        error!(error = %failure, "periodic checkpoint failed");
                    }
                }
            }
        }
    });
    info!(
        interval_secs = interval.as_secs(),
        "checkpoint schedule started"
    );
    ScheduleHandle { stop, task }
}

/// Writes a final checkpoint when a checkpoint directory is configured;
/// `Ok(None)` otherwise.
pub async fn checkpoint_on_shutdown(
    table: &Table,
) -> Result<Option<CheckpointReport>, ReplayError> {
    if table.config().checkpoint.dir.is_none() {
        return Ok(None);
    }
    let report = table.checkpoint().await?;
    info!(size = report.size, "wrote shutdown checkpoint");
    Ok(Some(report))
}
