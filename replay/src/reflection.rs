//! gRPC server reflection for every capture server, in both versions stock clients speak:
//! `grpc.reflection.v1` (grpcurl, recent grpc tools) and `grpc.reflection.v1alpha` (the
//! grpcio-reflection clients). Each server lists the services it really serves, health and
//! reflection included, and nothing else.

use tonic_reflection::server::{Builder, v1, v1alpha};

use crate::error::ReplayError;

/// `grpc.health.v1.Health`, which every capture server serves.
pub const HEALTH_SERVICE: &str = tonic_health::pb::health_server::SERVICE_NAME;

/// The two reflection services, listed by both.
pub const REFLECTION_SERVICES: [&str; 2] = [
    tonic_reflection::pb::v1::server_reflection_server::SERVICE_NAME,
    tonic_reflection::pb::v1alpha::server_reflection_server::SERVICE_NAME,
];

/// A reflection builder over capture's, health's and reflection's descriptors that lists
/// `served`, health and the reflection services.
fn builder<'b>(served: &[&str]) -> Builder<'b> {
    let mut builder = Builder::configure()
        .register_encoded_file_descriptor_set(capture_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET);
    let listed = served
        .iter()
        .copied()
        .chain([HEALTH_SERVICE])
        .chain(REFLECTION_SERVICES);
    for name in listed {
        builder = builder.with_service_name(name);
    }
    builder
}

/// The v1 and v1alpha reflection services of a server that serves `served` (full service
/// names such as `capture.replay.v1.Replay`) besides health and reflection.
#[allow(clippy::type_complexity)]
pub fn services(
    served: &[&str],
) -> Result<
    (
        v1::ServerReflectionServer<impl v1::ServerReflection>,
        v1alpha::ServerReflectionServer<impl v1alpha::ServerReflection>,
    ),
    ReplayError,
> {
    let refused = |error: tonic_reflection::server::Error| {
        ReplayError::Config(format!("reflection: {error}"))
    };
    let current = builder(served).build_v1().map_err(refused)?;
    let alpha = builder(served).build_v1alpha().map_err(refused)?;
    Ok((current, alpha))
}
