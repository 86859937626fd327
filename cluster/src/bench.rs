//! A benchmark of the distributed shape in one process (`capture bench cluster`). For each
//! actor count it starts a cluster (replay server and parameters server on 127.0.0.1:0, a
//! learner and that many actors, each with its own gRPC connections), all through the service
//! code the separate processes run, waits for warm-up, and measures: env steps/s, inserts/s,
//! updates/s, the learner's wait share, the rate limiter's hold on actors, and how long a
//! weights fetch of the latest version takes.

use crate::error::ClusterError;
use crate::{Cluster, ClusterSpec, shutdown};
use capture_actor::weights::WeightsSource;
use capture_actor::{ActorConfig, ActorStatus};
use capture_agent::OacConfig;
use capture_learner::{LearnerConfig, LearnerStatus};
use capture_replay::client::{ClientConfig, ReplayClient};
use capture_replay::config::RateLimiterConfig;
use capture_sim::task::{ACT_DIM, OBS_DIM};
use serde::Serialize;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Longest wait for a cluster to warm up.
const WARM_UP_LIMIT: Duration = Duration::from_secs(300);

/// What one measurement runs.
#[derive(Debug, Clone)]
pub struct BenchSettings {
    /// Environments each actor steps (on one thread).
    pub envs_per_actor: usize,
    /// Seconds measured, after warm-up.
    pub seconds: f64,
    /// Weight fetches timed, spread over the measured seconds.
    pub fetches: usize,
}

fn bench_error(message: impl Into<String>) -> ClusterError {
    ClusterError::Bench(message.into())
}

#[derive(Debug, Serialize)]
pub struct Report {
    /// `debug` or `release`: the profile this binary was built with.
    pub build: &'static str,
    pub envs_per_actor: usize,
    pub seconds: f64,
    pub oac_batch_size: usize,
    pub rate_limiter: RateLimiterConfig,
    pub rows: Vec<Row>,
}

/// One actor count, measured over `seconds`.
#[derive(Debug, Serialize)]
pub struct Row {
    pub actors: usize,
    pub seconds: f64,
    pub env_steps_per_s: f64,
    pub env_steps_per_s_per_actor: Vec<f64>,
    /// Transitions the replay server took per second.
    pub inserts_per_s: f64,
    pub updates_per_s: f64,
    /// Mean of the learner's once-a-second `wait_fraction` readings: its share of time spent
    /// waiting for a batch.
    pub learner_wait_fraction: f64,
    /// Share of the actors' time their environments waited for the replay server to take
    /// transitions (the rate limiter holding inserts back), mean over actors.
    pub actor_backpressure_fraction: f64,
    /// Inserts and samples the rate limiter made wait.
    pub rate_limiter_insert_waits: u64,
    pub rate_limiter_sample_waits: u64,
    pub weight_fetch: FetchLatency,
}

/// Wall time of `capture_actor::weights::fetch` of the latest version (connect, TLS-free,
/// stream and verify), ms.
#[derive(Debug, Serialize)]
pub struct FetchLatency {
    pub count: usize,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
    pub weights_bytes: usize,
}

impl std::fmt::Display for Report {
    /// The report as a table, one row per actor count.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let report = self;
        writeln!(
            f,
            "cluster in one process over loopback gRPC ({} build): {} envs per actor, {} s per \
             row, rate limiter {} samples per insert (batch {})",
            report.build,
            report.envs_per_actor,
            report.seconds,
            report.rate_limiter.samples_per_insert,
            report.oac_batch_size
        )?;
        writeln!(
            f,
            "{:>6} {:>12} {:>16} {:>10} {:>10} {:>12} {:>12} {:>16}",
            "actors",
            "env steps/s",
            "per actor",
            "inserts/s",
            "updates/s",
            "learner wait",
            "backpressure",
            "fetch ms p50/p95"
        )?;
        for row in &report.rows {
            let per_actor: Vec<String> = row
                .env_steps_per_s_per_actor
                .iter()
                .map(|rate| format!("{rate:.0}"))
                .collect();
            writeln!(
                f,
                "{:>6} {:>12.0} {:>16} {:>10.0} {:>10.1} {:>11.0}% {:>11.0}% {:>16}",
                row.actors,
                row.env_steps_per_s,
                per_actor.join("/"),
                row.inserts_per_s,
                row.updates_per_s,
                100.0 * row.learner_wait_fraction,
                100.0 * row.actor_backpressure_fraction,
                format!(
                    "{:.1}/{:.1}",
                    row.weight_fetch.median_ms, row.weight_fetch.p95_ms
                ),
            )?;
        }
        Ok(())
    }
}

/// A snapshot of the counters a row is the difference of.
#[derive(Debug, Clone)]
struct Counters {
    at: Instant,
    env_steps: Vec<u64>,
    backpressure_s: Vec<f64>,
    updates: u64,
    inserted: u64,
    insert_waits: u64,
    sample_waits: u64,
}

/// Runs a cluster in this process with `actors` actors (each on one thread, with its own gRPC
/// connections), waits for warm-up, and measures it for `settings.seconds`.
pub async fn measure(
    actors: usize,
    settings: &BenchSettings,
    oac: &OacConfig,
    replay: capture_replay::config::ReplayConfig,
) -> Result<Row, ClusterError> {
    let learner = LearnerConfig {
        oac: oac.clone(),
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
        ..LearnerConfig::default()
    };
    let actor_configs = (0..actors)
        .map(|index| ActorConfig {
            envs: settings.envs_per_actor,
            threads: 1,
            seed: index as u64 + 1,
            oac: oac.clone(),
            ..ActorConfig::default()
        })
        .collect();
    // The actors stop before the servers (`Cluster::join`), so they flush into a replay server
    // that is still up.
    let (stop, shutdown) = shutdown::channel();
    let cluster = Cluster::start(
        ClusterSpec::in_process(replay, learner, actor_configs),
        &shutdown,
    )
    .await?;
    let (replay_address, parameters_address) = (
        cluster.replay_address().unwrap_or_default().to_owned(),
        cluster.parameters_address().unwrap_or_default().to_owned(),
    );
    let mut learner_status = cluster
        .learner_status()
        .ok_or_else(|| bench_error("the learner runs here"))?
        .clone();
    let mut actor_statuses = cluster.actor_status().to_vec();
    let mut replay_client = ReplayClient::connect(ClientConfig::new(replay_address)).await?;
    let weights = WeightsSource::new(&parameters_address, None, None)?;

    // Warm-up: every actor acts with published weights and the learner has updated. A role
    // that stops drops its status sender, which ends the wait.
    let warm = async {
        for (index, status) in actor_statuses.iter_mut().enumerate() {
            if status.wait_for(|s| s.weights_version > 0).await.is_err() {
                return Err(format!("actor {index}"));
            }
        }
        match learner_status.wait_for(|s| s.updates > 0).await {
            Ok(_) => Ok(()),
            Err(_) => Err("the learner".to_owned()),
        }
    };
    match tokio::time::timeout(WARM_UP_LIMIT, warm).await {
        Ok(Ok(())) => {}
        Ok(Err(role)) => {
            stop.fire();
            cluster.join().await?;
            return Err(bench_error(format!("{role} stopped during warm-up")));
        }
        Err(_) => {
            return Err(bench_error(format!(
                "{actors} actor(s): not warm within {} s",
                WARM_UP_LIMIT.as_secs()
            )));
        }
    }

    let before = counters(&actor_statuses, &learner_status, &mut replay_client).await?;
    let window = Duration::from_secs_f64(settings.seconds);
    let fetch_period = window / settings.fetches.max(1) as u32;
    let mut fetch_ms = Vec::new();
    let mut weights_bytes = 0;
    let mut wait_readings = Vec::new();
    let mut last_reading = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    while before.at.elapsed() < window {
        tick.tick().await;
        if fetch_ms.len() < settings.fetches
            && before.at.elapsed() >= fetch_period * fetch_ms.len() as u32
        {
            let start = Instant::now();
            let fetched = capture_actor::weights::fetch(&weights, None)
                .await?
                .ok_or_else(|| bench_error("no weights published"))?;
            fetch_ms.push(start.elapsed().as_secs_f64() * 1e3);
            weights_bytes = fetched.blob.len();
        }
        if last_reading.elapsed() >= Duration::from_secs(1) {
            wait_readings.push(learner_status.borrow().wait_fraction);
            last_reading = Instant::now();
        }
    }
    let after = counters(&actor_statuses, &learner_status, &mut replay_client).await?;

    stop.fire();
    cluster.join().await?;
    Ok(row(
        actors,
        &before,
        &after,
        &wait_readings,
        fetch_ms,
        weights_bytes,
    ))
}

async fn counters(
    actors: &[watch::Receiver<ActorStatus>],
    learner: &watch::Receiver<LearnerStatus>,
    replay: &mut ReplayClient,
) -> Result<Counters, ClusterError> {
    let info = replay.info().await?;
    let limiter = info.rate_limiter.unwrap_or_default();
    let statuses: Vec<ActorStatus> = actors.iter().map(|s| s.borrow().clone()).collect();
    Ok(Counters {
        at: Instant::now(),
        env_steps: statuses.iter().map(|s| s.env_steps).collect(),
        backpressure_s: statuses.iter().map(|s| s.backpressure_s).collect(),
        updates: learner.borrow().updates,
        inserted: info.total_inserted,
        insert_waits: limiter.insert_waits,
        sample_waits: limiter.sample_waits,
    })
}

fn row(
    actors: usize,
    before: &Counters,
    after: &Counters,
    wait_readings: &[f64],
    mut fetch_ms: Vec<f64>,
    weights_bytes: usize,
) -> Row {
    let seconds = after.at.duration_since(before.at).as_secs_f64();
    let per_actor: Vec<f64> = after
        .env_steps
        .iter()
        .zip(&before.env_steps)
        .map(|(after, before)| after.saturating_sub(*before) as f64 / seconds)
        .collect();
    let backpressure = after
        .backpressure_s
        .iter()
        .zip(&before.backpressure_s)
        .map(|(after, before)| (after - before) / seconds)
        .sum::<f64>()
        / actors as f64;
    fetch_ms.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        let index = ((fetch_ms.len() as f64 - 1.0) * q).round() as usize;
        fetch_ms.get(index).copied().unwrap_or(f64::NAN)
    };
    Row {
        actors,
        seconds,
        env_steps_per_s: per_actor.iter().sum(),
        env_steps_per_s_per_actor: per_actor,
        inserts_per_s: after.inserted.saturating_sub(before.inserted) as f64 / seconds,
        updates_per_s: after.updates.saturating_sub(before.updates) as f64 / seconds,
        learner_wait_fraction: wait_readings.iter().sum::<f64>()
            / wait_readings.len().max(1) as f64,
        actor_backpressure_fraction: backpressure,
        rate_limiter_insert_waits: after.insert_waits.saturating_sub(before.insert_waits),
        rate_limiter_sample_waits: after.sample_waits.saturating_sub(before.sample_waits),
        weight_fetch: FetchLatency {
            count: fetch_ms.len(),
            median_ms: quantile(0.5),
            p95_ms: quantile(0.95),
            max_ms: fetch_ms.last().copied().unwrap_or(f64::NAN),
            weights_bytes,
        },
    }
}
