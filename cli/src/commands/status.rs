//! `capture status --replay ADDR --parameters ADDR`: one JSON object with the replay server's
//! counters (`Info`) and the learner's latest weights version (`GetWeights`), for operators and
//! scripts (read by `capture_cluster::status`). With `--window-s S` it reads twice, S seconds
//! apart, and adds the rates between.

use super::roles::{ParametersTokenArgs, runtime, token, url};
use capture_actor::weights::WeightsSource;
use capture_cluster::status::{StatusClients, status};
use capture_replay::client::ClientConfig;
use capture_replay::tls::ClientTls;
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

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

pub fn run(args: StatusArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.replay.is_some() || args.parameters.is_some(),
        "give --replay host:port, --parameters host:port, or both"
    );
    let window = match args.window_s {
        Some(window) => Some(
            Duration::try_from_secs_f64(window)
                .ok()
                .filter(|w| !w.is_zero())
                .ok_or_else(|| {
                    anyhow::anyhow!("--window-s must be a positive number of seconds")
                })?,
        ),
        None => None,
    };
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
    let clients = StatusClients {
        replay: args.replay.as_deref().map(|address| {
            let mut config = ClientConfig::new(url(address, tls.is_some()));
            config.backoff.attempts = 1;
            config.token = token.clone();
            config.tls = tls.clone();
            config
        }),
        weights,
    };
    let report = runtime()?.block_on(status(&clients, window))?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
