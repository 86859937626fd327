//! `capture health ADDR`: a `grpc.health.v1` check, for container healthchecks and readiness
//! probes (the runtime image carries no other gRPC client). Exits 0 when the service is
//! SERVING, and fails with the status or the connection error otherwise.

use super::roles::{runtime, url};
use anyhow::Context;
use capture_replay::tls::ClientTls;
use clap::Args;
use std::time::Duration;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

#[derive(Debug, Args)]
pub struct HealthArgs {
    /// Server to ask, host:port.
    pub address: String,
    /// Service to check: `capture.replay.v1.Replay` (replay server),
    /// `capture.learner.v1.Parameters` (learner); empty asks about the server as a whole.
    #[arg(long, default_value = "")]
    pub service: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 3.0)]
    pub timeout_s: f64,
    /// PEM certificate of the CA that signed the server's certificate: speak TLS, checking
    /// the certificate against the host name.
    #[arg(long)]
    pub ca: Option<std::path::PathBuf>,
}

pub fn run(args: HealthArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.timeout_s.is_finite() && args.timeout_s > 0.0,
        "--timeout-s must be a positive number of seconds"
    );
    let timeout = Duration::from_secs_f64(args.timeout_s);
    let endpoint = url(&args.address, args.ca.is_some());
    let tls = args.ca.clone().map(|ca| ClientTls { ca, domain: None });
    let status = runtime()?.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(endpoint.clone())
            .with_context(|| format!("`{}` is not host:port", args.address))?
            .connect_timeout(timeout)
            .timeout(timeout);
        let channel = capture_replay::tls::client_endpoint(channel, tls.as_ref())?
            .connect()
            .await
            .with_context(|| format!("cannot reach {endpoint}"))?;
        let response = HealthClient::new(channel)
            .check(HealthCheckRequest {
                service: args.service.clone(),
            })
            .await
            .with_context(|| format!("health check of `{}` at {endpoint}", args.service))?;
        anyhow::Ok(response.into_inner().status)
    })?;
    anyhow::ensure!(
        status == ServingStatus::Serving as i32,
        "{} at {endpoint} is {}",
        display(&args.service),
        ServingStatus::try_from(status)
            .map(|known| format!("{known:?}"))
            .unwrap_or_else(|_| format!("status {status}"))
    );
    println!("{} at {endpoint}: SERVING", display(&args.service));
    Ok(())
}

fn display(service: &str) -> &str {
    if service.is_empty() {
        "server"
    } else {
        service
    }
}
