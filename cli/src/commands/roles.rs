//! The roles as separate processes: `capture replay`, `capture learner`, `capture actor` and
//! `capture evaluate`. Each reads its role's TOML config (every key typed, unknown keys
//! refused); addresses (`host:port`) and tokens can be overridden by flags or environment
//! variables, so one config file serves a whole deployment.

use super::planner::PlannerArgs;
use anyhow::Context;
use capture_actor::{ActorConfig, ActorStatus};
use capture_agent::Dims;
use capture_learner::{LearnerConfig, LearnerStatus, ParameterStore};
use capture_planner::PlannerKind;
use capture_replay::config::ReplayConfig;
use capture_sim::task::{ACT_DIM, OBS_DIM, TaskConfig, evaluate};
use clap::Args;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::sync::watch;

fn read_config<T: DeserializeOwned + Default>(path: Option<&Path>) -> anyhow::Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read config file {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("invalid config file {}", path.display()))
}

/// `host:port` → `http://host:port` (an explicit scheme is kept).
fn url(address: &str) -> String {
    if address.contains("://") {
        address.to_string()
    } else {
        format!("http://{address}")
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// Serves Prometheus `/metrics` on `listen` (host:port) when given. Call inside the runtime.
pub fn install_metrics(listen: Option<&str>) -> anyhow::Result<()> {
    let Some(listen) = listen else { return Ok(()) };
    let address: std::net::SocketAddr = listen
        .parse()
        .with_context(|| format!("--metrics-listen `{listen}` is not host:port"))?;
    metrics_exporter_prometheus::PrometheusBuilder::new()
        .with_http_listener(address)
        .install()
        .with_context(|| format!("cannot serve metrics on {listen}"))?;
    println!("metrics on http://{address}/metrics");
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM.
async fn terminated() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(signal) => signal,
                Err(_) => return std::future::pending().await,
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// ReplayConfig TOML.
    #[arg(long, env = "CAPTURE_REPLAY_CONFIG")]
    pub config: Option<PathBuf>,
    /// Address to listen on, host:port (port 0 picks one and prints it).
    #[arg(long, env = "CAPTURE_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: String,
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
}

pub fn replay(args: ReplayArgs) -> anyhow::Result<()> {
    let mut config: ReplayConfig = read_config(args.config.as_deref())?;
    config = config.with_env_overrides();
    if config.obs_dim == ReplayConfig::default().obs_dim && args.config.is_none() {
        config.obs_dim = OBS_DIM as u32;
    }
    runtime()?.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        println!("replay listening on {}", listener.local_addr()?);
        install_metrics(args.metrics_listen.as_deref())?;
        capture_replay::server::serve(listener, config, terminated()).await?;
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
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
}

pub fn learner(args: LearnerArgs) -> anyhow::Result<()> {
    let mut config: LearnerConfig = read_config(args.config.as_deref())?;
    if let Some(replay) = &args.replay {
        config.replay = url(replay);
    }
    if args.replay_token.is_some() {
        config.replay_token = args.replay_token.clone();
    }
    runtime()?.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&args.listen)
            .await
            .with_context(|| format!("cannot listen on {}", args.listen))?;
        println!("learner parameters listening on {}", listener.local_addr()?);
        install_metrics(args.metrics_listen.as_deref())?;
        let store = Arc::new(ParameterStore::new());
        let (stop_tx, stop_rx) = watch::channel(false);
        let stopped = move || {
            let mut rx = stop_rx.clone();
            async move {
                let _ = rx.wait_for(|stop| *stop).await;
            }
        };
        let server = tokio::spawn(capture_learner::serve_parameters(
            listener,
            store.clone(),
            Default::default(),
            stopped(),
        ));
        let (status_tx, _status) = watch::channel(LearnerStatus::default());
        let result = capture_learner::run(config, store, status_tx, terminated()).await;
        let _ = stop_tx.send(true);
        server.await??;
        result?;
        Ok(())
    })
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
    /// Base seed (give every actor its own).
    #[arg(long, env = "CAPTURE_ACTOR_SEED")]
    pub seed: Option<u64>,
    /// Serve Prometheus metrics on this host:port (`/metrics`).
    #[arg(long, env = "CAPTURE_METRICS_LISTEN")]
    pub metrics_listen: Option<String>,
    #[command(flatten)]
    pub planner: PlannerArgs,
}

pub fn actor(args: ActorArgs) -> anyhow::Result<()> {
    let mut config: ActorConfig = read_config(args.config.as_deref())?;
    if let Some(replay) = &args.replay {
        config.replay = url(replay);
    }
    if let Some(parameters) = &args.parameters {
        config.parameters = url(parameters);
    }
    if args.replay_token.is_some() {
        config.replay_token = args.replay_token.clone();
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    (config.planner, config.planner_weights) = args
        .planner
        .resolve(config.planner, config.planner_weights.take());
    runtime()?.block_on(async move {
        install_metrics(args.metrics_listen.as_deref())?;
        let (status_tx, _status) = watch::channel(ActorStatus::default());
        capture_actor::run(config, status_tx, terminated()).await?;
        Ok(())
    })
}

#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// A weights file (learner or actor safetensors); or use --parameters.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Fetch weights from a learner, host:port.
    #[arg(long, env = "CAPTURE_PARAMETERS")]
    pub parameters: Option<String>,
    /// With --parameters: a version newer than this (default: the latest).
    #[arg(long)]
    pub newer_than: Option<u64>,
    /// `scripted` scores the classical baseline instead of a network.
    #[arg(long)]
    pub policy: Option<String>,
    /// Held-out episodes per target type.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Picks the held-out set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory for `evaluation.json`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub planner: PlannerArgs,
    #[arg(long)]
    pub json: bool,
}

pub fn evaluate(args: EvaluateArgs) -> anyhow::Result<()> {
    let oac = capture_agent::OacConfig::oac_reference();
    let dims = Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let task = TaskConfig::default();
    let (name, mut controller): (String, Box<dyn evaluate::Controller>) =
        match (&args.policy, &args.checkpoint, &args.parameters) {
            (Some(policy), _, _) if policy == "scripted" => {
                ("scripted".into(), Box::new(evaluate::Scripted::default()))
            }
            (Some(policy), _, _) => anyhow::bail!(
                "unknown policy `{policy}`; use `scripted`, --checkpoint or --parameters"
            ),
            (None, Some(path), _) => {
                let bytes = std::fs::read(path)
                    .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
                (
                    path.display().to_string(),
                    Box::new(capture_actor::policy::DeterministicPolicy::from_bytes(
                        bytes, &oac, dims,
                    )?),
                )
            }
            (None, None, Some(address)) => {
                let weights = runtime()?
                    .block_on(capture_actor::weights::fetch(
                        &url(address),
                        None,
                        args.newer_than,
                    ))?
                    .ok_or_else(|| {
                        anyhow::anyhow!("{address} has no weights newer than {:?}", args.newer_than)
                    })?;
                (
                    format!("{address}@v{}", weights.version),
                    Box::new(capture_actor::policy::DeterministicPolicy::from_bytes(
                        weights.blob.to_vec(),
                        &oac,
                        dims,
                    )?),
                )
            }
            (None, None, None) => {
                anyhow::bail!("give --checkpoint FILE, --parameters host:port or --policy scripted")
            }
        };
    let planner = args.planner.build(PlannerKind::default(), None)?;
    let report = evaluate::evaluate(
        controller.as_mut(),
        &name,
        &task,
        planner,
        &capture_sim::TargetKind::ALL,
        args.episodes,
        args.seed,
    )?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out)?;
        std::fs::write(
            out.join("evaluation.json"),
            serde_json::to_vec_pretty(&report)?,
        )?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{name}: {} held-out episodes per target, seed {}",
        args.episodes, args.seed
    );
    for row in &report.targets {
        println!(
            "{:<10} success {:>5.1}% (Wilson 95% {:.1}..{:.1}%)  return {:.1}",
            row.target.name(),
            100.0 * row.success_rate,
            100.0 * row.success_wilson95_low,
            100.0 * row.success_wilson95_high,
            row.mean_return
        );
    }
    Ok(())
}
