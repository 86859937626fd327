//! [`ReplayConfig`]: every setting of the replay server, with typed defaults.
//!
//! Read from TOML with [`ReplayConfig::from_toml_str`]; unknown keys are
//! refused. Tokens are better kept out of files: [`ReplayConfig::with_env_overrides`]
//! reads `CAPTURE_REPLAY_WRITE_TOKEN` and `CAPTURE_REPLAY_READ_TOKEN`.

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::ReplayError;
use crate::tls::ServerTls;

/// Environment variable that overrides [`AuthConfig::write_token`].
pub const WRITE_TOKEN_ENV: &str = "CAPTURE_REPLAY_WRITE_TOKEN";
/// Environment variable that overrides [`AuthConfig::read_token`].
pub const READ_TOKEN_ENV: &str = "CAPTURE_REPLAY_READ_TOKEN";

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
    /// Largest insert batch (`count`) and sample `batch_size`. Default 4096.
    pub max_batch: u32,
    /// Largest gRPC message decoded or encoded, in bytes. Default 8 MiB:
    /// a full 4096-transition batch of obs 60 / act 14 is 2.2 MB.
    pub max_message_bytes: usize,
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
            max_batch: 4096,
            max_message_bytes: 8 << 20,
            seed: 0,
            rate_limiter: RateLimiterConfig::default(),
            checkpoint: CheckpointConfig::default(),
            auth: AuthConfig::default(),
            tls: None,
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

    /// Bytes of one stored transition.
    pub fn transition_bytes(&self) -> u64 {
        (2 * u64::from(self.obs_dim) + u64::from(self.act_dim) + 3) * 4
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        assert!(ReplayConfig::default().validate().is_ok());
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
