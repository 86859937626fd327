//! `capture status --replay ADDR --parameters ADDR`: one JSON object with the replay server's
//! counters (`Info`) and the learner's latest weights version (`GetWeights`), for operators and
//! scripts. With `--window-s S` it reads twice, S seconds apart, and adds the rates between.

use super::roles::{ParametersTokenArgs, runtime, token, url};
use anyhow::Context;
use capture_actor::weights::WeightsSource;
use capture_replay::client::{ClientConfig, ReplayClient};
use capture_replay::tls::ClientTls;
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// Replay server, host:port.
    #[arg(long, env = "CAPTURE_REPLAY")]
    pub replay: Option<String>,
    /// Learner parameters service, host:port.
    #[arg(long, env = "CAPTURE_PARAMETERS")]
    pub parameters: Option<String>,
    /// Read token of the replay server.
    #[arg(long, env = "CAPTURE_REPLAY_READ_TOKEN")]
    pub token: Option<String>,
    /// File holding that token (a mounted secret).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    #[command(flatten)]
    pub parameters_token: ParametersTokenArgs,
    /// PEM certificate of the CA that signed the servers' certificates: speak TLS to both,
    /// checking each certificate against the host name it is reached by.
    #[arg(long)]
    pub ca: Option<PathBuf>,
    /// Read twice, this many seconds apart, and report the rates between the two readings.
    #[arg(long)]
    pub window_s: Option<f64>,
}

/// The replay server's counters.
#[derive(Debug, Clone, Serialize)]
struct ReplayStatus {
    size: u64,
    capacity: u64,
    total_inserted: u64,
    total_sampled: u64,
    insert_batches: u64,
    rejected_batches: u64,
    checkpoints_written: u64,
    last_checkpoint_path: String,
    insert_waits: u64,
    sample_waits: u64,
}

/// The learner's latest published weights.
#[derive(Debug, Clone, Serialize)]
struct LearnerStatus {
    weights_version: u64,
    training_step: u64,
    weights_bytes: usize,
}

#[derive(Debug, Clone, Serialize)]
struct Reading {
    #[serde(skip_serializing_if = "Option::is_none")]
    replay: Option<ReplayStatus>,
    #[serde(skip_serializing_if = "Option::is_none")]
    learner: Option<LearnerStatus>,
}

/// Rates between two readings, per second.
#[derive(Debug, Serialize)]
struct Rates {
    window_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    inserted_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sampled_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    updates_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    versions_per_s: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Report {
    #[serde(flatten)]
    now: Reading,
    #[serde(skip_serializing_if = "Option::is_none")]
    rates: Option<Rates>,
}

pub fn run(args: StatusArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.replay.is_some() || args.parameters.is_some(),
        "give --replay host:port, --parameters host:port, or both"
    );
    if let Some(window) = args.window_s {
        anyhow::ensure!(
            window.is_finite() && window > 0.0,
            "--window-s must be a positive number of seconds"
        );
    }
    let token = token(args.token.clone(), args.token_file.as_deref())?;
    let tls = args.ca.clone().map(|ca| ClientTls { ca, domain: None });
    let weights = match &args.parameters {
        Some(address) => {
            let mut parameters_token = None;
            args.parameters_token.apply(&mut parameters_token)?;
            Some(WeightsSource::new(
                &url(address, tls.is_some()),
                parameters_token.as_deref(),
                tls.as_ref(),
            )?)
        }
        None => None,
    };
    let clients = Clients {
        replay: args.replay.as_deref().map(|address| {
            let mut config = ClientConfig::new(url(address, tls.is_some()));
            config.backoff.attempts = 1;
            config.token = token.clone();
            config.tls = tls.clone();
            config
        }),
        weights,
    };
    let report = runtime()?.block_on(async {
        let first = read(&clients).await?;
        let Some(window) = args.window_s else {
            return anyhow::Ok(Report {
                now: first.1,
                rates: None,
            });
        };
        tokio::time::sleep(Duration::from_secs_f64(window)).await;
        let second = read(&clients).await?;
        let seconds = second.0.duration_since(first.0).as_secs_f64();
        let rate = |before: u64, after: u64| after.saturating_sub(before) as f64 / seconds;
        let replays = first.1.replay.as_ref().zip(second.1.replay.as_ref());
        let learners = first.1.learner.as_ref().zip(second.1.learner.as_ref());
        let rates = Rates {
            window_s: seconds,
            inserted_per_s: replays.map(|(a, b)| rate(a.total_inserted, b.total_inserted)),
            sampled_per_s: replays.map(|(a, b)| rate(a.total_sampled, b.total_sampled)),
            updates_per_s: learners.map(|(a, b)| rate(a.training_step, b.training_step)),
            versions_per_s: learners.map(|(a, b)| rate(a.weights_version, b.weights_version)),
        };
        Ok(Report {
            now: second.1,
            rates: Some(rates),
        })
    })?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// The clients of the services asked about.
#[derive(Debug)]
struct Clients {
    replay: Option<ClientConfig>,
    weights: Option<WeightsSource>,
}

/// One reading of every service asked about, with the time it was taken.
async fn read(clients: &Clients) -> anyhow::Result<(Instant, Reading)> {
    let replay = match &clients.replay {
        Some(config) => Some(replay_status(config.clone()).await?),
        None => None,
    };
    let learner = match &clients.weights {
        Some(source) => Some(learner_status(source).await?),
        None => None,
    };
    Ok((Instant::now(), Reading { replay, learner }))
}

async fn replay_status(config: ClientConfig) -> anyhow::Result<ReplayStatus> {
    let address = config.endpoint.clone();
    let mut client = ReplayClient::connect(config)
        .await
        .with_context(|| format!("cannot reach the replay server at {address}"))?;
    let info = client
        .info()
        .await
        .with_context(|| format!("Info from the replay server at {address}"))?;
    let limiter = info.rate_limiter.unwrap_or_default();
    Ok(ReplayStatus {
        size: info.size,
        capacity: info.capacity,
        total_inserted: info.total_inserted,
        total_sampled: info.total_sampled,
        insert_batches: info.insert_batches,
        rejected_batches: info.rejected_batches,
        checkpoints_written: info.checkpoints_written,
        last_checkpoint_path: info.last_checkpoint_path,
        insert_waits: limiter.insert_waits,
        sample_waits: limiter.sample_waits,
    })
}

async fn learner_status(source: &WeightsSource) -> anyhow::Result<LearnerStatus> {
    let address = source.address();
    let weights = capture_actor::weights::fetch(source, None)
        .await
        .with_context(|| format!("weights from the learner at {address}"))?
        .with_context(|| format!("the learner at {address} has published no weights yet"))?;
    Ok(LearnerStatus {
        weights_version: weights.version,
        training_step: weights.training_step,
        weights_bytes: weights.blob.len(),
    })
}
