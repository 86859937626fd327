//! [`guarded_incoming`]: the connections a server takes, bounded.
//!
//! Every server of the service (the replay, a replay hosting weights, the learner's
//! parameters server) accepts through this loop instead of tonic's own:
//!
//! - at most [`ConnectionLimits::max_connections`] connections are open at once; one more is
//!   accepted and closed at once (its descriptor freed), so a flood of connections cannot take
//!   every descriptor of the process;
//! - an accept that fails because the process or the system is out of descriptors (EMFILE,
//!   ENFILE) or memory waits before the next try, 10 ms doubling to 1 s, instead of retrying
//!   at once and spinning a core;
//! - a connection must send its first [`HANDSHAKE_BYTES`] bytes (the HTTP/2 client preface,
//!   or the start of a TLS ClientHello) within [`ConnectionLimits::handshake_timeout_s`], or
//!   it is closed: a client that opens TCP connections and sends nothing holds no descriptor
//!   for long.
//!
//! What a connection may do once it is open is bounded by the HTTP/2 settings the servers set
//! from the same limits (`max_streams_per_connection`) and by the insert byte budget of the
//! replay service (`ReplayService`).

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio::time::{Instant, Sleep};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::server::{Connected, TcpConnectInfo};
use tracing::warn;

use crate::error::ReplayError;

/// Bytes a new connection must send before its handshake deadline: the length of the HTTP/2
/// client preface (`PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n`).
pub const HANDSHAKE_BYTES: usize = 24;
/// First wait after an accept failed for want of descriptors or memory.
const ACCEPT_BACKOFF_MIN: Duration = Duration::from_millis(10);
/// Longest wait between accept tries.
const ACCEPT_BACKOFF_MAX: Duration = Duration::from_secs(1);

/// Bounds on the connections one server holds (`[limits]` of the replay's config and
/// `parameters_limits` of the learner's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConnectionLimits {
    /// Connections open at once; one more is closed as soon as it is accepted. Default 256.
    pub max_connections: usize,
    /// Concurrent HTTP/2 streams (calls) per connection. Default 16.
    pub max_streams_per_connection: u32,
    /// Seconds a new connection has to send its first 24 bytes. Default 10.
    pub handshake_timeout_s: f64,
    /// Bytes of decoded insert batches the replay holds at once while they wait on the rate
    /// limiter or for the table; an insert beyond it is refused with RESOURCE_EXHAUSTED (the
    /// batch is not acknowledged, and the actor resends it after a backoff). Default 256 MiB.
    pub max_pending_insert_bytes: u64,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        Self {
            max_connections: 256,
            max_streams_per_connection: 16,
            handshake_timeout_s: 10.0,
            max_pending_insert_bytes: 256 << 20,
        }
    }
}

impl ConnectionLimits {
    /// Checks every bound; `section` names the config section in the message.
    pub fn validate(&self, section: &str) -> Result<(), ReplayError> {
        let fail = |message: String| Err(ReplayError::Config(format!("{section}.{message}")));
        if self.max_connections == 0 || self.max_connections > 1 << 20 {
            return fail(format!(
                "max_connections must be between 1 and {}, is {}",
                1 << 20,
                self.max_connections
            ));
        }
        if self.max_streams_per_connection == 0 {
            return fail("max_streams_per_connection must be at least 1".into());
        }
        if !(self.handshake_timeout_s.is_finite()
            && self.handshake_timeout_s > 0.0
            && self.handshake_timeout_s <= 3600.0)
        {
            return fail(format!(
                "handshake_timeout_s must be in (0, 3600], is {}",
                self.handshake_timeout_s
            ));
        }
        if self.max_pending_insert_bytes == 0 || self.max_pending_insert_bytes > 1 << 40 {
            return fail(format!(
                "max_pending_insert_bytes must be between 1 and 2^40, is {}",
                self.max_pending_insert_bytes
            ));
        }
        Ok(())
    }

    /// The handshake deadline as a duration.
    pub fn handshake_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.handshake_timeout_s)
    }
}

/// Counters of what the accept loop turned away, for logs and tests.
#[derive(Debug, Default)]
pub struct ListenerCounters {
    /// Connections closed at accept because `max_connections` were open.
    pub refused_connections: AtomicU64,
    /// Connections closed because they sent too little before the handshake deadline.
    pub handshake_timeouts: AtomicU64,
    /// Accepts that failed (out of descriptors, memory, or aborted by the peer).
    pub accept_errors: AtomicU64,
}

/// An accepted connection: the TCP stream, its slot among `max_connections`, and the
/// handshake deadline until its first [`HANDSHAKE_BYTES`] bytes have arrived.
#[derive(Debug)]
pub struct Guarded {
    stream: TcpStream,
    _slot: OwnedSemaphorePermit,
    deadline: Option<Pin<Box<Sleep>>>,
    received: usize,
    counters: Arc<ListenerCounters>,
}

impl AsyncRead for Guarded {
    fn poll_read(
        mut self: Pin<&mut Self>,
        context: &mut Context<'_>,
        buffer: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = &mut *self;
        let before = buffer.filled().len();
        let polled = Pin::new(&mut this.stream).poll_read(context, buffer);
        if this.deadline.is_some() {
            if let Poll::Ready(Ok(())) = polled {
                this.received += buffer.filled().len() - before;
                if this.received >= HANDSHAKE_BYTES {
                    this.deadline = None;
                }
                return polled;
            }
            if let Some(deadline) = this.deadline.as_mut()
                && deadline.as_mut().poll(context).is_ready()
            {
                this.counters
                    .handshake_timeouts
                    .fetch_add(1, Ordering::Relaxed);
                return Poll::Ready(Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    "no handshake before the deadline",
                )));
            }
        }
        polled
    }
}

impl AsyncWrite for Guarded {
    fn poll_write(
        mut self: Pin<&mut Self>,
        context: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write(context, data)
    }

    fn poll_flush(mut self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(context)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_shutdown(context)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        context: &mut Context<'_>,
        buffers: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write_vectored(context, buffers)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }
}

impl Connected for Guarded {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.stream.connect_info()
    }
}

/// Whether an accept error means the process or the system ran out of something it gets
/// back later (descriptors, buffers, memory): then waiting, not retrying at once, helps.
fn exhausted(error: &io::Error) -> bool {
    matches!(
        error.raw_os_error(),
        Some(libc_codes::EMFILE | libc_codes::ENFILE | libc_codes::ENOBUFS | libc_codes::ENOMEM)
    )
}

/// Linux's errno values for running out (ENOBUFS differs on other Unixes; the service's
/// images and CI are Linux).
mod libc_codes {
    pub const ENOMEM: i32 = 12;
    pub const ENFILE: i32 = 23;
    pub const EMFILE: i32 = 24;
    pub const ENOBUFS: i32 = 105;
}

/// The connections `listener` accepts, bounded by `limits` (module docs), as the stream
/// tonic's `serve_with_incoming` takes. The accept loop runs on its own task and ends when
/// the stream is dropped.
pub fn guarded_incoming(
    listener: TcpListener,
    limits: &ConnectionLimits,
    counters: Arc<ListenerCounters>,
) -> ReceiverStream<io::Result<Guarded>> {
    let (sender, receiver) = mpsc::channel(1);
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    let handshake = limits.handshake_timeout();
    let max_connections = limits.max_connections;
    tokio::spawn(async move {
        let mut backoff = ACCEPT_BACKOFF_MIN;
        let mut last_warning: Option<Instant> = None;
        let mut warn_now = move || {
            let now = Instant::now();
            let due =
                last_warning.is_none_or(|at| now.duration_since(at) >= Duration::from_secs(10));
            if due {
                last_warning = Some(now);
            }
            due
        };
        loop {
            let accepted = tokio::select! {
                _ = sender.closed() => return,
                accepted = listener.accept() => accepted,
            };
            let stream = match accepted {
                Ok((stream, _)) => {
                    backoff = ACCEPT_BACKOFF_MIN;
                    stream
                }
                Err(error) => {
                    counters.accept_errors.fetch_add(1, Ordering::Relaxed);
                    if exhausted(&error) {
                        if warn_now() {
                            warn!(%error, wait_ms = backoff.as_millis() as u64, "accept failed; waiting before the next");
                        }
                        tokio::time::sleep(backoff).await;
                        backoff = (backoff * 2).min(ACCEPT_BACKOFF_MAX);
                    }
                    continue;
                }
            };
            let Ok(slot) = slots.clone().try_acquire_owned() else {
                counters.refused_connections.fetch_add(1, Ordering::Relaxed);
                if warn_now() {
                    warn!(
                        max_connections,
                        "connection limit reached; closing a new connection"
                    );
                }
                drop(stream);
                continue;
            };
            if let Err(error) = stream.set_nodelay(true) {
                tracing::debug!(%error, "set_nodelay failed; closing the connection");
                continue;
            }
            let guarded = Guarded {
                stream,
                _slot: slot,
                deadline: Some(Box::pin(tokio::time::sleep(handshake))),
                received: 0,
                counters: counters.clone(),
            };
            if sender.send(Ok(guarded)).await.is_err() {
                return;
            }
        }
    });
    ReceiverStream::new(receiver)
}
