//! Samples-per-insert rate limiter in the manner of Reverb's
//! `SampleToInsertRatio`, and the notification-based wait that enforces it.
//!
//! With `diff = inserted * samples_per_insert - sampled` (both counted in
//! transitions):
//! - a sample waits while fewer than `min_size_to_sample` transitions were
//!   inserted, or while `diff < min_diff`;
//! - an insert waits while it would take the inserted count past
//!   `min_size_to_sample` and `diff > max_diff`;
//!
//! where `min_diff = samples_per_insert * min_size_to_sample - tolerance` and
//! `max_diff = samples_per_insert * min_size_to_sample + tolerance`. The bound
//! is checked before a request, so a request of any size is eventually
//! admitted and one request may overshoot by its own size; the two wait
//! conditions never hold together, so the limiter cannot deadlock.
//!
//! Waiting uses [`tokio::sync::Notify`]: a waiter registers interest before it
//! checks the condition under the table lock, and every insert or sample
//! notifies the other side, so no wake-up is lost and nothing polls.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use tokio::sync::Notify;
use tokio::time::Instant;

use crate::config::RateLimiterConfig;
use crate::error::ReplayError;

/// Counts and bounds of the limiter.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    config: RateLimiterConfig,
    inserted: u64,
    sampled: u64,
}

impl RateLimiter {
    /// A limiter that has seen `inserted` and `sampled` transitions (restored
    /// checkpoints) or none.
    pub fn new(config: RateLimiterConfig, inserted: u64, sampled: u64) -> Self {
        Self {
            config,
            inserted,
            sampled,
        }
    }

    /// Its settings.
    pub fn config(&self) -> &RateLimiterConfig {
        &self.config
    }

    /// Transitions inserted as counted by the limiter.
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Transitions sampled as counted by the limiter.
    pub fn sampled(&self) -> u64 {
        self.sampled
    }

    /// `inserted * samples_per_insert - sampled`.
    pub fn diff(&self) -> f64 {
        self.inserted as f64 * self.config.samples_per_insert - self.sampled as f64
    }

    /// Lower bound of [`Self::diff`] for samples.
    pub fn min_diff(&self) -> f64 {
        self.config.samples_per_insert * self.config.min_size_to_sample as f64
            - self.config.tolerance
    }

    /// Upper bound of [`Self::diff`] for inserts.
    pub fn max_diff(&self) -> f64 {
        self.config.samples_per_insert * self.config.min_size_to_sample as f64
            + self.config.tolerance
    }

    /// Sampled per inserted; 0 before the first insert.
    pub fn current_ratio(&self) -> f64 {
        if self.inserted == 0 {
            return 0.0;
        }
        self.sampled as f64 / self.inserted as f64
    }

    /// True when an insert of `count` transitions may proceed now.
    pub fn can_insert(&self, count: u64) -> bool {
        !self.config.enabled
            || self.inserted + count <= self.config.min_size_to_sample
            || self.diff() <= self.max_diff()
    }

    /// True when a sample may proceed now.
    pub fn can_sample(&self) -> bool {
        !self.config.enabled
            || (self.inserted >= self.config.min_size_to_sample && self.diff() >= self.min_diff())
    }

    /// Counts an admitted insert.
    pub fn record_insert(&mut self, count: u64) {
        self.inserted += count;
    }

    /// Counts an admitted sample.
    pub fn record_sample(&mut self, count: u64) {
        self.sampled += count;
    }

    /// Turns the limiter on or off. Turning it on after a bulk preload of
    /// `size` transitions restarts the counts as if exactly
    /// `min(size, min_size_to_sample)` were inserted and nothing sampled, so
    /// training starts at the target ratio instead of owing samples for the
    /// whole preload.
    pub fn set_enabled(&mut self, enabled: bool, size: u64) {
        if enabled && !self.config.enabled {
            self.inserted = size.min(self.config.min_size_to_sample);
            self.sampled = 0;
        }
        self.config.enabled = enabled;
    }
}

/// Which side of the limiter a request is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// An insert.
    Insert,
    /// A sample.
    Sample,
}

/// Waits seen by the limiter, per side.
#[derive(Debug, Default)]
pub struct WaitCounters {
    insert: SideCounters,
    sample: SideCounters,
}

#[derive(Debug, Default)]
struct SideCounters {
    waits: AtomicU64,
    waited_micros: AtomicU64,
    waiting: AtomicU64,
}

/// Totals of one side of [`WaitCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WaitTotals {
    /// Requests that had to wait.
    pub waits: u64,
    /// Total time waited, in microseconds.
    pub waited_micros: u64,
    /// Requests waiting now.
    pub waiting: u64,
}

impl WaitCounters {
    fn side(&self, side: Side) -> &SideCounters {
        match side {
            Side::Insert => &self.insert,
            Side::Sample => &self.sample,
        }
    }

    /// Totals of one side.
    pub fn totals(&self, side: Side) -> WaitTotals {
        let counters = self.side(side);
        WaitTotals {
            waits: counters.waits.load(Ordering::Relaxed),
            waited_micros: counters.waited_micros.load(Ordering::Relaxed),
            waiting: counters.waiting.load(Ordering::Relaxed),
        }
    }
}

/// Marks a request as waiting until dropped, cancellation included.
struct WaitGuard<'a> {
    counters: &'a SideCounters,
    since: Instant,
}

impl<'a> WaitGuard<'a> {
    fn start(counters: &'a SideCounters) -> Self {
        counters.waits.fetch_add(1, Ordering::Relaxed);
        counters.waiting.fetch_add(1, Ordering::Relaxed);
        Self {
            counters,
            since: Instant::now(),
        }
    }
}

impl Drop for WaitGuard<'_> {
    fn drop(&mut self) {
        let micros = u64::try_from(self.since.elapsed().as_micros()).unwrap_or(u64::MAX);
        self.counters
            .waited_micros
            .fetch_add(micros, Ordering::Relaxed);
        self.counters.waiting.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Runs `attempt` under `state`'s lock until it admits the request.
///
/// `attempt` returns `Ok(Some(value))` once it admitted and performed the
/// request, `Ok(None)` to wait for `ready` and try again, or an error. A
/// `deadline` turns a long wait into [`ReplayError::RateLimiterTimeout`].
pub(crate) async fn admit<S, T>(
    state: &Mutex<S>,
    ready: &Notify,
    counters: &WaitCounters,
    side: Side,
    deadline: Option<Instant>,
    mut attempt: impl FnMut(&mut S) -> Result<Option<T>, ReplayError>,
) -> Result<T, ReplayError> {
    let mut guard: Option<WaitGuard<'_>> = None;
    loop {
        let notified = ready.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        {
            let mut locked = state
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if let Some(value) = attempt(&mut locked)? {
                return Ok(value);
            }
        }
        let waiting = guard.get_or_insert_with(|| WaitGuard::start(counters.side(side)));
        match deadline {
            None => notified.await,
            Some(deadline) => {
                if tokio::time::timeout_at(deadline, notified).await.is_err() {
                    return Err(ReplayError::RateLimiterTimeout {
                        waited: waiting.since.elapsed(),
                    });
                }
            }
        }
    }
}

/// A deadline `timeout` from now; none for a zero timeout.
pub(crate) fn deadline_after(timeout: Duration) -> Option<Instant> {
    if timeout.is_zero() {
        return None;
    }
    Some(Instant::now() + timeout)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limiter(samples_per_insert: f64, tolerance: f64, min_size_to_sample: u64) -> RateLimiter {
        RateLimiter::new(
            RateLimiterConfig {
                enabled: true,
                samples_per_insert,
                tolerance,
                min_size_to_sample,
            },
            0,
            0,
        )
    }

    #[test]
    fn samples_wait_for_min_size() {
        let mut limiter = limiter(1.0, 5.0, 10);
        assert!(!limiter.can_sample());
        limiter.record_insert(9);
        assert!(!limiter.can_sample());
        limiter.record_insert(1);
        assert!(limiter.can_sample());
    }

    #[test]
    fn inserts_wait_when_samples_fall_behind() {
        let mut limiter = limiter(1.0, 5.0, 10);
        limiter.record_insert(16);
        assert!(!limiter.can_insert(1));
        limiter.record_sample(1);
        assert!(limiter.can_insert(1));
    }

    #[test]
    fn samples_wait_when_they_run_ahead() {
        let mut limiter = limiter(2.0, 4.0, 10);
        limiter.record_insert(10);
        limiter.record_sample(24);
        assert!(!limiter.can_sample());
        assert!(limiter.can_insert(1));
        limiter.record_insert(9);
        assert!(!limiter.can_sample());
        limiter.record_insert(1);
        assert!(limiter.can_sample());
    }

    #[test]
    fn never_both_blocked() {
        for inserted in 0..40 {
            for sampled in 0..80 {
                let limiter = RateLimiter::new(
                    RateLimiterConfig {
                        enabled: true,
                        samples_per_insert: 2.0,
                        tolerance: 3.0,
                        min_size_to_sample: 10,
                    },
                    inserted,
                    sampled,
                );
                assert!(limiter.can_insert(7) || limiter.can_sample());
            }
        }
    }

    #[test]
    fn enabling_after_preload_starts_balanced() {
        let mut limiter = limiter(256.0, 1000.0, 100);
        limiter.set_enabled(false, 0);
        limiter.record_insert(100_000);
        limiter.set_enabled(true, 100_000);
        assert!(limiter.can_insert(1));
        assert!(limiter.can_sample());
        assert_eq!(limiter.inserted(), 100);
    }
}
