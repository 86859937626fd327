//! The parameter service moves chunked weights between a publisher and watchers, and takes
//! published weights only from the write token's holder, only safetensors, and only as large
//! as the server allows, whatever the first chunk claims.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use bytes::Bytes;
use capture_proto::MAX_WEIGHTS_CHUNK_BYTES;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_proto::learner::v1::{GetWeightsRequest, WatchWeightsRequest, WeightsChunk};
use capture_replay::Table;
use capture_replay::config::AuthConfig;
use capture_replay::parameters::{ChunkAssembler, ParameterStore, WeightsVersion, chunks};
use common::{TestServer, small_config};
use tonic::transport::Channel;
use tonic::{Code, Request};

const WRITE_TOKEN: &str = "publisher";
const READ_TOKEN: &str = "reader";

/// A safetensors buffer of one `u8` tensor `w` whose `len` values depend on `seed`.
fn blob(seed: u8, len: usize) -> Bytes {
    let values: Vec<u8> = (0..len)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect();
    let tensor =
        safetensors::tensor::TensorView::new(safetensors::Dtype::U8, vec![len], &values).unwrap();
    Bytes::from(safetensors::serialize([("w", tensor)], None).unwrap())
}

/// `message` with `authorization: Bearer <token>`.
fn with_token<T>(message: T, token: &str) -> Request<T> {
    let mut request = Request::new(message);
    request
        .metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    request
}

/// A replay server with both tokens hosting `store`, and a client without a token.
async fn server_with_tokens(
    store: Arc<ParameterStore>,
    max_weights_bytes: Option<u64>,
) -> (TestServer, ParametersClient<Channel>) {
    let mut config = small_config();
    config.auth = AuthConfig {
        write_token: Some(WRITE_TOKEN.into()),
        read_token: Some(READ_TOKEN.into()),
    };
    if let Some(max) = max_weights_bytes {
        config.max_weights_bytes = max;
    }
    let server = TestServer::start_with(Arc::new(Table::new(config).unwrap()), Some(store)).await;
    let client = ParametersClient::connect(server.endpoint.clone())
        .await
        .unwrap();
    (server, client)
}

/// Publishes `chunks` with `token`; the status of a refusal.
async fn publish(
    client: &mut ParametersClient<Channel>,
    chunks: Vec<WeightsChunk>,
    token: Option<&str>,
) -> Result<u64, tonic::Status> {
    let stream = tokio_stream::iter(chunks);
    let request = match token {
        Some(token) => with_token(stream, token),
        None => Request::new(stream),
    };
    client
        .publish_weights(request)
        .await
        .map(|ack| ack.into_inner().version)
}

/// The version served to a reader: `None` when nothing is.
async fn served(client: &mut ParametersClient<Channel>) -> Option<WeightsVersion> {
    let request = with_token(
        GetWeightsRequest {
            newer_than_version: None,
        },
        READ_TOKEN,
    );
    let mut stream = match client.get_weights(request).await {
        Ok(response) => response.into_inner(),
        Err(status) if status.code() == Code::NotFound => return None,
        Err(status) => panic!("GetWeights failed: {status:?}"),
    };
    let mut assembler = ChunkAssembler::default();
    let mut got = None;
    while let Some(chunk) = stream.message().await.unwrap() {
        got = assembler.push(chunk).unwrap();
    }
    got
}

#[tokio::test]
async fn publish_get_and_watch() {
    let store = Arc::new(ParameterStore::new());
    let (server, mut client) = server_with_tokens(store.clone(), None).await;

    let missing = client
        .get_weights(with_token(
            GetWeightsRequest {
                newer_than_version: None,
            },
            READ_TOKEN,
        ))
        .await
        .unwrap_err();
    assert_eq!(missing.code(), Code::NotFound);

    let mut watch = client
        .watch_weights(with_token(
            WatchWeightsRequest {
                newer_than_version: None,
            },
            READ_TOKEN,
        ))
        .await
        .unwrap()
        .into_inner();

    let first = WeightsVersion::new(1, 1000, blob(1, MAX_WEIGHTS_CHUNK_BYTES * 2 + 5));
    let ack = client
        .publish_weights(with_token(tokio_stream::iter(chunks(&first)), WRITE_TOKEN))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((ack.version, ack.total_bytes), (1, first.blob.len() as u64));

    let got = served(&mut client).await;
    assert_eq!(got.as_ref(), Some(&first));

    let mut up_to_date = client
        .get_weights(with_token(
            GetWeightsRequest {
                newer_than_version: Some(1),
            },
            READ_TOKEN,
        ))
        .await
        .unwrap()
        .into_inner();
    assert!(up_to_date.message().await.unwrap().is_none());

    let mut watched = ChunkAssembler::default();
    let mut seen = Vec::new();
    store
        .publish(WeightsVersion::new(2, 2000, blob(2, 10)))
        .unwrap();
    while seen.last() != Some(&2) {
        let chunk = watch.message().await.unwrap().unwrap();
        if let Some(weights) = watched.push(chunk).unwrap() {
            seen.push(weights.version);
        }
    }
    // Version 1 may be skipped if 2 was published before the watcher caught up.
    assert!(seen == vec![1, 2] || seen == vec![2], "{seen:?}");
    server.stop().await.unwrap();
}

#[tokio::test]
async fn publishing_needs_the_write_token_and_a_server_without_tokens_takes_none() {
    let store = Arc::new(ParameterStore::new());
    let (server, mut client) = server_with_tokens(store.clone(), None).await;
    let weights = WeightsVersion::new(1, 10, blob(1, 100));
    for (token, code) in [
        (None, Code::Unauthenticated),
        (Some("not-a-token"), Code::Unauthenticated),
        (Some(READ_TOKEN), Code::PermissionDenied),
    ] {
        let status = publish(&mut client, chunks(&weights), token)
            .await
            .unwrap_err();
        assert_eq!(status.code(), code, "{token:?}: {status:?}");
    }
    assert_eq!(store.latest(), None);
    assert_eq!(served(&mut client).await, None);
    server.stop().await.unwrap();

    // No `[auth]`: every caller would hold write access, so nobody publishes over the wire.
    let store = Arc::new(ParameterStore::new());
    let table = Arc::new(Table::new(small_config()).unwrap());
    let server = TestServer::start_with(table, Some(store.clone())).await;
    let mut client = ParametersClient::connect(server.endpoint.clone())
        .await
        .unwrap();
    let status = publish(&mut client, chunks(&weights), None)
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::Unimplemented, "{status:?}");
    assert!(status.message().contains("write token"), "{status:?}");
    assert_eq!(store.latest(), None);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_first_chunk_claiming_four_pebibytes_is_refused_and_the_server_keeps_serving() {
    let store = Arc::new(ParameterStore::new());
    let (server, mut client) = server_with_tokens(store.clone(), None).await;
    let claim = WeightsChunk {
        version: 1_000_000_000_000,
        training_step: 0,
        chunk_index: 0,
        total_chunks: 1,
        total_bytes: 4 << 50,
        sha256: Bytes::from(vec![0; 32]),
        data: Bytes::from_static(b"tiny"),
    };
    let status = publish(&mut client, vec![claim], Some(WRITE_TOKEN))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert!(
        status.message().contains(&(4u64 << 50).to_string())
            && status.message().contains(&(256u64 << 20).to_string()),
        "{status:?}"
    );
    assert_eq!(store.latest(), None);

    // The same server still takes and serves a real version.
    let weights = WeightsVersion::new(2, 20, blob(2, 1000));
    assert_eq!(
        publish(&mut client, chunks(&weights), Some(WRITE_TOKEN))
            .await
            .unwrap(),
        2
    );
    assert_eq!(served(&mut client).await, Some(weights));
    server.stop().await.unwrap();

    // A configured limit holds as the default does: one byte over it is refused at once.
    let store = Arc::new(ParameterStore::new());
    let limit = MAX_WEIGHTS_CHUNK_BYTES as u64;
    let (server, mut client) = server_with_tokens(store.clone(), Some(limit)).await;
    let over = WeightsVersion::new(1, 0, blob(1, MAX_WEIGHTS_CHUNK_BYTES));
    assert!(over.blob.len() as u64 > limit);
    let status = publish(&mut client, chunks(&over), Some(WRITE_TOKEN))
        .await
        .unwrap_err();
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert_eq!(store.latest(), None);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_blob_that_is_not_safetensors_is_refused_and_never_served() {
    let store = Arc::new(ParameterStore::new());
    let (server, mut client) = server_with_tokens(store.clone(), None).await;
    let good = WeightsVersion::new(1, 10, blob(1, 64));
    assert_eq!(
        publish(&mut client, chunks(&good), Some(WRITE_TOKEN))
            .await
            .unwrap(),
        1
    );
    let empty_header = {
        let mut bytes = 2u64.to_le_bytes().to_vec();
        bytes.extend_from_slice(b"{}");
        Bytes::from(bytes)
    };
    for bad in [
        Bytes::from_static(b"22 bytes, not weights!"),
        empty_header,
        blob(3, 64).slice(..60),
    ] {
        let poisoned = WeightsVersion::new(1_000_000_000_000, 0, bad);
        let status = publish(&mut client, chunks(&poisoned), Some(WRITE_TOKEN))
            .await
            .unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        assert!(status.message().contains("safetensors"), "{status:?}");
        assert_eq!(served(&mut client).await, Some(good.clone()));
    }
    // The refused versions left no trace: the next version after the good one is taken.
    let next = WeightsVersion::new(2, 20, blob(2, 64));
    assert_eq!(
        publish(&mut client, chunks(&next), Some(WRITE_TOKEN))
            .await
            .unwrap(),
        2
    );
    server.stop().await.unwrap();
}
