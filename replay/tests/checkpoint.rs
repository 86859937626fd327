//! Checkpoints: restore preserves size and contents, and requests keep being
//! served while a large checkpoint is written.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::time::Duration;

use capture_replay::checkpoint::HEADER_BYTES;
use capture_replay::config::CheckpointConfig;
use capture_replay::{ReplayConfig, ReplayError, Table};
use common::{
    EXTRAS_DIM, TestServer, extras_batch, extras_config, small_batch, small_config, transitions,
};

fn with_dir(config: ReplayConfig, dir: &std::path::Path) -> ReplayConfig {
    ReplayConfig {
        checkpoint: CheckpointConfig {
            dir: Some(dir.to_path_buf()),
            interval_secs: 0,
            ..CheckpointConfig::default()
        },
        ..config
    }
}

#[tokio::test]
async fn checkpoint_then_restore_preserves_contents() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let server = TestServer::start(config.clone()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(4).await.unwrap();
    // 1200 transitions into capacity 1000: the ring has wrapped.
    for start in (0..1200).step_by(100) {
        session
            .send(small_batch(start, 100).to_proto())
            .await
            .unwrap();
    }
    session.finish().await.unwrap();
    client.sample(64, Duration::ZERO).await.unwrap();
    let response = client.checkpoint().await.unwrap();
    assert_eq!(response.size, 1000);
    assert_eq!(
        response.bytes,
        std::fs::metadata(&response.path).unwrap().len()
    );
    let before = server.table.contents();
    let info_before = client.info().await.unwrap();
    server.stop().await.unwrap();

    let restored = TestServer::start(config).await;
    let mut client = restored.client().await;
    let info = client.info().await.unwrap();
    assert_eq!(info.size, 1000);
    assert_eq!(info.total_inserted, 1200);
    assert_eq!(info.total_sampled, info_before.total_sampled);
    assert_eq!(restored.table.contents(), before);
    // The ring continues where it stopped: the next insert overwrites slot 200.
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(5000, 1).to_proto()).await.unwrap();
    session.finish().await.unwrap();
    assert_eq!(
        restored.table.contents().reward[200],
        small_batch(5000, 1).reward[0]
    );
    restored.stop().await.unwrap();
}

/// The sampling stream is part of the checkpoint: a restored table draws exactly the indices
/// the checkpointed one drew next, and a table with a fresh generator does not.
#[tokio::test]
async fn restore_continues_the_sampling_stream() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let table = Table::new(config.clone()).unwrap();
    table.insert(&small_batch(0, 500)).await.unwrap();
    // Move the generator away from its seed first.
    for _ in 0..3 {
        table.sample(64, Duration::ZERO).await.unwrap();
    }
    table.checkpoint().await.unwrap();
    let mut next = Vec::new();
    for _ in 0..3 {
        next.push(table.sample(64, Duration::ZERO).await.unwrap().indices);
    }
    let restored = Table::open(config.clone()).unwrap();
    let mut resumed = Vec::new();
    for _ in 0..3 {
        resumed.push(restored.sample(64, Duration::ZERO).await.unwrap().indices);
    }
    assert_eq!(resumed, next);
    let fresh = Table::new(config).unwrap();
    fresh.insert(&small_batch(0, 500)).await.unwrap();
    let from_seed = fresh.sample(64, Duration::ZERO).await.unwrap().indices;
    assert_ne!(
        from_seed, next[0],
        "the restored stream is not the seed's first draw"
    );
}

/// The current file of `config`'s table rewritten in an older format version: bytes
/// `header_bytes..HEADER_BYTES` of the header dropped (with no extras the columns are the
/// same), the version and the checksum replaced.
fn downgrade(current: &[u8], version: u32, header_bytes: usize) -> Vec<u8> {
    let mut old = Vec::new();
    old.extend_from_slice(&current[..8]);
    old.extend_from_slice(&version.to_le_bytes());
    old.extend_from_slice(&current[12..header_bytes]);
    old.extend_from_slice(&current[HEADER_BYTES as usize..current.len() - 4]);
    let crc = crc32fast::hash(&old);
    old.extend_from_slice(&crc.to_le_bytes());
    old
}

/// A version-1 file (the layout before the RNG state) still restores its contents.
#[tokio::test]
async fn a_version_one_checkpoint_still_restores() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let table = Table::new(config.clone()).unwrap();
    table.insert(&small_batch(0, 120)).await.unwrap();
    let report = table.checkpoint().await.unwrap();
    let current = std::fs::read(&report.path).unwrap();
    std::fs::write(&report.path, downgrade(&current, 1, 80)).unwrap();
    let restored = Table::open(config).unwrap();
    assert_eq!(restored.contents(), small_batch(0, 120));
}

/// A version-2 file (the layout before `extras_dim`) restores its contents and its sampling
/// stream, as a buffer without extras.
#[tokio::test]
async fn a_version_two_checkpoint_still_restores() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let table = Table::new(config.clone()).unwrap();
    table.insert(&small_batch(0, 120)).await.unwrap();
    table.sample(16, Duration::ZERO).await.unwrap();
    let report = table.checkpoint().await.unwrap();
    let next = table.sample(16, Duration::ZERO).await.unwrap().indices;
    let current = std::fs::read(&report.path).unwrap();
    let v2 = downgrade(&current, 2, 136);
    assert_eq!(v2.len(), current.len() - 4);
    std::fs::write(&report.path, &v2).unwrap();
    let restored = Table::open(config.clone()).unwrap();
    assert_eq!(restored.contents(), small_batch(0, 120));
    assert_eq!(restored.contents().extras_dim, 0);
    let resumed = restored.sample(16, Duration::ZERO).await.unwrap().indices;
    assert_eq!(resumed, next);
    // A version-2 file holds no extras, so a server that expects some refuses it.
    let error = Table::open(with_dir(extras_config(), dir.path())).unwrap_err();
    assert!(
        matches!(error, ReplayError::CheckpointFormat { .. }),
        "{error}"
    );
    assert!(error.to_string().contains("extras 0"), "{error}");
}

#[tokio::test]
async fn checkpoint_then_restore_preserves_extras() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(extras_config(), dir.path());
    let server = TestServer::start(config.clone()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(4).await.unwrap();
    // 1200 transitions into capacity 1000: the extras column wraps with the others.
    for start in (0..1200).step_by(100) {
        session
            .send(extras_batch(start, 100).to_proto())
            .await
            .unwrap();
    }
    session.finish().await.unwrap();
    let response = client.checkpoint().await.unwrap();
    assert_eq!(
        response.bytes,
        std::fs::metadata(&response.path).unwrap().len()
    );
    assert_eq!(
        response.bytes,
        capture_replay::checkpoint::file_bytes(3, 2, EXTRAS_DIM as usize, 1000)
    );
    let before = server.table.contents();
    assert_eq!(before.extras.len(), 1000 * EXTRAS_DIM as usize);
    server.stop().await.unwrap();

    let restored = Table::open(config).unwrap();
    let contents = restored.contents();
    assert_eq!(contents, before);
    // Slot 0 holds transition 1000, slot 200 transition 200.
    let width = EXTRAS_DIM as usize;
    assert_eq!(contents.extras[0], extras_batch(1000, 1).extras[0]);
    assert_eq!(
        contents.extras[200 * width..201 * width],
        extras_batch(200, 1).extras[..]
    );
    let sampled = restored.sample(32, Duration::ZERO).await.unwrap();
    assert_eq!(sampled.transitions.extras.len(), 32 * width);
}

#[tokio::test]
async fn a_checkpoint_with_another_extras_dim_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(extras_config(), dir.path());
    let table = Table::new(config.clone()).unwrap();
    table.insert(&extras_batch(0, 30)).await.unwrap();
    table.checkpoint().await.unwrap();
    for extras_dim in [0, EXTRAS_DIM - 1, EXTRAS_DIM + 1] {
        let other = ReplayConfig {
            extras_dim,
            ..config.clone()
        };
        let error = Table::open(other).unwrap_err();
        assert!(
            matches!(error, ReplayError::CheckpointFormat { .. }),
            "{error}"
        );
        let message = error.to_string();
        assert!(
            message.contains(&format!(
                "extras {EXTRAS_DIM}, configured obs 3 act 2 extras {extras_dim}"
            )),
            "{message}"
        );
    }
    assert_eq!(Table::open(config).unwrap().contents(), extras_batch(0, 30));
}

#[tokio::test]
async fn shutdown_writes_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let server = TestServer::start(config.clone()).await;
    let mut client = server.client().await;
    let mut session = client.open_insert(1).await.unwrap();
    session.send(small_batch(0, 42).to_proto()).await.unwrap();
    session.finish().await.unwrap();
    server.stop().await.unwrap();
    let table = Table::open(config).unwrap();
    assert_eq!(table.contents(), small_batch(0, 42));
}

#[tokio::test]
async fn corrupt_checkpoint_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let config = with_dir(small_config(), dir.path());
    let table = Table::new(config.clone()).unwrap();
    table.insert(&small_batch(0, 30)).await.unwrap();
    let report = table.checkpoint().await.unwrap();
    let mut bytes = std::fs::read(&report.path).unwrap();
    bytes[200] ^= 0xff;
    std::fs::write(&report.path, &bytes).unwrap();
    let error = Table::open(config.clone()).unwrap_err();
    assert!(
        matches!(error, ReplayError::CheckpointFormat { .. }),
        "{error}"
    );
    let mut other_dims = config;
    other_dims.obs_dim = 4;
    let error = Table::open(other_dims).unwrap_err();
    assert!(error.to_string().contains("dims"), "{error}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_are_served_while_a_large_checkpoint_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let (obs_dim, act_dim) = (60usize, 14usize);
    let config = with_dir(
        ReplayConfig {
            capacity: 200_000,
            obs_dim: obs_dim as u32,
            act_dim: act_dim as u32,
            max_batch: 4096,
            ..small_config()
        },
        dir.path(),
    );
    let table = Arc::new(Table::new(config).unwrap());
    let fill = transitions(0, 4096, obs_dim, act_dim);
    for _ in 0..(200_000 / 4096 + 1) {
        table.insert(&fill).await.unwrap();
    }
    let server = TestServer::start_with(table, None).await;
    let mut client = server.client().await;
    let mut checkpointer = server.client().await;
    let size_at_start = client.info().await.unwrap().size;
    assert_eq!(size_at_start, 200_000);

    let checkpoint = tokio::spawn(async move { checkpointer.checkpoint().await });
    let batch = transitions(0, 256, obs_dim, act_dim).to_proto();
    let mut session = client.open_insert(1).await.unwrap();
    let (mut inserts_during, mut samples_during) = (0u64, 0u64);
    while !checkpoint.is_finished() {
        if session.send(batch.clone()).await.unwrap().is_some() {
            inserts_during += 1;
        }
        client.sample(256, Duration::ZERO).await.unwrap();
        samples_during += 1;
    }
    let response = checkpoint.await.unwrap().unwrap();
    session.finish().await.unwrap();
    println!(
        "checkpoint of {} transitions ({} bytes) took {} ms, blocked requests for {} us; \
         served {inserts_during} inserts and {samples_during} samples meanwhile",
        response.size,
        response.bytes,
        response.duration_micros / 1000,
        response.blocked_micros
    );
    assert!(samples_during > 0 && inserts_during > 0);
    assert_eq!(response.size, 200_000);
    assert!(
        response.blocked_micros < 50_000,
        "snapshot held the lock {} us",
        response.blocked_micros
    );
    server.stop().await.unwrap();
}
