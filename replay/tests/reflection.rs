//! Server reflection answers both versions stock clients speak, `grpc.reflection.v1` and
//! `grpc.reflection.v1alpha` (grpcio-reflection), and lists only the services a server serves.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use capture_replay::Table;
use capture_replay::parameters::ParameterStore;
use common::{TestServer, small_config};
use tonic::transport::Channel;
use tonic_reflection::pb::{v1, v1alpha};

const REPLAY: &str = "capture.replay.v1.Replay";
const PARAMETERS: &str = "capture.learner.v1.Parameters";
const ALWAYS: [&str; 3] = [
    "grpc.health.v1.Health",
    "grpc.reflection.v1.ServerReflection",
    "grpc.reflection.v1alpha.ServerReflection",
];

async fn channel(endpoint: &str) -> Channel {
    Channel::from_shared(endpoint.to_string())
        .unwrap()
        .connect()
        .await
        .unwrap()
}

/// The services a v1alpha client is told of, sorted.
async fn listed_by_v1alpha(endpoint: &str) -> Vec<String> {
    use v1alpha::server_reflection_client::ServerReflectionClient;
    use v1alpha::server_reflection_request::MessageRequest;
    use v1alpha::server_reflection_response::MessageResponse;
    let mut client = ServerReflectionClient::new(channel(endpoint).await);
    let request = v1alpha::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = client
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let response = responses.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = response.message_response else {
        panic!("not a service list: {response:?}");
    };
    let mut names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    names.sort();
    names
}

/// The services a v1 client is told of, sorted.
async fn listed_by_v1(endpoint: &str) -> Vec<String> {
    use v1::server_reflection_client::ServerReflectionClient;
    use v1::server_reflection_request::MessageRequest;
    use v1::server_reflection_response::MessageResponse;
    let mut client = ServerReflectionClient::new(channel(endpoint).await);
    let request = v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = client
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let response = responses.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = response.message_response else {
        panic!("not a service list: {response:?}");
    };
    let mut names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    names.sort();
    names
}

fn sorted(names: &[&str]) -> Vec<String> {
    let mut names: Vec<String> = names.iter().map(|name| name.to_string()).collect();
    names.sort();
    names
}

#[tokio::test]
async fn the_standalone_replay_lists_its_services_to_v1alpha_and_v1_clients_and_not_parameters() {
    let server = TestServer::start(small_config()).await;
    let expected = sorted(&[REPLAY, ALWAYS[0], ALWAYS[1], ALWAYS[2]]);
    assert_eq!(listed_by_v1alpha(&server.endpoint).await, expected);
    assert_eq!(listed_by_v1(&server.endpoint).await, expected);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_replay_hosting_a_parameter_store_lists_the_parameters_service_too() {
    let table = Arc::new(Table::new(small_config()).unwrap());
    let server = TestServer::start_with(table, Some(Arc::new(ParameterStore::new()))).await;
    let expected = sorted(&[REPLAY, PARAMETERS, ALWAYS[0], ALWAYS[1], ALWAYS[2]]);
    assert_eq!(listed_by_v1alpha(&server.endpoint).await, expected);
    assert_eq!(listed_by_v1(&server.endpoint).await, expected);
    server.stop().await.unwrap();
}
