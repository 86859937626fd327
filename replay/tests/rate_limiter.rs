//! The samples-per-insert limiter blocks and releases requests. Tests wait on
//! the server's own "requests waiting" gauge, never on wall-clock sleeps.
#![allow(clippy::unwrap_used)]

mod common;

use std::time::Duration;

use capture_replay::config::RateLimiterConfig;
use capture_replay::{ReplayClient, ReplayConfig};
use common::{TestServer, small_batch, small_config};
use tonic::Code;

fn limited(samples_per_insert: f64, tolerance: f64, min_size_to_sample: u64) -> ReplayConfig {
    ReplayConfig {
        rate_limiter: RateLimiterConfig {
            enabled: true,
            samples_per_insert,
            tolerance,
            min_size_to_sample,
        },
        ..small_config()
    }
}

/// Returns once the server reports `inserts` / `samples` requests waiting.
async fn until_waiting(client: &mut ReplayClient, inserts: u64, samples: u64) {
    for _ in 0..10_000 {
        let limiter = client.info().await.unwrap().rate_limiter.unwrap();
        if limiter.inserts_waiting == inserts && limiter.samples_waiting == samples {
            return;
        }
        tokio::task::yield_now().await;
    }
    panic!("the server never reported {inserts} inserts and {samples} samples waiting");
}

#[tokio::test]
async fn sample_waits_for_min_size_then_proceeds() {
    let server = TestServer::start(limited(1.0, 100.0, 10)).await;
    let mut client = server.client().await;
    let mut sampler = server.client().await;
    let waiting = tokio::spawn(async move { sampler.sample(4, Duration::ZERO).await });
    until_waiting(&mut client, 0, 1).await;

    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(0, 6).to_proto()).await.unwrap();
    session.send(small_batch(6, 4).to_proto()).await.unwrap();
    session.finish().await.unwrap();

    let sampled = waiting.await.unwrap().unwrap();
    assert_eq!(sampled.indices.len(), 4);
    let limiter = client.info().await.unwrap().rate_limiter.unwrap();
    assert_eq!(limiter.sample_waits, 1);
    assert_eq!(limiter.samples_waiting, 0);
    assert!(limiter.sample_wait_micros > 0);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn insert_waits_when_samples_fall_behind() {
    // One sample per insert, 5 transitions of slack around min size 10.
    let server = TestServer::start(limited(1.0, 5.0, 10)).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(4).await.unwrap();
    session.send(small_batch(0, 10).to_proto()).await.unwrap();
    session.send(small_batch(10, 10).to_proto()).await.unwrap();
    // diff = 20 > max_diff 15: the third batch waits.
    session.send(small_batch(20, 10).to_proto()).await.unwrap();
    until_waiting(&mut client, 1, 0).await;
    assert_eq!(client.info().await.unwrap().size, 20);

    // Sampling 10 brings diff back to 10 and releases the insert.
    client.sample(10, Duration::ZERO).await.unwrap();
    let acks = session.finish().await.unwrap();
    assert_eq!(acks.len(), 3);
    assert_eq!(acks[2].size, 30);
    let info = client.info().await.unwrap();
    let limiter = info.rate_limiter.unwrap();
    assert_eq!(limiter.insert_waits, 1);
    assert_eq!(limiter.inserts_waiting, 0);
    assert_eq!(limiter.diff, 20.0);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn sample_waits_when_running_ahead() {
    let server = TestServer::start(limited(2.0, 4.0, 10)).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(0, 10).to_proto()).await.unwrap();
    session.finish().await.unwrap();
    // diff = 20, min_diff = 16: one sample of 5 is admitted (diff 15), the next waits.
    client.sample(5, Duration::ZERO).await.unwrap();
    let mut sampler = server.client().await;
    let waiting = tokio::spawn(async move { sampler.sample(5, Duration::ZERO).await });
    until_waiting(&mut client, 0, 1).await;
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(10, 1).to_proto()).await.unwrap();
    session.finish().await.unwrap();
    assert_eq!(waiting.await.unwrap().unwrap().indices.len(), 5);
    server.stop().await.unwrap();
}

#[tokio::test]
async fn sample_timeout_is_deadline_exceeded() {
    let server = TestServer::start(limited(1.0, 5.0, 10)).await;
    let mut client = server.client().await;
    let error = client
        .sample(4, Duration::from_millis(20))
        .await
        .unwrap_err();
    match error {
        capture_replay::ReplayError::Status(status) => {
            assert_eq!(status.code(), Code::DeadlineExceeded)
        }
        other => panic!("unexpected {other}"),
    }
    server.stop().await.unwrap();
}

#[tokio::test]
async fn shutdown_releases_waiting_requests() {
    let server = TestServer::start(limited(1.0, 5.0, 10)).await;
    let mut client = server.client().await;
    let mut sampler = server.client().await;
    let waiting = tokio::spawn(async move { sampler.sample(4, Duration::ZERO).await });
    until_waiting(&mut client, 0, 1).await;
    server.stop().await.unwrap();
    match waiting.await.unwrap() {
        Err(capture_replay::ReplayError::Status(status)) => {
            assert_eq!(status.code(), Code::Unavailable)
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[tokio::test]
async fn disabling_for_preload_then_enabling_starts_balanced() {
    let server = TestServer::start(limited(4.0, 8.0, 10)).await;
    server.table.set_rate_limiter_enabled(false);
    let mut client = server.client().await;
    let mut session = client.open_insert(4).await.unwrap();
    for start in (0..200).step_by(50) {
        session
            .send(small_batch(start, 50).to_proto())
            .await
            .unwrap();
    }
    session.finish().await.unwrap();
    server.table.set_rate_limiter_enabled(true);
    let limiter = client.info().await.unwrap().rate_limiter.unwrap();
    assert!(limiter.enabled);
    assert_eq!(limiter.diff, 40.0);
    client.sample(4, Duration::ZERO).await.unwrap();
    server.stop().await.unwrap();
}
