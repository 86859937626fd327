//! Loopback throughput of the replay service: an in-process server on
//! `127.0.0.1:0` with the rate limiter off, real gRPC clients, one connection
//! per writer or reader.

use std::sync::Arc;
use std::time::{Duration, Instant};

use capture_proto::replay::v1::TransitionBatch;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use tokio::net::TcpListener;
use tokio::sync::oneshot;

use crate::batch::{Transition, Transitions};
use crate::client::{ClientConfig, ReplayClient};
use crate::config::{RateLimiterConfig, ReplayConfig};
use crate::error::ReplayError;
use crate::server::serve_table;
use crate::table::Table;

/// What to measure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BenchConfig {
    /// Observation length. Default 60.
    pub obs_dim: u32,
    /// Action length. Default 14.
    pub act_dim: u32,
    /// Extras length. Default 0.
    pub extras_dim: u32,
    /// Transitions per insert batch. Default 1024.
    pub insert_batch: u32,
    /// Transitions inserted per writer count, split across the writers. Default 1,048,576.
    pub transitions_per_run: u64,
    /// Concurrent writers to measure. Default 1, 2, 4, 8.
    pub writer_counts: Vec<usize>,
    /// Unacknowledged batches per writer. Default 4.
    pub in_flight: usize,
    /// Transitions per sample. Default 256.
    pub sample_batch: u32,
    /// Sample requests per reader count, split across the readers. Default 4000.
    pub samples_per_run: u64,
    /// Concurrent readers to measure. Default 1, 4.
    pub reader_counts: Vec<usize>,
    /// Buffer capacity. Default 1,000,000.
    pub capacity: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            obs_dim: 60,
            act_dim: 14,
            extras_dim: 0,
            insert_batch: 1024,
            transitions_per_run: 1 << 20,
            writer_counts: vec![1, 2, 4, 8],
            in_flight: 4,
            sample_batch: 256,
            samples_per_run: 4000,
            reader_counts: vec![1, 4],
            capacity: 1_000_000,
        }
    }
}

/// Insert throughput with a number of writers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InsertResult {
    /// Concurrent writers.
    pub writers: usize,
    /// Transitions inserted.
    pub transitions: u64,
    /// Wall time.
    pub seconds: f64,
    /// Transitions per second.
    pub transitions_per_second: f64,
    /// Payload megabytes (10^6) per second.
    pub megabytes_per_second: f64,
}

/// Sample throughput with a number of readers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleResult {
    /// Concurrent readers.
    pub readers: usize,
    /// Batches sampled.
    pub batches: u64,
    /// Wall time.
    pub seconds: f64,
    /// Batches per second.
    pub batches_per_second: f64,
    /// Transitions per second.
    pub transitions_per_second: f64,
}

/// Everything measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// The settings.
    pub config: BenchConfig,
    /// One result per writer count.
    pub inserts: Vec<InsertResult>,
    /// The same inserts with `[durability] mode = "log"` (acknowledged once synced), in a
    /// log under the system's temporary directory.
    pub durable_inserts: Vec<InsertResult>,
    /// One result per reader count.
    pub samples: Vec<SampleResult>,
}

fn random_batch(config: &BenchConfig, rng: &mut StdRng) -> Result<TransitionBatch, ReplayError> {
    let (obs_dim, act_dim) = (config.obs_dim as usize, config.act_dim as usize);
    let extras_dim = config.extras_dim as usize;
    let count = config.insert_batch as usize;
    let mut transitions = Transitions::with_extras(obs_dim, act_dim, extras_dim, count);
    for _ in 0..count {
        let obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let next_obs: Vec<f32> = (0..obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let action: Vec<f32> = (0..act_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let extras: Vec<f32> = (0..extras_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        transitions.push(Transition {
            obs: &obs,
            action: &action,
            reward: rng.random_range(-1.0..1.0),
            next_obs: &next_obs,
            terminated: rng.random_bool(0.01),
            truncated: rng.random_bool(0.01),
            extras: &extras,
        })?;
    }
    Ok(transitions.to_proto())
}

async fn insert_run(
    endpoint: &str,
    config: &BenchConfig,
    batch: &TransitionBatch,
    writers: usize,
) -> Result<InsertResult, ReplayError> {
    let batches_per_writer =
        (config.transitions_per_run / u64::from(config.insert_batch)).div_ceil(writers as u64);
    let mut sessions = Vec::with_capacity(writers);
    for _ in 0..writers {
        let mut client = ReplayClient::connect(ClientConfig::new(endpoint)).await?;
        sessions.push(client.open_insert(config.in_flight).await?);
    }
    let started = Instant::now();
    let tasks: Vec<_> = sessions
        .into_iter()
        .map(|mut session| {
            let batch = batch.clone();
            tokio::spawn(async move {
                for _ in 0..batches_per_writer {
                    session.send(batch.clone()).await?;
                }
                session.finish().await.map(|_| ())
            })
        })
        .collect();
    for task in tasks {
        task.await
            .map_err(|error| ReplayError::Task(error.to_string()))??;
    }
    let seconds = started.elapsed().as_secs_f64();
    let transitions = batches_per_writer * writers as u64 * u64::from(config.insert_batch);
    let bytes_per_transition =
        (2 * config.obs_dim + config.act_dim + config.extras_dim + 3) as f64 * 4.0;
    Ok(InsertResult {
        writers,
        transitions,
        seconds,
        transitions_per_second: transitions as f64 / seconds,
        megabytes_per_second: transitions as f64 * bytes_per_transition / seconds / 1e6,
    })
}

async fn sample_run(
    endpoint: &str,
    config: &BenchConfig,
    readers: usize,
) -> Result<SampleResult, ReplayError> {
    let per_reader = config.samples_per_run.div_ceil(readers as u64);
    let mut clients = Vec::with_capacity(readers);
    for _ in 0..readers {
        clients.push(ReplayClient::connect(ClientConfig::new(endpoint)).await?);
    }
    let started = Instant::now();
    let sample_batch = config.sample_batch;
    let tasks: Vec<_> = clients
        .into_iter()
        .map(|mut client| {
            tokio::spawn(async move {
                for _ in 0..per_reader {
                    client.sample(sample_batch, Duration::ZERO).await?;
                }
                Ok::<_, ReplayError>(())
            })
        })
        .collect();
    for task in tasks {
        task.await
            .map_err(|error| ReplayError::Task(error.to_string()))??;
    }
    let seconds = started.elapsed().as_secs_f64();
    let batches = per_reader * readers as u64;
    Ok(SampleResult {
        readers,
        batches,
        seconds,
        batches_per_second: batches as f64 / seconds,
        transitions_per_second: (batches * u64::from(sample_batch)) as f64 / seconds,
    })
}

/// A server of `table` on 127.0.0.1:0: its endpoint, the stop signal and the task.
async fn start(
    table: Arc<Table>,
) -> Result<
    (
        String,
        oneshot::Sender<()>,
        tokio::task::JoinHandle<Result<(), ReplayError>>,
    ),
    ReplayError,
> {
    let io = |source| ReplayError::Io {
        context: "binding the bench listener",
        source,
    };
    let listener = TcpListener::bind("127.0.0.1:0").await.map_err(io)?;
    let address = listener.local_addr().map_err(io)?;
    let (stop, stopped) = oneshot::channel::<()>();
    let server = tokio::spawn(serve_table(listener, table, None, async move {
        let _ = stopped.await;
    }));
    Ok((format!("http://{address}"), stop, server))
}

async fn stop(
    stop: oneshot::Sender<()>,
    server: tokio::task::JoinHandle<Result<(), ReplayError>>,
) -> Result<(), ReplayError> {
    let _ = stop.send(());
    server
        .await
        .map_err(|error| ReplayError::Task(error.to_string()))?
}

/// Runs the benchmark on the current tokio runtime.
pub async fn run(config: &BenchConfig) -> Result<BenchReport, ReplayError> {
    let table_config = ReplayConfig {
        capacity: config.capacity,
        obs_dim: config.obs_dim,
        act_dim: config.act_dim,
        extras_dim: config.extras_dim,
        max_batch: config.insert_batch.max(config.sample_batch),
        rate_limiter: RateLimiterConfig {
            enabled: false,
            min_size_to_sample: 1,
            ..RateLimiterConfig::default()
        },
        ..ReplayConfig::default()
    };
    let table = Arc::new(Table::new(table_config.clone())?);
    let (endpoint, stop_memory, server) = start(table).await?;
    let mut rng = StdRng::seed_from_u64(1);
    let batch = random_batch(config, &mut rng)?;
    let mut inserts = Vec::new();
    for &writers in &config.writer_counts {
        inserts.push(insert_run(&endpoint, config, &batch, writers.max(1)).await?);
    }
    let mut samples = Vec::new();
    for &readers in &config.reader_counts {
        samples.push(sample_run(&endpoint, config, readers.max(1)).await?);
    }
    stop(stop_memory, server).await?;
    // The durable mode, on a fresh table whose log is removed afterwards.
    let log_dir = std::env::temp_dir().join(format!("capture-bench-log-{}", std::process::id()));
    let mut durable_config = table_config;
    durable_config.durability = crate::config::DurabilityConfig {
        mode: crate::config::Durability::Log,
        dir: Some(log_dir.clone()),
        ..Default::default()
    };
    let mut durable_inserts = Vec::new();
    for &writers in &config.writer_counts {
        let _ = std::fs::remove_dir_all(&log_dir);
        let table = Arc::new(Table::new(durable_config.clone())?);
        let (endpoint, stop_durable, server) = start(table).await?;
        let measured = insert_run(&endpoint, config, &batch, writers.max(1)).await;
        stop(stop_durable, server).await?;
        durable_inserts.push(measured?);
    }
    let _ = std::fs::remove_dir_all(&log_dir);
    Ok(BenchReport {
        config: config.clone(),
        inserts,
        durable_inserts,
        samples,
    })
}
