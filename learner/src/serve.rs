//! The learner's `capture.learner.v1.Parameters` server, with gRPC health and reflection.

use crate::LearnerError;
use capture_proto::learner::v1::parameters_server::ParametersServer;
use capture_replay::auth::AuthInterceptor;
use capture_replay::config::{AuthConfig, ConnectionLimits};
use capture_replay::parameters::{ParameterService, ParameterStore, Publishing};
use capture_replay::tls::ServerTls;
use std::future::Future;
use std::sync::Arc;
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Server;
use tracing::info;

/// What the learner's server answers to `PublishWeights`, whoever asks.
pub const PUBLISHING_REFUSED: &str = "the learner's parameters server takes no published weights: \
     the learner is the only publisher of its weights";

/// Builds the server for `store` on an already-bound listener and returns the future that
/// serves it until `shutdown` resolves (spawn it or await it). `GetWeights` and
/// `WatchWeights` accept either token of `auth`. `PublishWeights` is not served: it is
/// answered UNIMPLEMENTED ([`PUBLISHING_REFUSED`]) whatever the token, since the learner
/// publishes into `store` in process. With `tls` the server speaks TLS only. Connections
/// are bounded by `limits` (`capture_replay::listener`). Reflection
/// (v1 and v1alpha) lists `capture.learner.v1.Parameters`, health and reflection.
///
/// Everything that can be wrong with the settings fails here, before anything is served:
/// tokens that break the rule of the replay server's `[auth]` are [`LearnerError::Config`],
/// a missing, unreadable or refused certificate or key is [`LearnerError::Tls`] naming the
/// file. Health turns SERVING once the future starts.
pub fn serve_parameters(
    listener: TcpListener,
    store: Arc<ParameterStore>,
    auth: &AuthConfig,
    tls: Option<&ServerTls>,
    limits: &ConnectionLimits,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<impl Future<Output = Result<(), LearnerError>> + Send + 'static, LearnerError> {
    auth.validate("parameters_auth")
        .map_err(|error| LearnerError::Config(error.to_string()))?;
    limits
        .validate("parameters_limits")
        .map_err(|error| LearnerError::Config(error.to_string()))?;
    let builder = capture_replay::tls::server_builder(
        capture_replay::transport::bounded(
            capture_replay::transport::server_keepalive(Server::builder()),
            limits,
        ),
        tls,
    )?;
    let limits = limits.clone();
    let (reflection, reflection_v1alpha) = capture_replay::reflection::services(&[
        capture_proto::learner::v1::parameters_server::SERVICE_NAME,
    ])
    .map_err(|e| LearnerError::Config(e.to_string()))?;
    let interceptor = AuthInterceptor::new(auth);
    let (auth_enabled, tls_enabled) = (interceptor.enabled(), tls.is_some());
    let service = InterceptedService::new(
        ParameterService::new(store.clone(), Publishing::Refused(PUBLISHING_REFUSED)).into_server(),
        interceptor,
    );
    Ok(async move {
        let (health, health_service) = tonic_health::server::health_reporter();
        health
            .set_serving::<ParametersServer<ParameterService>>()
            .await;
        info!(
            address = ?listener.local_addr().ok(),
            auth = auth_enabled,
            tls = tls_enabled,
            "parameters server serving"
        );
        let mut builder = builder;
        builder
            .add_service(health_service)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .add_service(service)
            .serve_with_incoming_shutdown(
                capture_replay::listener::guarded_incoming(listener, &limits, Default::default()),
                async move {
                    shutdown.await;
                    store.close();
                },
            )
            .await
            .map_err(|e| LearnerError::Config(format!("parameters server: {e}")))
    })
}
