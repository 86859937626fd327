//! Insert then sample over real gRPC; values come back bit for bit.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use capture_replay::{BatchLimits, Transitions};
use common::{
    ACT_DIM, EXTRAS_DIM, OBS_DIM, TestServer, extras_batch, extras_config, small_batch,
    small_config,
};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_client::HealthClient;

#[tokio::test]
async fn insert_then_sample_preserves_values() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let inserted = small_batch(0, 100);
    let mut session = client.open_insert(2).await.unwrap();
    let mut acks = Vec::new();
    acks.extend(session.send(inserted.to_proto()).await.unwrap());
    acks.extend(session.finish().await.unwrap());
    assert_eq!(acks.len(), 1);
    assert_eq!(
        (
            acks[0].sequence,
            acks[0].accepted,
            acks[0].size,
            acks[0].total_inserted
        ),
        (0, 100, 100, 100)
    );

    let response = client.sample(256, Duration::ZERO).await.unwrap();
    let limits = BatchLimits::new(OBS_DIM, ACT_DIM, 256);
    let sampled = Transitions::from_proto(response.batch.as_ref().unwrap(), &limits).unwrap();
    assert_eq!(sampled.count(), 256);
    assert_eq!(response.indices.len(), 256);
    let (obs, act) = (OBS_DIM as usize, ACT_DIM as usize);
    for (row, &slot) in response.indices.iter().enumerate() {
        let slot = slot as usize;
        let bits = |values: &[f32]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&sampled.obs[row * obs..(row + 1) * obs]),
            bits(&inserted.obs[slot * obs..(slot + 1) * obs])
        );
        assert_eq!(
            bits(&sampled.next_obs[row * obs..(row + 1) * obs]),
            bits(&inserted.next_obs[slot * obs..(slot + 1) * obs])
        );
        assert_eq!(
            bits(&sampled.action[row * act..(row + 1) * act]),
            bits(&inserted.action[slot * act..(slot + 1) * act])
        );
        assert_eq!(
            sampled.reward[row].to_bits(),
            inserted.reward[slot].to_bits()
        );
        assert_eq!(sampled.terminated[row], inserted.terminated[slot]);
        assert_eq!(sampled.truncated[row], inserted.truncated[slot]);
    }
    assert_eq!(server.table.contents(), inserted);

    let info = client.info().await.unwrap();
    assert_eq!(
        (info.size, info.total_inserted, info.total_sampled),
        (100, 100, 256)
    );
    assert_eq!((info.insert_batches, info.sample_requests), (1, 1));
    server.stop().await.unwrap();
}

#[tokio::test]
async fn extras_come_back_with_their_rows() {
    let server = TestServer::start(extras_config()).await;
    let mut client = server.client().await;
    let info = client.info().await.unwrap();
    assert_eq!(
        (info.obs_dim, info.act_dim, info.extras_dim),
        (OBS_DIM, ACT_DIM, EXTRAS_DIM)
    );
    let inserted = extras_batch(0, 100);
    let mut session = client.open_insert(2).await.unwrap();
    session.send(inserted.to_proto()).await.unwrap();
    session.finish().await.unwrap();
    assert_eq!(server.table.contents(), inserted);

    let response = client.sample(256, Duration::ZERO).await.unwrap();
    let wire = response.batch.as_ref().unwrap();
    assert_eq!(wire.extras_dim, EXTRAS_DIM);
    let limits = BatchLimits::with_extras(OBS_DIM, ACT_DIM, EXTRAS_DIM, 256);
    let sampled = Transitions::from_proto(wire, &limits).unwrap();
    assert_eq!(sampled.extras.len(), 256 * EXTRAS_DIM as usize);
    let (obs, extras) = (OBS_DIM as usize, EXTRAS_DIM as usize);
    let bits = |values: &[f32]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (row, &slot) in response.indices.iter().enumerate() {
        let slot = slot as usize;
        let sampled_extras = &sampled.extras[row * extras..(row + 1) * extras];
        assert_eq!(
            bits(sampled_extras),
            bits(&inserted.extras[slot * extras..(slot + 1) * extras])
        );
        // The extras of a row belong to that row's observation.
        assert_eq!(sampled_extras[0], 1000.0 + sampled.obs[row * obs]);
        assert_eq!(
            bits(&sampled.obs[row * obs..(row + 1) * obs]),
            bits(&inserted.obs[slot * obs..(slot + 1) * obs])
        );
    }
    server.stop().await.unwrap();
}

#[tokio::test]
async fn a_server_without_extras_reports_extras_dim_zero() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    assert_eq!(client.info().await.unwrap().extras_dim, 0);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn health_reports_serving() {
    let server = TestServer::start(small_config()).await;
    let channel = tonic::transport::Endpoint::from_shared(server.endpoint.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = HealthClient::new(channel);
    let status = health
        .check(HealthCheckRequest {
            service: "capture.replay.v1.Replay".into(),
        })
        .await
        .unwrap()
        .into_inner()
        .status;
    assert_eq!(
        status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    server.stop().await.unwrap();
}

#[tokio::test]
async fn pipelined_batches_are_acked_in_order() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(3).await.unwrap();
    let mut acks = Vec::new();
    for start in (0..500).step_by(50) {
        acks.extend(
            session
                .send(small_batch(start, 50).to_proto())
                .await
                .unwrap(),
        );
    }
    acks.extend(session.finish().await.unwrap());
    let sequences: Vec<u64> = acks.iter().map(|ack| ack.sequence).collect();
    assert_eq!(sequences, (0..10).collect::<Vec<_>>());
    assert_eq!(acks.last().unwrap().total_inserted, 500);
    assert_eq!(server.table.contents(), small_batch(0, 500));
    server.stop().await.unwrap();
}

#[tokio::test]
async fn shutdown_ends_open_insert_streams() {
    let server = TestServer::start(small_config()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(0, 5).to_proto()).await.unwrap();
    // The first ack arrives; the stream stays open while the server stops.
    session.send(small_batch(5, 5).to_proto()).await.unwrap();
    server.stop().await.unwrap();
    // Whatever the last ack, finishing returns instead of hanging.
    let _ = session.finish().await;
}
