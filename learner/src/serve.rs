//! The learner's `capture.learner.v1.Parameters` server, with gRPC health and reflection.

use crate::LearnerError;
use capture_proto::learner::v1::parameters_server::ParametersServer;
use capture_replay::auth::AuthInterceptor;
use capture_replay::config::AuthConfig;
use capture_replay::parameters::{ParameterService, ParameterStore};
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Server;
use tracing::info;

/// Serves `store` on an already-bound listener until `shutdown` resolves. Health turns
/// SERVING once the service is built. `auth` holds the publish (write) and read tokens.
pub async fn serve_parameters(
    listener: TcpListener,
    store: Arc<ParameterStore>,
    auth: AuthConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), LearnerError> {
    let (health, health_service) = tonic_health::server::health_reporter();
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(capture_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| LearnerError::Config(format!("reflection: {e}")))?;
    let service = InterceptedService::new(
        ParameterService::new(store.clone()).into_server(),
        AuthInterceptor::new(&auth),
    );
    health
        .set_serving::<ParametersServer<ParameterService>>()
        .await;
    info!(address = ?listener.local_addr().ok(), "parameters server serving");
    let closing = store.clone();
    capture_replay::transport::server_keepalive(Server::builder())
        .add_service(health_service)
        .add_service(reflection)
        .add_service(service)
        .serve_with_incoming_shutdown(TcpListenerStream::new(listener), async move {
            shutdown.await;
            closing.close();
        })
        .await
        .map_err(|e| LearnerError::Config(format!("parameters server: {e}")))
}
