//! The roles as separate processes: `capture replay`, `capture learner`, `capture actor` and
//! `capture evaluate`. Each reads its role's TOML config (every key typed, unknown keys
//! refused); addresses (`host:port`) and tokens can be overridden by flags or environment
//! variables, so one config file serves a whole deployment.

use super::planner::PlannerArgs;
use anyhow::Context;
use capture_actor::ActorConfig;
use capture_cluster::{Cluster, ClusterSpec, LearnerRole, ReplayRole, Shutdown};
use capture_learner::LearnerConfig;
use capture_replay::config::{AuthConfig, ReplayConfig};
use capture_sim::task::OBS_DIM;
use clap::Args;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

pub(crate) fn read_config<T: DeserializeOwned + Default>(path: Option<&Path>) -> anyhow::Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read config file {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("invalid config file {}", path.display()))
}

/// `host:port` → `http://host:port`, or `https://host:port` when the client speaks TLS
/// (an explicit scheme is kept).
pub(crate) fn url(address: &str, tls: bool) -> String {
    if address.contains("://") {
        address.to_string()
    } else if tls {
        format!("https://{address}")
    } else {
        format!("http://{address}")
    }
}

/// A token given inline (flag or variable) or as a file, as compose and Kubernetes mount
/// secrets; a file's content counts without its trailing newline. Both at once is an error.
pub(crate) fn token(inline: Option<String>, file: Option<&Path>) -> anyhow::Result<Option<String>> {
    let Some(path) = file else {
        return Ok(inline);
    };
    anyhow::ensure!(
        inline.is_none(),
        "give a token or a token file ({}), not both",
        path.display()
    );
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read token file {}", path.display()))?;
    let token = text.trim_end_matches(['\n', '\r']);
    anyhow::ensure!(!token.is_empty(), "token file {} is empty", path.display());
    Ok(Some(token.to_string()))
}

/// Replaces `slot` with the token from [`token`], when one is given.
fn set_token(
    slot: &mut Option<String>,
    inline: Option<String>,
    file: Option<&Path>,
) -> anyhow::Result<()> {
    if let Some(token) = token(inline, file)? {
        *slot = Some(token);
    }
    Ok(())
}

/// Replaces a server's write and read tokens with those of the environment variables
/// `variables` or of the token files `files`, where given (a variable and a file for the same
/// token at once is refused).
fn set_server_tokens(
    auth: &mut AuthConfig,
    [write_variable, read_variable]: [&str; 2],
    [write_file, read_file]: [Option<&Path>; 2],
) -> anyhow::Result<()> {
    let from_env = |name: &str| std::env::var(name).ok();
    set_token(&mut auth.write_token, from_env(write_variable), write_file)?;
    set_token(&mut auth.read_token, from_env(read_variable), read_file)
}

/// `--parameters-token` / `--parameters-token-file`: how actors, evaluators and `capture
/// status` authenticate to the learner's parameters service.
#[derive(Debug, Args)]
pub struct ParametersTokenArgs {
    /// Token for the learner's parameters service (its read token suffices); replaces the
    /// config's `parameters_token`.
    #[arg(long, env = "CAPTURE_PARAMETERS_READ_TOKEN")]
    pub parameters_token: Option<String>,
    /// File holding that token (a mounted secret).
    #[arg(long, env = "CAPTURE_PARAMETERS_READ_TOKEN_FILE")]
    pub parameters_token_file: Option<PathBuf>,
}

impl ParametersTokenArgs {
    /// Replaces `slot` with the token given, when one is.
    pub(crate) fn apply(&self, slot: &mut Option<String>) -> anyhow::Result<()> {
        set_token(
            slot,
            self.parameters_token.clone(),
            self.parameters_token_file.as_deref(),
        )
    }
}

pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// Serves Prometheus `/metrics` on `listen` (host:port) when given, with every metric of
/// `roles` (their `describe` functions) present at zero from the start. Call inside the
/// runtime.
pub fn install_metrics(listen: Option<&str>, roles: &[fn()]) -> anyhow::Result<()> {
    let Some(listen) = listen else { return Ok(()) };
    let address: std::net::SocketAddr = listen
        .parse()
        .with_context(|| format!("--metrics-listen `{listen}` is not host:port"))?;
    metrics_exporter_prometheus::PrometheusBuilder::new()
        .with_http_listener(address)
        .install()
        .with_context(|| format!("cannot serve metrics on {listen}"))?;
    for describe in roles {
        describe();
    }
    println!("metrics on http://{address}/metrics");
    Ok(())
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// ReplayConfig TOML.
    #[arg(long, env = "CAPTURE_REPLAY_CONFIG")]
    pub config: Option<PathBuf>,
    /// Address to listen on, host:port (port 0 picks one and prints it).
    #[arg(long, env = "CAPTURE_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: String,
    /// File holding the write token (a mounted secret); instead of CAPTURE_REPLAY_WRITE_TOKEN.
    #[arg(long, env = "CAPTURE_REPLAY_WRITE_TOKEN_FILE")]
    pub write_token_file: Option<PathBuf>,
    /// File holding the read token; instead of CAPTURE_REPLAY_READ_TOKEN.
    #[arg(long, env = "CAPTURE_REPLAY_READ_TOKEN_FILE")]
    pub read_token_file: Option<PathBuf>,
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
}

pub fn replay(args: ReplayArgs) -> anyhow::Result<()> {
    let mut config: ReplayConfig = read_config(args.config.as_deref())?;
    set_server_tokens(
        &mut config.auth,
        [
            capture_replay::config::WRITE_TOKEN_ENV,
            capture_replay::config::READ_TOKEN_ENV,
        ],
        [
            args.write_token_file.as_deref(),
            args.read_token_file.as_deref(),
        ],
    )?;
    if config.obs_dim == ReplayConfig::default().obs_dim && args.config.is_none() {
        config.obs_dim = OBS_DIM as u32;
    }
    // Settings that cannot work, and TLS files that are missing or that rustls refuses, fail
    // here, before anything says "listening".
    config.validate()?;
    capture_replay::tls::server_builder(tonic::transport::Server::builder(), config.tls.as_ref())?;
    runtime()?.block_on(async move {
        let (_trigger, shutdown) = Shutdown::on_terminate();
        let spec = ClusterSpec {
            replay: Some(ReplayRole {
                config,
                listen: args.listen.clone(),
            }),
            ..ClusterSpec::default()
        };
        let cluster = Cluster::start(spec, &shutdown).await?;
        println!(
            "replay listening on {}",
            listening_on(cluster.replay_address())
        );
        install_metrics(
            args.metrics_listen.as_deref(),
            &[capture_replay::metrics::describe],
        )?;
        cluster.join().await?;
        Ok(())
    })
}

#[derive(Debug, Args)]
pub struct LearnerArgs {
    /// LearnerConfig TOML.
    #[arg(long, env = "CAPTURE_LEARNER_CONFIG")]
    pub config: Option<PathBuf>,
    /// Replay server, host:port.
    #[arg(long, env = "CAPTURE_REPLAY")]
    pub replay: Option<String>,
    /// Address for the parameters service, host:port.
    #[arg(long, env = "CAPTURE_LISTEN", default_value = "127.0.0.1:50052")]
    pub listen: String,
    /// Token for sampling the replay.
    #[arg(long, env = "CAPTURE_REPLAY_READ_TOKEN")]
    pub replay_token: Option<String>,
    /// File holding that token (a mounted secret).
    #[arg(long, env = "CAPTURE_REPLAY_READ_TOKEN_FILE")]
    pub replay_token_file: Option<PathBuf>,
    /// File holding the parameters service's write token (a mounted secret); instead of
    /// CAPTURE_PARAMETERS_WRITE_TOKEN.
    #[arg(long, env = "CAPTURE_PARAMETERS_WRITE_TOKEN_FILE")]
    pub parameters_write_token_file: Option<PathBuf>,
    /// File holding the parameters service's read token; instead of
    /// CAPTURE_PARAMETERS_READ_TOKEN.
    #[arg(long, env = "CAPTURE_PARAMETERS_READ_TOKEN_FILE")]
    pub parameters_read_token_file: Option<PathBuf>,
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
}

pub fn learner(args: LearnerArgs) -> anyhow::Result<()> {
    let mut config: LearnerConfig = read_config(args.config.as_deref())?;
    if let Some(replay) = &args.replay {
        config.replay = url(replay, config.replay_tls.is_some());
    }
    set_token(
        &mut config.replay_token,
        args.replay_token.clone(),
        args.replay_token_file.as_deref(),
    )?;
    set_server_tokens(
        &mut config.parameters_auth,
        [
            capture_learner::config::PARAMETERS_WRITE_TOKEN_ENV,
            capture_learner::config::PARAMETERS_READ_TOKEN_ENV,
        ],
        [
            args.parameters_write_token_file.as_deref(),
            args.parameters_read_token_file.as_deref(),
        ],
    )?;
    runtime()?.block_on(async move {
        let (_trigger, shutdown) = Shutdown::on_terminate();
        // Bad `[parameters_auth]` tokens and TLS files fail here, before "listening".
        let spec = ClusterSpec {
            learner: Some(LearnerRole {
                config,
                listen: args.listen.clone(),
                learn: true,
            }),
            ..ClusterSpec::default()
        };
        let cluster = Cluster::start(spec, &shutdown).await?;
        println!(
            "learner parameters listening on {}",
            listening_on(cluster.parameters_address())
        );
        install_metrics(
            args.metrics_listen.as_deref(),
            &[capture_learner::metrics::describe],
        )?;
        cluster.join().await?;
        Ok(())
    })
}

/// host:port of a server's `http(s)://host:port` address, as the roles print it.
fn listening_on(address: Option<&str>) -> &str {
    let address = address.unwrap_or_default();
    address
        .split_once("://")
        .map_or(address, |(_, host_port)| host_port)
}

#[derive(Debug, Args)]
pub struct ActorArgs {
    /// ActorConfig TOML.
    #[arg(long, env = "CAPTURE_ACTOR_CONFIG")]
    pub config: Option<PathBuf>,
    /// Replay server, host:port.
    #[arg(long, env = "CAPTURE_REPLAY")]
    pub replay: Option<String>,
    /// Learner parameters service, host:port.
    #[arg(long, env = "CAPTURE_PARAMETERS")]
    pub parameters: Option<String>,
    /// Write token for inserts.
    #[arg(long, env = "CAPTURE_REPLAY_WRITE_TOKEN")]
    pub replay_token: Option<String>,
    /// File holding that token (a mounted secret).
    #[arg(long, env = "CAPTURE_REPLAY_WRITE_TOKEN_FILE")]
    pub replay_token_file: Option<PathBuf>,
    #[command(flatten)]
    pub parameters_token: ParametersTokenArgs,
    /// Base seed (give every actor its own): a number, or `hostname` for one derived from the
    /// host name, which differs between the replicas of a compose service or a Deployment.
    #[arg(long, env = "CAPTURE_ACTOR_SEED")]
    pub seed: Option<ActorSeed>,
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
    #[command(flatten)]
    pub planner: PlannerArgs,
}

/// `--seed`: a number, or `hostname`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ActorSeed {
    Fixed(u64),
    /// The first 8 bytes of SHA-256 of the host name.
    Hostname,
}

impl std::str::FromStr for ActorSeed {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text == "hostname" {
            return Ok(Self::Hostname);
        }
        text.parse()
            .map(Self::Fixed)
            .map_err(|_| format!("`{text}` is neither a number nor `hostname`"))
    }
}

impl ActorSeed {
    fn resolve(&self) -> anyhow::Result<u64> {
        match self {
            Self::Fixed(seed) => Ok(*seed),
            Self::Hostname => {
                let name = std::env::var("HOSTNAME")
                    .ok()
                    .filter(|name| !name.is_empty())
                    .map(Ok)
                    .unwrap_or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname"))
                    .context("--seed hostname: no HOSTNAME and no /proc/sys/kernel/hostname")?;
                use sha2::Digest;
                let digest = sha2::Sha256::digest(name.trim().as_bytes());
                let mut first = [0u8; 8];
                first.copy_from_slice(&digest[..8]);
                Ok(u64::from_le_bytes(first))
            }
        }
    }
}

pub fn actor(args: ActorArgs) -> anyhow::Result<()> {
    let mut config: ActorConfig = read_config(args.config.as_deref())?;
    if let Some(replay) = &args.replay {
        config.replay = url(replay, config.replay_tls.is_some());
    }
    if let Some(parameters) = &args.parameters {
        config.parameters = url(parameters, config.parameters_tls.is_some());
    }
    set_token(
        &mut config.replay_token,
        args.replay_token.clone(),
        args.replay_token_file.as_deref(),
    )?;
    args.parameters_token.apply(&mut config.parameters_token)?;
    if let Some(seed) = &args.seed {
        config.seed = seed.resolve()?;
        println!("actor seed {}", config.seed);
    }
    (config.planner, config.planner_weights) = args
        .planner
        .resolve(config.planner, config.planner_weights.take());
    runtime()?.block_on(async move {
        install_metrics(
            args.metrics_listen.as_deref(),
            &[capture_actor::metrics::describe],
        )?;
        let (_trigger, shutdown) = Shutdown::on_terminate();
        let spec = ClusterSpec {
            actors: vec![config],
            ..ClusterSpec::default()
        };
        Cluster::start(spec, &shutdown).await?.join().await?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_deployment_config_reads_as_its_role_config() -> anyhow::Result<()> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut read = 0;
        for dir in ["deploy/config", "deploy/ci/config"] {
            for entry in std::fs::read_dir(root.join(dir))? {
                let path = entry?.path();
                let name = path
                    .file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or_default();
                let path = Some(path.as_path());
                if name.starts_with("learner") {
                    let config: LearnerConfig = read_config(path)?;
                    if name == "learner.cuda.toml" {
                        assert_eq!(config.backend, capture_learner::Backend::Candle);
                    }
                } else if name.starts_with("actor") {
                    read_config::<ActorConfig>(path)?;
                } else if name.starts_with("replay") {
                    read_config::<ReplayConfig>(path)?;
                } else {
                    anyhow::bail!("{dir}/{name}: no role reads it");
                }
                read += 1;
            }
        }
        assert_eq!(read, 7, "the deployment configs");
        Ok(())
    }

    fn file_with(name: &str, content: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!("capture-{name}-{}", std::process::id()));
        std::fs::write(&path, content).expect("write");
        path
    }

    #[test]
    fn a_token_file_counts_without_its_trailing_newline() -> anyhow::Result<()> {
        let path = file_with("token", "s3cret\n");
        assert_eq!(token(None, Some(&path))?.as_deref(), Some("s3cret"));
        assert_eq!(
            token(Some("inline".into()), None)?.as_deref(),
            Some("inline")
        );
        assert_eq!(token(None, None)?, None);
        std::fs::remove_file(path)?;
        Ok(())
    }

    #[test]
    fn a_token_and_a_token_file_an_empty_or_a_missing_file_are_refused() {
        let path = file_with("token-both", "s3cret\n");
        let both = token(Some("inline".into()), Some(&path)).expect_err("both");
        assert!(both.to_string().contains("not both"), "{both}");
        let empty = file_with("token-empty", "\n");
        let error = token(None, Some(&empty)).expect_err("empty");
        assert!(error.to_string().contains("is empty"), "{error}");
        let missing = std::env::temp_dir().join("capture-no-such-token-file");
        let error = token(None, Some(&missing)).expect_err("missing");
        assert!(error.to_string().contains("cannot read"), "{error}");
        let _ = std::fs::remove_file(path);
        let _ = std::fs::remove_file(empty);
    }

    #[test]
    fn tls_and_token_keys_of_the_learner_and_actor_configs() -> anyhow::Result<()> {
        let learner = file_with(
            "learner.toml",
            "[replay_tls]\nca = \"ca.pem\"\n[parameters_tls]\ncert = \"l.pem\"\nkey = \"l.key\"\n\
             [parameters_auth]\nwrite_token = \"w\"\nread_token = \"r\"\n",
        );
        let config: LearnerConfig = read_config(Some(&learner))?;
        assert_eq!(config.replay_tls.map(|tls| tls.ca), Some("ca.pem".into()));
        assert_eq!(
            config.parameters_tls.map(|tls| tls.key),
            Some("l.key".into())
        );
        assert_eq!(config.parameters_auth.read_token.as_deref(), Some("r"));
        let actor = file_with(
            "actor.toml",
            "parameters_token = \"r\"\n[replay_tls]\nca = \"ca.pem\"\ndomain = \"replay\"\n\
             [parameters_tls]\nca = \"ca.pem\"\n",
        );
        let config: ActorConfig = read_config(Some(&actor))?;
        assert_eq!(
            config.replay_tls.and_then(|tls| tls.domain).as_deref(),
            Some("replay")
        );
        assert!(config.parameters_tls.is_some());
        // Unknown keys inside the new tables are refused too.
        let typo = file_with(
            "actor-typo.toml",
            "[parameters_tls]\nca = \"c\"\ncert = \"x\"\n",
        );
        assert!(read_config::<ActorConfig>(Some(&typo)).is_err());
        for path in [learner, actor, typo] {
            std::fs::remove_file(path)?;
        }
        Ok(())
    }

    #[test]
    fn addresses_get_https_when_the_client_speaks_tls() {
        assert_eq!(url("replay:50051", false), "http://replay:50051");
        assert_eq!(url("replay:50051", true), "https://replay:50051");
        assert_eq!(url("http://replay:50051", true), "http://replay:50051");
    }

    #[test]
    fn actor_seeds_are_numbers_or_the_host_name() -> anyhow::Result<()> {
        assert_eq!("7".parse::<ActorSeed>(), Ok(ActorSeed::Fixed(7)));
        assert_eq!("hostname".parse::<ActorSeed>(), Ok(ActorSeed::Hostname));
        assert!("-1".parse::<ActorSeed>().is_err());
        assert!("host".parse::<ActorSeed>().is_err());
        assert_eq!(ActorSeed::Fixed(7).resolve()?, 7);
        // The same host name gives the same seed.
        assert_eq!(
            ActorSeed::Hostname.resolve()?,
            ActorSeed::Hostname.resolve()?
        );
        Ok(())
    }
}
