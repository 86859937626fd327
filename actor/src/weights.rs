//! Weights over `capture.learner.v1.Parameters`: fetch one version, or watch for new ones.

use crate::ActorError;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_proto::learner::v1::{GetWeightsRequest, WatchWeightsRequest, WeightsChunk};
use capture_replay::auth::BearerToken;
use capture_replay::parameters::{ChunkAssembler, WeightsVersion};
use std::time::Duration;
use tokio::sync::watch;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};
use tracing::{debug, warn};

/// Largest weights message accepted, bytes (chunks are at most 1 MiB).
const MAX_MESSAGE_BYTES: usize = 4 << 20;

type Client = ParametersClient<InterceptedService<Channel, BearerToken>>;

async fn connect(endpoint: &str, token: Option<&str>) -> Result<Client, ActorError> {
    let token = BearerToken::new(token)?;
    let channel = Endpoint::from_shared(endpoint.to_string())
        .map_err(|e| ActorError::Parameters(format!("{endpoint}: {e}")))?
        .connect_timeout(Duration::from_secs(5));
    let channel = capture_replay::transport::client_keepalive(channel)
        .connect()
        .await
        .map_err(|e| ActorError::Parameters(format!("{endpoint}: {e}")))?;
    Ok(ParametersClient::with_interceptor(channel, token)
        .max_decoding_message_size(MAX_MESSAGE_BYTES))
}

/// Fetches the latest version, or the first newer than `newer_than`; `None` if the server
/// has none yet.
pub async fn fetch(
    endpoint: &str,
    token: Option<&str>,
    newer_than: Option<u64>,
) -> Result<Option<WeightsVersion>, ActorError> {
    let mut client = connect(endpoint, token).await?;
    let mut stream = client
        .get_weights(capture_replay::transport::with_deadline(
            GetWeightsRequest {
                newer_than_version: newer_than,
            },
            capture_replay::transport::CALL_DEADLINE,
        ))
        .await
        .map_err(|e| ActorError::Parameters(e.to_string()))?
        .into_inner();
    next_version(&mut stream).await
}

/// Reads chunks until one whole, verified version is assembled; `None` when the stream ends.
async fn next_version(
    stream: &mut tonic::Streaming<WeightsChunk>,
) -> Result<Option<WeightsVersion>, ActorError> {
    let mut assembler = ChunkAssembler::default();
    while let Some(chunk) = stream
        .message()
        .await
        .map_err(|e| ActorError::Parameters(e.to_string()))?
    {
        if let Some(version) = assembler.push(chunk)? {
            return Ok(Some(version));
        }
    }
    Ok(None)
}

/// Watches for new versions until the receiver side is dropped, reconnecting with
/// exponential backoff (100 ms doubling to 5 s) when the stream breaks.
pub async fn watch_versions(
    endpoint: String,
    token: Option<String>,
    sender: watch::Sender<Option<WeightsVersion>>,
) {
    let mut delay = Duration::from_millis(100);
    loop {
        if sender.is_closed() {
            return;
        }
        let newer_than = sender.borrow().as_ref().map(|w| w.version);
        match watch_once(&endpoint, token.as_deref(), newer_than, &sender).await {
            Ok(()) => {
                // The server ended the stream (for example on shutdown): pause before asking again.
                delay = Duration::from_millis(100);
                tokio::time::sleep(delay).await;
            }
            Err(error) => {
                warn!(%error, delay_ms = delay.as_millis() as u64, "weights stream lost; reconnecting");
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(Duration::from_secs(5));
            }
        }
    }
}

async fn watch_once(
    endpoint: &str,
    token: Option<&str>,
    newer_than: Option<u64>,
    sender: &watch::Sender<Option<WeightsVersion>>,
) -> Result<(), ActorError> {
    let mut client = connect(endpoint, token).await?;
    let mut stream = client
        .watch_weights(WatchWeightsRequest {
            newer_than_version: newer_than,
        })
        .await
        .map_err(|e| ActorError::Parameters(e.to_string()))?
        .into_inner();
    while let Some(version) = next_version(&mut stream).await? {
        debug!(version = version.version, "received weights");
        if sender.send(Some(version)).is_err() {
            return Ok(());
        }
    }
    Ok(())
}
