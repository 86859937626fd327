//! [`Table`]: the ring buffer, the rate limiter and the sampling RNG behind
//! one short-held lock, with async insert and sample that wait on the limiter.
//!
//! The lock is held only to copy rows in or out (an insert of 1024
//! transitions of obs 60 / act 14 copies 0.56 MB, tens of µs) and to clone a
//! snapshot's segment handles; decoding, validation, packing and checkpoint
//! file writes run outside it.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use capture_proto::replay::v1::{InfoResponse, RateLimiterInfo, TransitionBatch};
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use tokio::sync::Notify;
use tracing::{info, warn};

use crate::batch::{BatchLimits, Transitions};
use crate::buffer::RingBuffer;
use crate::checkpoint::{self, CheckpointData, ExpectedShape, RngState};
use crate::config::ReplayConfig;
use crate::error::ReplayError;
use crate::rate_limiter::{self, RateLimiter, Side, WaitCounters};

/// Result of a stored insert.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inserted {
    /// Transitions held after the insert.
    pub size: u64,
    /// Transitions inserted since creation.
    pub total_inserted: u64,
}

/// A sampled batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampled {
    /// The transitions.
    pub transitions: Transitions,
    /// Their slots.
    pub indices: Vec<u64>,
    /// Transitions held when drawn.
    pub size: u64,
    /// Transitions inserted when drawn.
    pub total_inserted: u64,
}

/// What a checkpoint wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointReport {
    /// The file.
    pub path: PathBuf,
    /// Its length.
    pub bytes: u64,
    /// Transitions in it.
    pub size: u64,
    /// Wall time of the whole checkpoint.
    pub duration: Duration,
    /// Time the table lock was held for the snapshot.
    pub blocked: Duration,
    /// Segments inserts had to copy while the file was written.
    pub copy_on_write_segments: u64,
    /// Longest such copy (an insert was blocked that long at most).
    pub longest_copy: Duration,
}

struct State {
    buffer: RingBuffer,
    limiter: RateLimiter,
    rng: ChaCha12Rng,
    total_inserted: u64,
    total_sampled: u64,
    closed: bool,
    last_checkpoint_path: Option<PathBuf>,
}

/// The replay table; share it behind an `Arc`.
pub struct Table {
    config: ReplayConfig,
    limits: BatchLimits,
    state: Mutex<State>,
    inserts_ready: Notify,
    samples_ready: Notify,
    waits: WaitCounters,
    insert_batches: AtomicU64,
    sample_requests: AtomicU64,
    rejected_batches: AtomicU64,
    checkpoints_written: AtomicU64,
    checkpoint_running: tokio::sync::Mutex<()>,
    closing: tokio::sync::watch::Sender<bool>,
}

impl std::fmt::Debug for Table {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("Table")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Table {
    /// An empty table.
    pub fn new(config: ReplayConfig) -> Result<Self, ReplayError> {
        config.validate()?;
        let buffer = RingBuffer::with_extras(
            config.obs_dim as usize,
            config.act_dim as usize,
            config.extras_dim as usize,
            config.capacity as usize,
        );
        let limiter = RateLimiter::new(config.rate_limiter.clone(), 0, 0);
        Ok(Self::from_parts(config, buffer, limiter, 0, 0, None, None))
    }

    /// A table restored from `checkpoint.dir/replay.ckpt` when it exists and
    /// `restore_on_start` is set; empty otherwise. Blocking (reads the file).
    pub fn open(config: ReplayConfig) -> Result<Self, ReplayError> {
        config.validate()?;
        let Some(dir) = config.checkpoint.dir.clone() else {
            return Self::new(config);
        };
        let path = checkpoint::path_in(&dir);
        if !config.checkpoint.restore_on_start || !path.exists() {
            return Self::new(config);
        }
        let started = Instant::now();
        let data = checkpoint::read(
            &path,
            ExpectedShape {
                obs_dim: config.obs_dim as usize,
                act_dim: config.act_dim as usize,
                extras_dim: config.extras_dim as usize,
                capacity: config.capacity as usize,
            },
        )?;
        let size = data.buffer.size;
        let buffer = RingBuffer::from_snapshot(data.buffer);
        let limiter = RateLimiter::new(
            config.rate_limiter.clone(),
            data.limiter_inserted,
            data.limiter_sampled,
        );
        info!(
            size,
            total_inserted = data.total_inserted,
            millis = started.elapsed().as_millis() as u64,
            path = %path.display(),
            "restored checkpoint"
        );
        Ok(Self::from_parts(
            config,
            buffer,
            limiter,
            data.total_inserted,
            data.total_sampled,
            data.rng,
            Some(path),
        ))
    }

    fn from_parts(
        config: ReplayConfig,
        buffer: RingBuffer,
        limiter: RateLimiter,
        total_inserted: u64,
        total_sampled: u64,
        rng: Option<RngState>,
        last_checkpoint_path: Option<PathBuf>,
    ) -> Self {
        let limits = BatchLimits::with_extras(
            config.obs_dim,
            config.act_dim,
            config.extras_dim,
            config.max_batch,
        );
        let rng = rng.map_or_else(|| ChaCha12Rng::seed_from_u64(config.seed), |r| r.restore());
        Self {
            limits,
            state: Mutex::new(State {
                buffer,
                limiter,
                rng,
                total_inserted,
                total_sampled,
                closed: false,
                last_checkpoint_path,
            }),
            config,
            inserts_ready: Notify::new(),
            samples_ready: Notify::new(),
            waits: WaitCounters::default(),
            insert_batches: AtomicU64::new(0),
            sample_requests: AtomicU64::new(0),
            rejected_batches: AtomicU64::new(0),
            checkpoints_written: AtomicU64::new(0),
            checkpoint_running: tokio::sync::Mutex::new(()),
            closing: tokio::sync::watch::Sender::new(false),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ReplayConfig {
        &self.config
    }

    /// What batches must match.
    pub fn limits(&self) -> &BatchLimits {
        &self.limits
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Decodes and validates a wire batch; counts refusals.
    pub fn decode(&self, batch: &TransitionBatch) -> Result<Transitions, ReplayError> {
        Transitions::from_proto(batch, &self.limits).inspect_err(|error| {
            self.rejected_batches.fetch_add(1, Ordering::Relaxed);
            warn!(%error, "refused insert batch");
        })
    }

    /// Stores a validated batch once the rate limiter admits it.
    pub async fn insert(&self, transitions: &Transitions) -> Result<Inserted, ReplayError> {
        let count = transitions.count() as u64;
        let inserted = rate_limiter::admit(
            &self.state,
            &self.inserts_ready,
            &self.waits,
            Side::Insert,
            None,
            |state| {
                if state.closed {
                    return Err(ReplayError::ShuttingDown);
                }
                if !state.limiter.can_insert(count) {
                    return Ok(None);
                }
                state.buffer.push(transitions);
                state.limiter.record_insert(count);
                state.total_inserted += count;
                Ok(Some(Inserted {
                    size: state.buffer.len() as u64,
                    total_inserted: state.total_inserted,
                }))
            },
        )
        .await?;
        self.insert_batches.fetch_add(1, Ordering::Relaxed);
        self.samples_ready.notify_waiters();
        metrics::counter!("capture_replay_inserted_transitions_total").increment(count);
        metrics::gauge!("capture_replay_size").set(inserted.size as f64);
        metrics::gauge!("capture_replay_fill")
            .set(inserted.size as f64 / self.config.capacity.max(1) as f64);
        Ok(inserted)
    }

    /// Stores rows replayed from the insert log at start, without waiting on the rate limiter
    /// (which counts them as inserted): `total_inserted` becomes at least
    /// `first_row + rows`.
    pub fn restore_rows(&self, first_row: u64, transitions: &Transitions) {
        let count = transitions.count() as u64;
        let mut state = self.lock();
        state.buffer.push(transitions);
        state.limiter.record_insert(count);
        state.total_inserted = state.total_inserted.max(first_row + count);
    }

    /// Draws `batch_size` transitions once the rate limiter admits it; a
    /// zero `timeout` waits as long as the caller does.
    pub async fn sample(&self, batch_size: u32, timeout: Duration) -> Result<Sampled, ReplayError> {
        if batch_size == 0 || batch_size > self.config.max_batch {
            return Err(ReplayError::SampleSize {
                requested: batch_size,
                max: self.config.max_batch,
            });
        }
        let count = batch_size as usize;
        let sampled = rate_limiter::admit(
            &self.state,
            &self.samples_ready,
            &self.waits,
            Side::Sample,
            rate_limiter::deadline_after(timeout),
            |state| {
                if state.closed {
                    return Err(ReplayError::ShuttingDown);
                }
                if !state.limiter.can_sample() {
                    return Ok(None);
                }
                if state.buffer.is_empty() {
                    return Err(ReplayError::EmptyBuffer);
                }
                let State {
                    buffer,
                    rng,
                    limiter,
                    ..
                } = &mut *state;
                let (transitions, indices) = buffer.sample(rng, count);
                limiter.record_sample(count as u64);
                state.total_sampled += count as u64;
                Ok(Some(Sampled {
                    transitions,
                    indices,
                    size: state.buffer.len() as u64,
                    total_inserted: state.total_inserted,
                }))
            },
        )
        .await?;
        self.sample_requests.fetch_add(1, Ordering::Relaxed);
        self.inserts_ready.notify_waiters();
        metrics::counter!("capture_replay_sampled_transitions_total").increment(count as u64);
        let insert_waits = self.waits.totals(Side::Insert);
        let sample_waits = self.waits.totals(Side::Sample);
        metrics::gauge!("capture_replay_rate_limiter_insert_waits").set(insert_waits.waits as f64);
        metrics::gauge!("capture_replay_rate_limiter_sample_waits").set(sample_waits.waits as f64);
        Ok(sampled)
    }

    /// Turns the rate limiter on or off at run time (see
    /// [`RateLimiter::set_enabled`] for what enabling after a preload does).
    pub fn set_rate_limiter_enabled(&self, enabled: bool) {
        {
            let mut state = self.lock();
            let size = state.buffer.len() as u64;
            state.limiter.set_enabled(enabled, size);
        }
        self.inserts_ready.notify_waiters();
        self.samples_ready.notify_waiters();
    }

    /// Refuses new requests and releases every waiting one with
    /// [`ReplayError::ShuttingDown`].
    pub fn close(&self) {
        self.lock().closed = true;
        self.closing.send_replace(true);
        self.inserts_ready.notify_waiters();
        self.samples_ready.notify_waiters();
    }

    /// Resolves once [`Self::close`] was called; open streams end on it so a
    /// graceful shutdown does not wait for clients that never hang up.
    pub async fn closed(&self) {
        let mut closing = self.closing.subscribe();
        let _ = closing.wait_for(|closed| *closed).await;
    }

    /// All slots `0..size` in slot order (tests, tools; copies everything).
    pub fn contents(&self) -> Transitions {
        self.lock().buffer.to_transitions()
    }

    /// Size, counters and limiter state.
    pub fn info(&self) -> InfoResponse {
        let state = self.lock();
        let limiter = &state.limiter;
        let inserts = self.waits.totals(Side::Insert);
        let samples = self.waits.totals(Side::Sample);
        InfoResponse {
            size: state.buffer.len() as u64,
            capacity: state.buffer.capacity() as u64,
            obs_dim: self.config.obs_dim,
            act_dim: self.config.act_dim,
            extras_dim: self.config.extras_dim,
            spec_version: self.limits.spec_version,
            max_batch: self.config.max_batch,
            total_inserted: state.total_inserted,
            total_sampled: state.total_sampled,
            insert_batches: self.insert_batches.load(Ordering::Relaxed),
            sample_requests: self.sample_requests.load(Ordering::Relaxed),
            rejected_batches: self.rejected_batches.load(Ordering::Relaxed),
            rate_limiter: Some(RateLimiterInfo {
                enabled: limiter.config().enabled,
                samples_per_insert: limiter.config().samples_per_insert,
                tolerance: limiter.config().tolerance,
                min_size_to_sample: limiter.config().min_size_to_sample,
                current_ratio: limiter.current_ratio(),
                diff: limiter.diff(),
                min_diff: limiter.min_diff(),
                max_diff: limiter.max_diff(),
                insert_waits: inserts.waits,
                insert_wait_micros: inserts.waited_micros,
                sample_waits: samples.waits,
                sample_wait_micros: samples.waited_micros,
                inserts_waiting: inserts.waiting,
                samples_waiting: samples.waiting,
            }),
            checkpoints_written: self.checkpoints_written.load(Ordering::Relaxed),
            last_checkpoint_path: state
                .last_checkpoint_path
                .as_ref()
                .map(|path| path.display().to_string())
                .unwrap_or_default(),
        }
    }

    /// Writes `checkpoint.dir/replay.ckpt` now. The table lock is held only to
    /// share the segments; the file is written on a blocking thread while
    /// inserts and samples go on. One checkpoint runs at a time.
    pub async fn checkpoint(&self) -> Result<CheckpointReport, ReplayError> {
        let Some(dir) = self.config.checkpoint.dir.clone() else {
            return Err(ReplayError::NoCheckpointDir);
        };
        let _running = self.checkpoint_running.lock().await;
        let started = Instant::now();
        let (data, copies_before) = {
            let state = self.lock();
            let data = CheckpointData {
                buffer: state.buffer.snapshot(),
                total_inserted: state.total_inserted,
                total_sampled: state.total_sampled,
                limiter_inserted: state.limiter.inserted(),
                limiter_sampled: state.limiter.sampled(),
                rng: Some(RngState::of(&state.rng)),
            };
            (data, state.buffer.copy_on_write_stats())
        };
        let blocked = started.elapsed();
        let size = data.buffer.size as u64;
        let write_dir = dir.clone();
        let bytes = tokio::task::spawn_blocking(move || checkpoint::write(&write_dir, &data))
            .await
            .map_err(|error| ReplayError::Task(error.to_string()))??;
        let path = checkpoint::path_in(&dir);
        let copies_after = {
            let mut state = self.lock();
            state.last_checkpoint_path = Some(path.clone());
            state.buffer.copy_on_write_stats()
        };
        self.checkpoints_written.fetch_add(1, Ordering::Relaxed);
        let report = CheckpointReport {
            path,
            bytes,
            size,
            duration: started.elapsed(),
            blocked,
            copy_on_write_segments: copies_after.copies - copies_before.copies,
            longest_copy: copies_after.longest,
        };
        info!(
            size,
            bytes,
            millis = report.duration.as_millis() as u64,
            blocked_micros = blocked.as_micros() as u64,
            copied_segments = report.copy_on_write_segments,
            longest_copy_micros = report.longest_copy.as_micros() as u64,
            path = %report.path.display(),
            "wrote checkpoint"
        );
        Ok(report)
    }
}
