//! The parameter service moves chunked weights between a publisher and watchers.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use bytes::Bytes;
use capture_proto::MAX_WEIGHTS_CHUNK_BYTES;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_proto::learner::v1::{GetWeightsRequest, WatchWeightsRequest};
use capture_replay::Table;
use capture_replay::parameters::{ChunkAssembler, ParameterStore, WeightsVersion, chunks};
use common::{TestServer, small_config};
use tonic::Code;

fn blob(seed: u8, len: usize) -> Bytes {
    Bytes::from(
        (0..len)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect::<Vec<_>>(),
    )
}

#[tokio::test]
async fn publish_get_and_watch() {
    let store = Arc::new(ParameterStore::new());
    let table = Arc::new(Table::new(small_config()).unwrap());
    let server = TestServer::start_with(table, Some(store.clone())).await;
    let mut client = ParametersClient::connect(server.endpoint.clone())
        .await
        .unwrap();

    let missing = client
        .get_weights(GetWeightsRequest {
            newer_than_version: None,
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), Code::NotFound);

    let mut watch = client
        .watch_weights(WatchWeightsRequest {
            newer_than_version: None,
        })
        .await
        .unwrap()
        .into_inner();

    let first = WeightsVersion::new(1, 1000, blob(1, MAX_WEIGHTS_CHUNK_BYTES * 2 + 5));
    let ack = client
        .publish_weights(tokio_stream::iter(chunks(&first)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((ack.version, ack.total_bytes), (1, first.blob.len() as u64));

    let got = common::get_latest(&mut client).await;
    assert_eq!(got.as_ref(), Some(&first));

    let mut up_to_date = client
        .get_weights(GetWeightsRequest {
            newer_than_version: Some(1),
        })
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
