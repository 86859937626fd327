//! [`ReplayConfig`]: every setting of the replay server, with typed defaults.
//!
//! Read from TOML with [`ReplayConfig::from_toml_str`]; unknown keys are
//! refused. Tokens are better kept out of files: [`ReplayConfig::with_env_overrides`]
//! reads `CAPTURE_REPLAY_WRITE_TOKEN` and `CAPTURE_REPLAY_READ_TOKEN`.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::ReplayError;
pub use crate::listener::ConnectionLimits;
use crate::tls::ServerTls;

/// Largest weights version accepted by default, either way: 256 MiB. The actor
/// blob of the reference networks is under 2 MB.
pub const DEFAULT_MAX_WEIGHTS_BYTES: u64 = 256 << 20;

/// Environment variable that overrides [`AuthConfig::write_token`].
pub const WRITE_TOKEN_ENV: &str = "CAPTURE_REPLAY_WRITE_TOKEN";
/// Environment variable that overrides [`AuthConfig::read_token`].
pub const READ_TOKEN_ENV: &str = "CAPTURE_REPLAY_READ_TOKEN";

/// Bytes a `SampleResponse` spends per row besides the row's columns: its slot
/// in `indices`, a packed `uint64` varint of at most 10 bytes.
pub const SAMPLE_INDEX_BYTES: u64 = 10;
/// Bytes a `SampleResponse` spends on everything but its rows: tags and length
/// prefixes of the batch and its seven columns, the five `uint32` fields of the
/// batch, `size` and `total_inserted` (about 110 bytes at most), with room to spare.
pub const SAMPLE_FRAMING_BYTES: u64 = 1024;

/// Settings of the replay server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// Transitions the ring buffer holds; the oldest are overwritten. Default 1,000,000.
    pub capacity: u64,
    /// Observation length in f32 values. Default 60.
    pub obs_dim: u32,
    /// Action length in f32 values. Default 14.
    pub act_dim: u32,
    /// Extras length in f32 values: per-row values the learner may train on
    /// that are not part of the observation the policy sees — for example an
    /// expert's action label for behaviour cloning, or privileged simulator
    /// state for an asymmetric critic. Opaque to the replay. Default 0 (none).
    #[serde(default)]
    pub extras_dim: u32,
    /// Largest insert batch (`count`) and sample `batch_size`. Default 4096.
    pub max_batch: u32,
    /// Largest gRPC message decoded or encoded, in bytes. Default 8 MiB:
    /// a full 4096-transition batch of obs 60 / act 14 is 2.2 MB. It must hold
    /// a `Sample` response of `max_batch` rows ([`ReplayConfig::sample_response_bytes`]).
    pub max_message_bytes: usize,
    /// Largest weights version a hosted parameter store accepts over the wire
    /// (`PublishWeights`), in bytes; a larger `total_bytes` is refused with
    /// RESOURCE_EXHAUSTED before anything is allocated. Default 256 MiB.
    pub max_weights_bytes: u64,
    /// Seed of the sampling RNG. Default 0.
    pub seed: u64,
    /// Samples-per-insert rate limiter.
    pub rate_limiter: RateLimiterConfig,
    /// Checkpoints on disk.
    pub checkpoint: CheckpointConfig,
    /// Bearer tokens; no token configured disables authentication.
    pub auth: AuthConfig,
    /// TLS certificate and key; none serves plaintext. Default none.
    pub tls: Option<ServerTls>,
    /// Bounds on connections, streams and the bytes of inserts waiting (`[limits]`).
    pub limits: ConnectionLimits,
    /// What an acknowledged insert promises: in memory (default) or synced to an insert log
    /// (`[durability]`, `crate::insert_log`).
    pub durability: DurabilityConfig,
}

/// Settings of the samples-per-insert rate limiter (Reverb's SampleToInsertRatio).
///
/// Samples are counted in transitions: a `Sample` of `batch_size` 256 counts
/// 256. One gradient step of batch 256 per environment step is therefore
/// `samples_per_insert = 256`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RateLimiterConfig {
    /// False admits every request at once (bulk preloads). Default true.
    pub enabled: bool,
    /// Target transitions sampled per transition inserted. Default 256.
    pub samples_per_insert: f64,
    /// Allowed distance from the target, in sampled transitions. Default
    /// 256,000 (about 1000 inserted transitions of slack at the default ratio).
    pub tolerance: f64,
    /// Transitions inserted before the first sample is served. Default 10,000.
    pub min_size_to_sample: u64,
}

/// Settings of checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CheckpointConfig {
    /// Directory of `replay.ckpt`; none disables checkpoints. Default none.
    pub dir: Option<PathBuf>,
    /// Seconds between periodic checkpoints; 0 disables them. Default 600.
    pub interval_secs: u64,
    /// Restore `dir/replay.ckpt` at start when it exists. Default true.
    pub restore_on_start: bool,
    /// Write a checkpoint when the server shuts down. Default true.
    pub on_shutdown: bool,
}

/// Bearer tokens of the replay and parameter services.
#[derive(Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthConfig {
    /// Token that allows every method. Default none.
    pub write_token: Option<String>,
    /// Token that allows `Sample`, `Info`, `GetWeights`, `WatchWeights`. Default none.
    pub read_token: Option<String>,
}

impl std::fmt::Debug for AuthConfig {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("AuthConfig")
            .field(
                "write_token",
                &self.write_token.as_ref().map(|_| "<redacted>"),
            )
            .field(
                "read_token",
                &self.read_token.as_ref().map(|_| "<redacted>"),
            )
            .finish()
    }
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            capacity: 1_000_000,
            obs_dim: 60,
            act_dim: 14,
            extras_dim: 0,
            max_batch: 4096,
            max_message_bytes: 8 << 20,
            max_weights_bytes: DEFAULT_MAX_WEIGHTS_BYTES,
            seed: 0,
            rate_limiter: RateLimiterConfig::default(),
            checkpoint: CheckpointConfig::default(),
            auth: AuthConfig::default(),
            tls: None,
            limits: ConnectionLimits::default(),
            durability: DurabilityConfig::default(),
        }
    }
}

impl Default for RateLimiterConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            samples_per_insert: 256.0,
            tolerance: 256_000.0,
            min_size_to_sample: 10_000,
        }
    }
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        Self {
            dir: None,
            interval_secs: 600,
            restore_on_start: true,
            on_shutdown: true,
        }
    }
}

impl CheckpointConfig {
    /// Period of the checkpoint schedule; none when disabled.
    pub fn interval(&self) -> Option<Duration> {
        if self.dir.is_none() || self.interval_secs == 0 {
            return None;
        }
        Some(Duration::from_secs(self.interval_secs))
    }
}

impl AuthConfig {
    /// True when at least one token is configured.
    pub fn enabled(&self) -> bool {
        self.write_token.is_some() || self.read_token.is_some()
    }
}

impl ReplayConfig {
    /// Parses TOML and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, ReplayError> {
        let config: Self =
            toml_from_str(text).map_err(|error| ReplayError::Config(error.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Replaces the tokens with `CAPTURE_REPLAY_WRITE_TOKEN` /
    /// `CAPTURE_REPLAY_READ_TOKEN` where those are set.
    pub fn with_env_overrides(mut self) -> Self {
        if let Ok(token) = std::env::var(WRITE_TOKEN_ENV) {
            self.auth.write_token = Some(token);
        }
        if let Ok(token) = std::env::var(READ_TOKEN_ENV) {
            self.auth.read_token = Some(token);
        }
        self
    }

    /// Bytes of one stored transition: obs, action, reward, next_obs, the two
    /// flags and the extras, 4 bytes each.
    pub fn transition_bytes(&self) -> u64 {
        (2 * u64::from(self.obs_dim) + u64::from(self.act_dim) + u64::from(self.extras_dim) + 3) * 4
    }

    /// Encoded size bound of a `Sample` response of `max_batch` rows: every row's
    /// columns ([`Self::transition_bytes`]) and its index ([`SAMPLE_INDEX_BYTES`]),
    /// plus [`SAMPLE_FRAMING_BYTES`]. An `Insert` request of `max_batch` rows is
    /// smaller (no indices), so this bounds both.
    pub fn sample_response_bytes(&self) -> u64 {
        u64::from(self.max_batch) * (self.transition_bytes() + SAMPLE_INDEX_BYTES)
            + SAMPLE_FRAMING_BYTES
    }

    /// Checks every setting; the message names the first bad one.
    pub fn validate(&self) -> Result<(), ReplayError> {
        let fail = |message: String| Err(ReplayError::Config(message));
        if self.capacity == 0 {
            return fail("capacity must be at least 1".into());
        }
        if self.capacity > u64::from(u32::MAX) * 16 {
            return fail(format!("capacity {} is too large", self.capacity));
        }
        if self.obs_dim == 0 || self.act_dim == 0 {
            return fail("obs_dim and act_dim must be at least 1".into());
        }
        if self.max_batch == 0 {
            return fail("max_batch must be at least 1".into());
        }
        if self.max_message_bytes < 1024 {
            return fail("max_message_bytes must be at least 1024".into());
        }
        let needed = self.sample_response_bytes();
        if needed > self.max_message_bytes as u64 {
            return fail(format!(
                "max_batch {} of {} bytes per row needs messages of up to {needed} bytes \
                 (rows, their sample indices and framing), more than max_message_bytes {}: \
                 lower max_batch or raise max_message_bytes",
                self.max_batch,
                self.transition_bytes(),
                self.max_message_bytes
            ));
        }
        let max_weights_chunks =
            u64::from(u32::MAX) * capture_proto::MAX_WEIGHTS_CHUNK_BYTES as u64;
        if self.max_weights_bytes == 0 || self.max_weights_bytes > max_weights_chunks {
            return fail(format!(
                "max_weights_bytes must be between 1 and {max_weights_chunks}, is {}",
                self.max_weights_bytes
            ));
        }
        let limiter = &self.rate_limiter;
        if !(limiter.samples_per_insert.is_finite() && limiter.samples_per_insert > 0.0) {
            return fail("rate_limiter.samples_per_insert must be finite and positive".into());
        }
        if !(limiter.tolerance.is_finite() && limiter.tolerance >= 0.0) {
            return fail("rate_limiter.tolerance must be finite and not negative".into());
        }
        if limiter.min_size_to_sample == 0 {
            return fail("rate_limiter.min_size_to_sample must be at least 1".into());
        }
        if limiter.enabled && limiter.min_size_to_sample > self.capacity {
            return fail(format!(
                "rate_limiter.min_size_to_sample {} exceeds capacity {}",
                limiter.min_size_to_sample, self.capacity
            ));
        }
        self.limits.validate("limits")?;
        self.durability.validate()?;
        self.auth.validate("auth")
    }
}

impl AuthConfig {
    /// Checks the tokens of the config section `section` (`auth`, `parameters_auth`): a read
    /// token needs a write token, and every token is non-empty printable ascii.
    pub fn validate(&self, section: &str) -> Result<(), ReplayError> {
        if self.read_token.is_some() && self.write_token.is_none() {
            return Err(ReplayError::Config(format!(
                "{section}.read_token needs {section}.write_token as well"
            )));
        }
        for token in [&self.write_token, &self.read_token].into_iter().flatten() {
            let printable = token.bytes().all(|byte| byte.is_ascii_graphic());
            if token.is_empty() || !printable {
                return Err(ReplayError::Config(format!(
                    "{section} tokens must be non-empty printable ascii"
                )));
            }
        }
        Ok(())
    }
}

fn toml_from_str(text: &str) -> Result<ReplayConfig, toml::de::Error> {
    toml::from_str(text)
}

/// What an acknowledged insert promises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// Acknowledged once the rows are in memory (the default).
    #[default]
    Memory,
    /// Acknowledged once the batch is synced to the insert log.
    Log,
}

/// `[durability]` of the replay's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DurabilityConfig {
    /// `memory` (default) or `log`.
    pub mode: Durability,
    /// Directory of the log's segments; required with `mode = "log"`.
    pub dir: Option<PathBuf>,
    /// A segment past this many bytes is closed and the next one opened. Default 64 MiB.
    pub segment_bytes: u64,
}

impl Default for DurabilityConfig {
    fn default() -> Self {
        Self {
            mode: Durability::Memory,
            dir: None,
            segment_bytes: 64 << 20,
        }
    }
}

impl DurabilityConfig {
    /// Checks that the log mode has a directory and a sane segment size.
    pub fn validate(&self) -> Result<(), ReplayError> {
        if self.mode == Durability::Log && self.dir.is_none() {
            return Err(ReplayError::Config(
                "durability.mode = \"log\" needs durability.dir".into(),
            ));
        }
        if self.segment_bytes < 1 << 20 {
            return Err(ReplayError::Config(format!(
                "durability.segment_bytes must be at least 1 MiB, is {}",
                self.segment_bytes
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        assert!(ReplayConfig::default().validate().is_ok());
    }

    #[test]
    fn extras_default_to_none_and_count_in_the_transition_bytes() -> Result<(), ReplayError> {
        let without = ReplayConfig::from_toml_str("obs_dim = 3\nact_dim = 2\n")?;
        assert_eq!(without.extras_dim, 0);
        assert_eq!(without.transition_bytes(), (2 * 3 + 2 + 3) * 4);
        let with = ReplayConfig::from_toml_str("obs_dim = 3\nact_dim = 2\nextras_dim = 5\n")?;
        assert_eq!(with.extras_dim, 5);
        assert_eq!(with.transition_bytes(), (2 * 3 + 2 + 5 + 3) * 4);
        Ok(())
    }

    #[test]
    fn unknown_keys_are_refused() {
        let error = ReplayConfig::from_toml_str("capacityy = 3\n");
        assert!(matches!(error, Err(ReplayError::Config(_))));
    }

    #[test]
    fn toml_overrides_defaults() -> Result<(), ReplayError> {
        let config = ReplayConfig::from_toml_str(
            "capacity = 100\n[rate_limiter]\nmin_size_to_sample = 10\n[checkpoint]\ndir = \"/tmp/x\"\n",
        )?;
        assert_eq!(config.capacity, 100);
        assert_eq!(config.rate_limiter.min_size_to_sample, 10);
        assert_eq!(config.rate_limiter.samples_per_insert, 256.0);
        assert_eq!(config.checkpoint.interval(), Some(Duration::from_secs(600)));
        Ok(())
    }
}
