//! Transport settings every server and client of the service shares: HTTP/2 keepalive for the
//! long-lived streams (`Insert`, `WatchWeights`), whose silence would otherwise hide a dead
//! peer, and the deadlines of the calls that end.

use std::time::Duration;

use tonic::transport::{Endpoint, Server};

/// Interval between HTTP/2 pings on an idle connection.
pub const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(30);
/// A ping unanswered for this long closes the connection.
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(10);
/// Deadline of a short unary call (`Info`, and `Sample` beyond the wait it asks for).
pub const CALL_DEADLINE: Duration = Duration::from_secs(30);
/// Deadline of `Checkpoint`, which writes the whole buffer to disk.
pub const CHECKPOINT_DEADLINE: Duration = Duration::from_secs(600);

/// A server that pings idle clients.
pub fn server_keepalive(builder: Server) -> Server {
    builder
        .http2_keepalive_interval(Some(KEEPALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(KEEPALIVE_TIMEOUT))
}

/// A server whose connections carry at most `limits.max_streams_per_connection` calls at once
/// (the HTTP/2 SETTINGS_MAX_CONCURRENT_STREAMS it announces, and the same cap on requests
/// in service per connection).
pub fn bounded(builder: Server, limits: &crate::listener::ConnectionLimits) -> Server {
    builder
        .max_concurrent_streams(Some(limits.max_streams_per_connection))
        .concurrency_limit_per_connection(limits.max_streams_per_connection as usize)
}

/// A client endpoint that pings an idle server, also while no call is open.
pub fn client_keepalive(endpoint: Endpoint) -> Endpoint {
    endpoint
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true)
}

/// `message` as a request with `deadline`.
pub fn with_deadline<T>(message: T, deadline: Duration) -> tonic::Request<T> {
    let mut request = tonic::Request::new(message);
    request.set_timeout(deadline);
    request
}
