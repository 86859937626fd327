//! The learner's configuration.

use capture_agent::OacConfig;
use capture_replay::config::{AuthConfig, ConnectionLimits};
use capture_replay::tls::{ClientTls, ServerTls};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Environment variable that overrides [`AuthConfig::write_token`] of `parameters_auth`.
pub const PARAMETERS_WRITE_TOKEN_ENV: &str = "CAPTURE_PARAMETERS_WRITE_TOKEN";
/// Environment variable that overrides [`AuthConfig::read_token`] of `parameters_auth`.
pub const PARAMETERS_READ_TOKEN_ENV: &str = "CAPTURE_PARAMETERS_READ_TOKEN";

/// What runs the updates (`capture_agent::Backend`).
pub use capture_agent::Backend;

/// Everything the learner needs; every field has a typed default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Replay server address, `http://host:port`.
    pub replay: String,
    /// Token for sampling (the read-only token suffices).
    pub replay_token: Option<String>,
    /// CA to trust when the replay server serves TLS (`[replay_tls]`: `ca`, optional
    /// `domain`); `replay` is then `https://host:port`. Default none: plaintext.
    pub replay_tls: Option<ClientTls>,
    /// Certificate and key of the parameters server (`[parameters_tls]`: `cert`, `key`);
    /// default none: plaintext.
    pub parameters_tls: Option<ServerTls>,
    /// Bearer tokens of the parameters server (`[parameters_auth]`: `write_token`,
    /// `read_token`). `GetWeights` and `WatchWeights` take either token; `PublishWeights` is
    /// refused whatever the token (the learner publishes in process). A read token needs a
    /// write token, as in the replay server's `[auth]`. Default none: no authentication.
    pub parameters_auth: AuthConfig,
    /// Bounds on the parameters server's connections and streams (`[parameters_limits]`,
    /// as the replay's `[limits]`; `max_pending_insert_bytes` does not apply to it).
    pub parameters_limits: ConnectionLimits,
    /// What runs the updates: `fused` (the default) or `candle` (on a GPU where the build
    /// has the `cuda` feature).
    pub backend: Backend,
    /// OAC hyperparameters.
    pub oac: OacConfig,
    /// Observation and action lengths.
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Publish weights every this many updates.
    pub publish_every: u64,
    /// Batches sampled ahead of the update.
    pub prefetch: usize,
    /// Directory for checkpoints; none disables them.
    pub checkpoint_dir: Option<PathBuf>,
    /// Checkpoint every this many updates.
    pub checkpoint_every: u64,
    /// Stop after this many updates (none: run until shut down).
    pub max_updates: Option<u64>,
    /// Longest wait for one sample before retrying, ms.
    pub sample_timeout_ms: u64,
    /// Whether sampled batches carry expert labels in the replay's extras
    /// (`capture_agent::expert_extras_dim` values per row: â, then w), which feed the policy
    /// loss's behaviour-cloning term (`oac.bc_weight`). Default false: no extras.
    pub expert_labels: bool,
    /// A learner blob (31 tensors, e.g. the `learner.safetensors` of `capture imitate`) whose
    /// weights the learner starts from instead of drawing them, when `checkpoint_dir` holds no
    /// checkpoint to resume. Default none: fresh weights from `oac.seed`.
    pub initial_weights: Option<PathBuf>,
    /// With `initial_weights`: the log σ_T outputs of the loaded policy start at this value,
    /// with zero weights, while its μ_T outputs stay (`capture_agent::weights::warm_start_blob`).
    /// None keeps them as loaded.
    pub warm_start_log_std: Option<f64>,
    /// With `initial_weights`: the temperature α starts at this value instead of the loaded
    /// one. None keeps the loaded α.
    pub warm_start_alpha: Option<f64>,
    /// Entries added to every checkpoint's safetensors header (`__metadata__`): `capture
    /// train` puts its run manifest there under `capture_agent::checkpoint_state::RUN_CONFIG_KEY`,
    /// so that `learner.safetensors` says by itself what its policy acts in. Default empty.
    pub checkpoint_metadata: std::collections::BTreeMap<String, String>,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            replay: "http://127.0.0.1:50051".into(),
            replay_token: None,
            replay_tls: None,
            parameters_tls: None,
            parameters_auth: AuthConfig::default(),
            parameters_limits: ConnectionLimits::default(),
            backend: Backend::default(),
            oac: OacConfig::oac_reference(),
            obs_dim: capture_agent::CAPTURE_DIMS.obs_dim,
            act_dim: capture_agent::CAPTURE_DIMS.act_dim,
            publish_every: 100,
            prefetch: 2,
            checkpoint_dir: None,
            checkpoint_every: 5_000,
            max_updates: None,
            sample_timeout_ms: 2_000,
            expert_labels: false,
            initial_weights: None,
            warm_start_log_std: None,
            warm_start_alpha: None,
            checkpoint_metadata: std::collections::BTreeMap::new(),
        }
    }
}
