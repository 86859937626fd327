//! Weights over `capture.learner.v1.Parameters`: fetch one version, or watch for new ones.

use crate::ActorError;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_proto::learner::v1::{GetWeightsRequest, WatchWeightsRequest, WeightsChunk};
use capture_replay::auth::BearerToken;
use capture_replay::parameters::{ChunkAssembler, WeightsVersion};
use capture_replay::tls::ClientTls;
use std::time::Duration;
use tokio::sync::watch;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};
use tracing::{debug, warn};

/// Largest weights message accepted, bytes (chunks are at most 1 MiB).
const MAX_MESSAGE_BYTES: usize = 4 << 20;

type Client = ParametersClient<InterceptedService<Channel, BearerToken>>;

/// Where weights come from: the parameters service's address, the token sent and the TLS
/// trust. Building one reads the CA file, so a bad address or CA fails here, once, and not
/// on every reconnection; cheap to clone.
#[derive(Debug, Clone)]
pub struct WeightsSource {
    address: String,
    endpoint: Endpoint,
    token: BearerToken,
}

impl WeightsSource {
    /// `address` is `http://host:port`, or `https://host:port` with `tls`. A missing,
    /// unreadable or refused CA file is [`ActorError::Tls`] naming it.
    pub fn new(
        address: &str,
        token: Option<&str>,
        tls: Option<&ClientTls>,
    ) -> Result<Self, ActorError> {
        let endpoint = Endpoint::from_shared(address.to_string())
            .map_err(|e| ActorError::Parameters(format!("{address}: {e}")))?
            .connect_timeout(Duration::from_secs(5));
        let endpoint = capture_replay::tls::client_endpoint(
            capture_replay::transport::client_keepalive(endpoint),
            tls,
        )?;
        Ok(Self {
            address: address.to_string(),
            endpoint,
            token: BearerToken::new(token)?,
        })
    }

    /// The address weights are fetched from.
    pub fn address(&self) -> &str {
        &self.address
    }

    async fn connect(&self) -> Result<Client, ActorError> {
        let channel = self
            .endpoint
            .connect()
            .await
            .map_err(|e| ActorError::Parameters(format!("{}: {e}", self.address)))?;
        Ok(
            ParametersClient::with_interceptor(channel, self.token.clone())
                .max_decoding_message_size(MAX_MESSAGE_BYTES),
        )
    }
}

/// Fetches the latest version, or the first newer than `newer_than`; `None` if the server
/// has none yet. A refused call (an unknown token: UNAUTHENTICATED) is
/// [`ActorError::ParametersStatus`] with the server's code.
pub async fn fetch(
    source: &WeightsSource,
    newer_than: Option<u64>,
) -> Result<Option<WeightsVersion>, ActorError> {
    let mut client = source.connect().await?;
    let mut stream = client
        .get_weights(capture_replay::transport::with_deadline(
            GetWeightsRequest {
                newer_than_version: newer_than,
            },
            capture_replay::transport::CALL_DEADLINE,
        ))
        .await?
        .into_inner();
    next_version(&mut stream).await
}

/// Reads chunks until one whole, verified version is assembled; `None` when the stream ends.
async fn next_version(
    stream: &mut tonic::Streaming<WeightsChunk>,
) -> Result<Option<WeightsVersion>, ActorError> {
    let mut assembler = ChunkAssembler::default();
    while let Some(chunk) = stream.message().await? {
        if let Some(version) = assembler.push(chunk)? {
            return Ok(Some(version));
        }
    }
    Ok(None)
}

/// Watches for new versions until the receiver side is dropped, reconnecting with
/// exponential backoff (100 ms doubling to 5 s) when the stream breaks.
pub async fn watch_versions(source: WeightsSource, sender: watch::Sender<Option<WeightsVersion>>) {
    let mut delay = Duration::from_millis(100);
    loop {
        if sender.is_closed() {
            return;
        }
        let newer_than = sender.borrow().as_ref().map(|w| w.version);
        match watch_once(&source, newer_than, &sender).await {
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
    source: &WeightsSource,
    newer_than: Option<u64>,
    sender: &watch::Sender<Option<WeightsVersion>>,
) -> Result<(), ActorError> {
    let mut client = source.connect().await?;
    let mut stream = client
        .watch_weights(WatchWeightsRequest {
            newer_than_version: newer_than,
        })
        .await?
        .into_inner();
    while let Some(version) = next_version(&mut stream).await? {
        debug!(version = version.version, "received weights");
        if sender.send(Some(version)).is_err() {
            return Ok(());
        }
    }
    Ok(())
}
