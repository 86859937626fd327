//! The learner loop: a prefetch task samples the replay server while a dedicated thread runs
//! the CPU-heavy OAC updates, so the next batch is in flight during the current update.

use crate::checkpoint::{self, Counters};
use crate::engine::Engine;
use crate::versions::Versions;
use crate::{LearnerConfig, LearnerError};
use bytes::Bytes;
use capture_agent::{Batch, Dims};
use capture_replay::batch::{BatchLimits, Transitions};
use capture_replay::client::{ClientConfig, ReplayClient};
use capture_replay::parameters::{ParameterStore, WeightsVersion};
use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use tracing::{info, warn};

/// What the learner reports while it runs.
#[derive(Debug, Clone, Default)]
pub struct LearnerStatus {
    pub updates: u64,
    /// Latest published weights version.
    pub version: u64,
    /// Updates per second over the last reporting window.
    pub updates_per_s: f64,
    /// Share of the update thread's time spent waiting for a batch.
    pub wait_fraction: f64,
    pub last: Option<capture_agent::update::UpdateMetrics>,
}

/// Runs until `shutdown` resolves or `max_updates` is reached; writes a final checkpoint.
pub async fn run(
    config: LearnerConfig,
    store: Arc<ParameterStore>,
    status: watch::Sender<LearnerStatus>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), LearnerError> {
    checkpoint::check_extra_metadata(&config.checkpoint_metadata)?;
    let dims = Dims {
        obs_dim: config.obs_dim,
        act_dim: config.act_dim,
    };
    let mut learner = Engine::new(config.backend, &config.oac, dims)?;
    info!(
        backend = learner.backend().name(),
        device = learner.device(),
        "learner started"
    );
    let mut counters = Counters {
        updates: 0,
        version: 0,
        seed: config.oac.seed,
    };
    if let Some(dir) = &config.checkpoint_dir
        && let Some(saved) = checkpoint::restore_engine(dir, &mut learner)?
    {
        counters = saved;
        info!(
            updates = counters.updates,
            version = counters.version,
            "learner resumed from checkpoint"
        );
    } else if let Some(path) = &config.initial_weights {
        let bytes = std::fs::read(path).map_err(|e| LearnerError::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let bytes = capture_agent::weights::warm_start_blob(
            &bytes,
            dims.act_dim,
            config.warm_start_log_std,
            config.warm_start_alpha,
        )
        .map_err(|e| LearnerError::Checkpoint {
            path: path.display().to_string(),
            message: format!("cannot warm-start from it: {e}"),
        })?;
        learner
            .load_bytes(&bytes)
            .map_err(|e| LearnerError::Checkpoint {
                path: path.display().to_string(),
                message: format!("not a learner blob of this shape: {e}"),
            })?;
        info!(
            path = %path.display(),
            log_std = ?config.warm_start_log_std,
            alpha = ?config.warm_start_alpha,
            "learner starts from the given weights"
        );
    }
    let mut versions = Versions::open(config.checkpoint_dir.as_deref(), counters.version)?;
    counters.version = publish(
        &store,
        &mut versions,
        counters.updates,
        learner.actor_bytes()?,
    )?;

    let mut client_config = ClientConfig::new(config.replay.clone());
    if let Some(token) = &config.replay_token {
        client_config = client_config.with_token(token.clone());
    }
    if let Some(tls) = &config.replay_tls {
        client_config = client_config.with_tls(tls.clone());
    }
    let client = ReplayClient::connect(client_config.clone()).await?;
    let (batches, mut incoming) = mpsc::channel::<Batch>(config.prefetch.max(1));
    let extras_dim = if config.expert_labels {
        capture_agent::expert_extras_dim(dims)
    } else {
        0
    };
    let limits = BatchLimits::with_extras(
        dims.obs_dim as u32,
        dims.act_dim as u32,
        extras_dim as u32,
        config.oac.batch_size as u32,
    );
    let batch_size = config.oac.batch_size as u32;
    let timeout = Duration::from_millis(config.sample_timeout_ms);
    let prefetch = tokio::spawn(async move {
        let mut client = client;
        let mut failures = 0u32;
        let mut sampled = false;
        loop {
            match client.sample(batch_size, timeout).await {
                Ok(response) => {
                    sampled = true;
                    failures = 0;
                    let Some(wire) = response.batch else { continue };
                    let decoded = match Transitions::from_proto(&wire, &limits) {
                        Ok(decoded) => decoded,
                        Err(error) => {
                            warn!(%error, "replay returned a malformed batch");
                            continue;
                        }
                    };
                    let mut batch = Batch {
                        obs: decoded.obs,
                        action: decoded.action,
                        reward: decoded.reward,
                        next_obs: decoded.next_obs,
                        terminated: decoded.terminated,
                        ..Batch::default()
                    };
                    if extras_dim > 0
                        && let Err(error) = batch.set_expert_extras(&decoded.extras, dims)
                    {
                        warn!(%error, "replay returned malformed expert labels");
                        continue;
                    }
                    if batches.send(batch).await.is_err() {
                        return;
                    }
                }
                Err(error) => {
                    failures += 1;
                    // Until the replay holds enough rows for a batch its rate limiter makes
                    // every sample wait out its deadline: the expected warm-up, not a fault.
                    let warming_up = !sampled
                        && matches!(
                            &error,
                            capture_replay::error::ReplayError::Status(status)
                                if status.code() == tonic::Code::DeadlineExceeded
                        );
                    if warming_up {
                        tracing::debug!(%error, failures, "waiting for the replay to fill");
                    } else if failures % 10 == 1 {
                        warn!(%error, failures, "sampling failed; retrying");
                    }
                    tokio::time::sleep(Duration::from_millis(100 * u64::from(failures.min(20))))
                        .await;
                    if failures.is_multiple_of(5)
                        && let Ok(fresh) = ReplayClient::connect(client_config.clone()).await
                    {
                        client = fresh;
                    }
                }
            }
        }
    });

    let stop = Arc::new(AtomicBool::new(false));
    let thread_stop = stop.clone();
    let thread_config = config.clone();
    let thread_store = store.clone();
    let worker = std::thread::Builder::new()
        .name("learner-update".into())
        .spawn(move || -> Result<(), LearnerError> {
            let mut window_start = Instant::now();
            let mut window_updates = 0u64;
            let mut waited = Duration::ZERO;
            loop {
                if thread_stop.load(Ordering::Relaxed)
                    || thread_config
                        .max_updates
                        .is_some_and(|max| counters.updates >= max)
                {
                    break;
                }
                let wait_start = Instant::now();
                let Some(batch) = incoming.blocking_recv() else {
                    break;
                };
                waited += wait_start.elapsed();
                let metrics = learner.update(&batch)?;
                counters.updates += 1;
                metrics::counter!("capture_learner_updates_total").increment(1);
                window_updates += 1;
                if counters
                    .updates
                    .is_multiple_of(thread_config.publish_every.max(1))
                {
                    counters.version = publish(
                        &thread_store,
                        &mut versions,
                        counters.updates,
                        learner.actor_bytes()?,
                    )?;
                }
                if let Some(dir) = &thread_config.checkpoint_dir
                    && counters
                        .updates
                        .is_multiple_of(thread_config.checkpoint_every.max(1))
                {
                    checkpoint::save_engine_with(
                        dir,
                        &learner,
                        &counters,
                        &thread_config.checkpoint_metadata,
                    )?;
                }
                let elapsed = window_start.elapsed();
                if elapsed >= Duration::from_secs(1) {
                    metrics::gauge!("capture_learner_weights_version").set(counters.version as f64);
                    metrics::gauge!("capture_learner_updates_per_second")
                        .set(window_updates as f64 / elapsed.as_secs_f64());
                    metrics::gauge!("capture_learner_wait_fraction")
                        .set(waited.as_secs_f64() / elapsed.as_secs_f64());
                    metrics::gauge!("capture_learner_critic_loss").set(metrics.critic_loss);
                    metrics::gauge!("capture_learner_alpha").set(metrics.alpha);
                    status.send_replace(LearnerStatus {
                        updates: counters.updates,
                        version: counters.version,
                        updates_per_s: window_updates as f64 / elapsed.as_secs_f64(),
                        wait_fraction: waited.as_secs_f64() / elapsed.as_secs_f64(),
                        last: Some(metrics),
                    });
                    window_start = Instant::now();
                    window_updates = 0;
                    waited = Duration::ZERO;
                }
            }
            if let Some(dir) = &thread_config.checkpoint_dir {
                checkpoint::save_engine_with(
                    dir,
                    &learner,
                    &counters,
                    &thread_config.checkpoint_metadata,
                )?;
                info!(updates = counters.updates, "learner checkpoint written");
                // Nothing is published after the final checkpoint.
                versions.release_unused()?;
            }
            status.send_modify(|s| {
                s.updates = counters.updates;
                s.version = counters.version;
            });
            Ok(())
        })
        .map_err(|e| LearnerError::Thread(e.to_string()))?;

    let finished = tokio::task::spawn_blocking({
        let stop = stop.clone();
        move || {
            let result = worker.join();
            stop.store(true, Ordering::Relaxed);
            result
        }
    });
    tokio::pin!(finished);
    let early = tokio::select! {
        _ = shutdown => None,
        joined = &mut finished => Some(joined),
    };
    stop.store(true, Ordering::Relaxed);
    // The update thread may be waiting for a batch: stop the prefetcher so it sees the end.
    prefetch.abort();
    let joined = match early {
        Some(joined) => joined,
        None => finished.await,
    }
    .map_err(|e| LearnerError::Thread(e.to_string()))?;
    joined.map_err(|_| LearnerError::Thread("the update thread panicked".into()))?
}

/// Publishes `blob` as the next version of `versions` and returns the last version handed
/// out. A store that already holds a newer version (published by something else in this
/// process) does not stop the learner: it logs, moves its versions past that one and
/// publishes there; if that fails too, it goes on training and publishes next time. Only a
/// reservation that cannot be written (see [`crate::versions`]) is an error.
fn publish(
    store: &ParameterStore,
    versions: &mut Versions,
    training_step: u64,
    blob: Vec<u8>,
) -> Result<u64, LearnerError> {
    let blob = Bytes::from(blob);
    let version = versions.issue()?;
    let Err(error) = store.publish(WeightsVersion::new(version, training_step, blob.clone()))
    else {
        return Ok(version);
    };
    let Some(current) = store.latest().map(|latest| latest.version) else {
        warn!(%error, version, "weights not published; training goes on");
        return Ok(version);
    };
    warn!(%error, version, current, "the store holds a newer version; publishing above it");
    versions.skip_past(current);
    let version = versions.issue()?;
    if let Err(error) = store.publish(WeightsVersion::new(version, training_step, blob)) {
        warn!(%error, version, "weights not published; training goes on");
    }
    Ok(version)
}
