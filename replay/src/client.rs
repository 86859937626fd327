//! [`ReplayClient`]: a typed client of the replay service for actors and the
//! learner, with exponential-backoff connection and a pipelined
//! [`InsertSession`].
//!
//! After a connection is lost, calls fail with UNAVAILABLE and the underlying
//! channel reconnects on the next call; an actor that wants to ride out a
//! restart of the server calls [`ReplayClient::connect`] again (which backs
//! off) and reopens its insert session.

use std::time::Duration;

use capture_proto::replay::v1::replay_client::ReplayClient as RawClient;
use capture_proto::replay::v1::{
    CheckpointRequest, CheckpointResponse, InfoRequest, InfoResponse, InsertAck, InsertRequest,
    SampleRequest, SampleResponse, TransitionBatch,
};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Streaming;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

use crate::tls::ClientTls;
use crate::transport::{CALL_DEADLINE, CHECKPOINT_DEADLINE, with_deadline};
use tracing::warn;

use crate::auth::BearerToken;
use crate::error::ReplayError;
use crate::server::{CONNECTION_WINDOW_BYTES, STREAM_WINDOW_BYTES};

/// Exponential backoff between connection attempts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// First delay. Default 100 ms.
    pub initial: Duration,
    /// Longest delay. Default 5 s.
    pub max: Duration,
    /// Attempts before giving up. Default 10 (about 25 s in all).
    pub attempts: u32,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
            attempts: 10,
        }
    }
}

/// How to reach a replay server.
#[derive(Clone)]
pub struct ClientConfig {
    /// `http://host:port`.
    pub endpoint: String,
    /// Bearer token; none when the server has auth disabled.
    pub token: Option<String>,
    /// Largest message sent or received. Default 8 MiB, as the server.
    pub max_message_bytes: usize,
    /// Connection backoff.
    pub backoff: Backoff,
    /// TLS trust; none speaks plaintext (then `endpoint` is `http://`, else `https://`).
    pub tls: Option<ClientTls>,
}

impl std::fmt::Debug for ClientConfig {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("ClientConfig")
            .field("endpoint", &self.endpoint)
            .field("token", &self.token.as_ref().map(|_| "<redacted>"))
            .field("max_message_bytes", &self.max_message_bytes)
            .field("backoff", &self.backoff)
            .field("tls", &self.tls)
            .finish()
    }
}

impl ClientConfig {
    /// Defaults for `endpoint`.
    pub fn new(endpoint: impl Into<String>) -> Self {
        Self {
            endpoint: endpoint.into(),
            token: None,
            max_message_bytes: 8 << 20,
            backoff: Backoff::default(),
            tls: None,
        }
    }

    /// With TLS, trusting `tls`.
    pub fn with_tls(mut self, tls: ClientTls) -> Self {
        self.tls = Some(tls);
        self
    }

    /// With a bearer token.
    pub fn with_token(mut self, token: impl Into<String>) -> Self {
        self.token = Some(token.into());
        self
    }

    /// The transport endpoint, TLS files read: an unparsable address or a missing or refused
    /// CA file fails here, before any connection is tried.
    pub fn endpoint(&self) -> Result<Endpoint, ReplayError> {
        let endpoint = Endpoint::from_shared(self.endpoint.clone())?
            .tcp_nodelay(true)
            .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
            .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
            .connect_timeout(Duration::from_secs(5));
        crate::tls::client_endpoint(
            crate::transport::client_keepalive(endpoint),
            self.tls.as_ref(),
        )
    }
}

/// The generated client with the token interceptor.
pub type AuthedClient = RawClient<InterceptedService<Channel, BearerToken>>;

/// Typed client; cheap to clone (clones share the connection).
#[derive(Debug, Clone)]
pub struct ReplayClient {
    inner: AuthedClient,
}

impl ReplayClient {
    /// Connects, retrying with exponential backoff.
    pub async fn connect(config: ClientConfig) -> Result<Self, ReplayError> {
        let token = BearerToken::new(config.token.as_deref())?;
        let endpoint = config.endpoint()?;
        let mut delay = config.backoff.initial;
        let mut attempt = 1;
        let channel = loop {
            match endpoint.connect().await {
                Ok(channel) => break channel,
                Err(error) if attempt < config.backoff.attempts => {
                    warn!(
                        endpoint = %config.endpoint,
                        attempt,
                        delay_ms = delay.as_millis() as u64,
                        %error,
                        "replay connection failed, retrying"
                    );
                    tokio::time::sleep(delay).await;
                    delay = (delay * 2).min(config.backoff.max);
                    attempt += 1;
                }
                Err(error) => return Err(error.into()),
            }
        };
        let inner = RawClient::with_interceptor(channel, token)
            .max_decoding_message_size(config.max_message_bytes)
            .max_encoding_message_size(config.max_message_bytes);
        Ok(Self { inner })
    }

    /// The generated client, for calls this type does not wrap.
    pub fn raw(&self) -> AuthedClient {
        self.inner.clone()
    }

    /// One uniformly sampled batch; `timeout` zero waits as long as needed.
    pub async fn sample(
        &mut self,
        batch_size: u32,
        timeout: Duration,
    ) -> Result<SampleResponse, ReplayError> {
        let request = SampleRequest {
            batch_size,
            timeout_ms: u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX),
        };
        // The server waits up to `timeout`; the deadline leaves it that and a call's worth more.
        let request = if timeout.is_zero() {
            tonic::Request::new(request)
        } else {
            with_deadline(request, timeout + CALL_DEADLINE)
        };
        Ok(self.inner.sample(request).await?.into_inner())
    }

    /// Server state.
    pub async fn info(&mut self) -> Result<InfoResponse, ReplayError> {
        let request = with_deadline(InfoRequest {}, CALL_DEADLINE);
        Ok(self.inner.info(request).await?.into_inner())
    }

    /// Asks for a checkpoint now.
    pub async fn checkpoint(&mut self) -> Result<CheckpointResponse, ReplayError> {
        Ok(self
            .inner
            .checkpoint(with_deadline(CheckpointRequest {}, CHECKPOINT_DEADLINE))
            .await?
            .into_inner())
    }

    /// Opens an insert stream with up to `max_in_flight` unacknowledged batches.
    pub async fn open_insert(
        &mut self,
        max_in_flight: usize,
    ) -> Result<InsertSession, ReplayError> {
        let max_in_flight = max_in_flight.max(1);
        let (requests, receiver) = mpsc::channel(max_in_flight);
        let acks = self
            .inner
            .insert(ReceiverStream::new(receiver))
            .await?
            .into_inner();
        Ok(InsertSession {
            requests,
            acks,
            next_sequence: 0,
            in_flight: 0,
            max_in_flight,
        })
    }
}

/// A pipelined insert stream.
#[derive(Debug)]
pub struct InsertSession {
    requests: mpsc::Sender<InsertRequest>,
    acks: Streaming<InsertAck>,
    next_sequence: u64,
    in_flight: usize,
    max_in_flight: usize,
}

impl InsertSession {
    /// Sends a batch; when the window is full, first waits for the oldest
    /// ack, which it returns. A refused batch surfaces here or in
    /// [`Self::finish`] as the server's status.
    pub async fn send(&mut self, batch: TransitionBatch) -> Result<Option<InsertAck>, ReplayError> {
        let ack = if self.in_flight >= self.max_in_flight {
            Some(self.next_ack().await?)
        } else {
            None
        };
        let request = InsertRequest {
            sequence: self.next_sequence,
            batch: Some(batch),
        };
        if self.requests.send(request).await.is_err() {
            return Err(self
                .next_ack()
                .await
                .err()
                .unwrap_or(ReplayError::ShuttingDown));
        }
        self.next_sequence += 1;
        self.in_flight += 1;
        Ok(ack)
    }

    async fn next_ack(&mut self) -> Result<InsertAck, ReplayError> {
        match self.acks.message().await? {
            Some(ack) => {
                self.in_flight -= 1;
                Ok(ack)
            }
            None => Err(ReplayError::Status(tonic::Status::unavailable(
                "insert stream ended before every batch was acked",
            ))),
        }
    }

    /// Closes the stream and returns the remaining acks.
    pub async fn finish(mut self) -> Result<Vec<InsertAck>, ReplayError> {
        let mut acks = Vec::with_capacity(self.in_flight);
        let (closed, _) = mpsc::channel(1);
        drop(std::mem::replace(&mut self.requests, closed));
        while self.in_flight > 0 {
            acks.push(self.next_ack().await?);
        }
        Ok(acks)
    }
}
