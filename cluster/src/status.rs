//! What `capture status` reports about running services: the replay server's counters
//! (`Info`) and the learner's latest weights version (`GetWeights`), read once, or twice some
//! seconds apart with the rates between.

use std::time::{Duration, Instant};

use capture_actor::weights::WeightsSource;
use capture_replay::client::{ClientConfig, ReplayClient};
use serde::Serialize;

use crate::ClusterError;

/// The replay server's counters.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayStatus {
    pub size: u64,
    pub capacity: u64,
    pub total_inserted: u64,
    pub total_sampled: u64,
    pub insert_batches: u64,
    pub rejected_batches: u64,
    pub checkpoints_written: u64,
    pub last_checkpoint_path: String,
    pub insert_waits: u64,
    pub sample_waits: u64,
}

/// The learner's latest published weights.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerStatus {
    pub weights_version: u64,
    pub training_step: u64,
    pub weights_bytes: usize,
}

/// One reading of every service asked about.
#[derive(Debug, Clone, Serialize)]
pub struct Reading {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayStatus>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learner: Option<LearnerStatus>,
}

/// Rates between two readings, per second.
#[derive(Debug, Clone, Serialize)]
pub struct Rates {
    pub window_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inserted_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sampled_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub updates_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub versions_per_s: Option<f64>,
}

/// The latest reading, and the rates since the one before it where two were taken.
#[derive(Debug, Clone, Serialize)]
pub struct StatusReport {
    #[serde(flatten)]
    pub now: Reading,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rates: Option<Rates>,
}

/// The services to ask: a replay server's client config, a learner's parameters service.
#[derive(Debug)]
pub struct StatusClients {
    pub replay: Option<ClientConfig>,
    pub weights: Option<WeightsSource>,
}

fn unreachable(what: String, error: impl std::fmt::Display) -> ClusterError {
    ClusterError::Status(format!("{what}: {error}"))
}

/// Reads every service in `clients`; with `window`, reads again after it and adds the rates.
pub async fn status(
    clients: &StatusClients,
    window: Option<Duration>,
) -> Result<StatusReport, ClusterError> {
    let first = read(clients).await?;
    let Some(window) = window else {
        return Ok(StatusReport {
            now: first.1,
            rates: None,
        });
    };
    tokio::time::sleep(window).await;
    let second = read(clients).await?;
    let seconds = second.0.duration_since(first.0).as_secs_f64();
    let rate = |before: u64, after: u64| after.saturating_sub(before) as f64 / seconds;
    let replays = first.1.replay.as_ref().zip(second.1.replay.as_ref());
    let learners = first.1.learner.as_ref().zip(second.1.learner.as_ref());
    let rates = Rates {
        window_s: seconds,
        inserted_per_s: replays.map(|(a, b)| rate(a.total_inserted, b.total_inserted)),
        sampled_per_s: replays.map(|(a, b)| rate(a.total_sampled, b.total_sampled)),
        updates_per_s: learners.map(|(a, b)| rate(a.training_step, b.training_step)),
        versions_per_s: learners.map(|(a, b)| rate(a.weights_version, b.weights_version)),
    };
    Ok(StatusReport {
        now: second.1,
        rates: Some(rates),
    })
}

/// One reading of every service asked about, with the time it was taken.
async fn read(clients: &StatusClients) -> Result<(Instant, Reading), ClusterError> {
    let replay = match &clients.replay {
        Some(config) => Some(replay_status(config.clone()).await?),
        None => None,
    };
    let learner = match &clients.weights {
        Some(source) => Some(learner_status(source).await?),
        None => None,
    };
    Ok((Instant::now(), Reading { replay, learner }))
}

async fn replay_status(config: ClientConfig) -> Result<ReplayStatus, ClusterError> {
    let address = config.endpoint.clone();
    let mut client = ReplayClient::connect(config)
        .await
        .map_err(|e| unreachable(format!("cannot reach the replay server at {address}"), e))?;
    let info = client
        .info()
        .await
        .map_err(|e| unreachable(format!("Info from the replay server at {address}"), e))?;
    let limiter = info.rate_limiter.unwrap_or_default();
    Ok(ReplayStatus {
        size: info.size,
        capacity: info.capacity,
        total_inserted: info.total_inserted,
        total_sampled: info.total_sampled,
        insert_batches: info.insert_batches,
        rejected_batches: info.rejected_batches,
        checkpoints_written: info.checkpoints_written,
        last_checkpoint_path: info.last_checkpoint_path,
        insert_waits: limiter.insert_waits,
        sample_waits: limiter.sample_waits,
    })
}

async fn learner_status(source: &WeightsSource) -> Result<LearnerStatus, ClusterError> {
    let address = source.address();
    let weights = capture_actor::weights::fetch(source, None)
        .await
        .map_err(|e| unreachable(format!("weights from the learner at {address}"), e))?
        .ok_or_else(|| {
            ClusterError::Status(format!(
                "the learner at {address} has published no weights yet"
            ))
        })?;
    Ok(LearnerStatus {
        weights_version: weights.version,
        training_step: weights.training_step,
        weights_bytes: weights.blob.len(),
    })
}
