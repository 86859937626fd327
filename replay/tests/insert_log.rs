//! The insert log of the durable mode (`capture_replay::insert_log`) on real files: rows come
//! back after a restart in the order they went in, a checkpoint and the log together restore
//! each row once, overwritten segments are deleted, and corruption before the log's end is
//! refused with a message naming the file.

mod common;

use capture_replay::insert_log::{Durability, DurabilityConfig, InsertLog, log_bytes};
use capture_replay::{ReplayConfig, ReplayError, Table};
use common::{OBS_DIM, small_batch, small_config};

fn durable_config(dir: &std::path::Path, capacity: u64) -> ReplayConfig {
    ReplayConfig {
        capacity,
        durability: DurabilityConfig {
            mode: Durability::Log,
            dir: Some(dir.join("log")),
            segment_bytes: 1 << 20,
        },
        ..small_config()
    }
}

/// Inserts `batches` batches of `rows` into `table` and logs each, as the server does.
async fn insert_logged(table: &Table, log: &InsertLog, start: usize, batches: usize, rows: usize) {
    for k in 0..batches {
        let batch = small_batch(start + k * rows, rows);
        let inserted = table.insert(&batch).await.expect("insert");
        log.append(inserted.total_inserted - rows as u64, &batch.to_proto())
            .await
            .expect("append");
    }
}

#[tokio::test]
async fn rows_come_back_in_order_after_a_restart() {
    let dir = tempfile::tempdir().expect("dir");
    let config = durable_config(dir.path(), 1000);
    let table = Table::new(config.clone()).expect("table");
    let (log, recovered) = InsertLog::open(&table).expect("open").expect("log mode");
    assert_eq!(recovered.records, 0);
    insert_logged(&table, &log, 0, 10, 25).await;
    let before = table.contents();
    drop(log);
    let restarted = Table::new(config).expect("table");
    let (_log, recovered) = InsertLog::open(&restarted)
        .expect("open")
        .expect("log mode");
    assert_eq!((recovered.records, recovered.rows), (10, 250));
    assert_eq!(restarted.info().total_inserted, 250);
    assert_eq!(restarted.contents(), before);
}

#[tokio::test]
async fn a_checkpoint_and_the_log_restore_each_row_once() {
    let dir = tempfile::tempdir().expect("dir");
    let mut config = durable_config(dir.path(), 1000);
    config.checkpoint.dir = Some(dir.path().join("checkpoint"));
    let table = Table::open(config.clone()).expect("table");
    let (log, _) = InsertLog::open(&table).expect("open").expect("log mode");
    insert_logged(&table, &log, 0, 4, 50).await;
    table.checkpoint().await.expect("checkpoint");
    insert_logged(&table, &log, 200, 3, 50).await;
    let before = table.contents();
    drop(log);
    let restarted = Table::open(config).expect("restore the checkpoint");
    assert_eq!(restarted.info().total_inserted, 200);
    let (_log, recovered) = InsertLog::open(&restarted)
        .expect("open")
        .expect("log mode");
    assert_eq!((recovered.records, recovered.rows), (7, 150));
    assert_eq!(restarted.info().total_inserted, 350);
    assert_eq!(restarted.contents(), before);
}

#[tokio::test]
async fn segments_the_buffer_has_overwritten_are_deleted() {
    let dir = tempfile::tempdir().expect("dir");
    // 200 rows of obs 3 / act 2 are 200 · 44 bytes: a 1 MiB segment holds about 24k rows.
    let config = durable_config(dir.path(), 1000);
    let table = Table::new(config.clone()).expect("table");
    let (log, _) = InsertLog::open(&table).expect("open").expect("log mode");
    insert_logged(&table, &log, 0, 600, 200).await;
    let bytes = log_bytes(&dir.path().join("log")).expect("log bytes");
    let row_bytes = (2 * OBS_DIM as u64 + 2 + 3) * 4;
    println!("120000 rows of {row_bytes} bytes logged; {bytes} bytes of log kept");
    assert!(
        bytes < 3 << 20,
        "{bytes} bytes of log kept for a buffer of 1000 rows"
    );
    drop(log);
    let restarted = Table::new(config).expect("table");
    let (_log, _) = InsertLog::open(&restarted)
        .expect("open")
        .expect("log mode");
    assert_eq!(restarted.info().size, 1000);
    // The same 1000 newest rows, though in other slots of the ring (row obs[0] = its index).
    let rows = |table: &Table| {
        let contents = table.contents();
        let mut first: Vec<u64> = contents
            .obs
            .chunks(OBS_DIM as usize)
            .map(|obs| obs[0] as u64)
            .collect();
        first.sort_unstable();
        first
    };
    let expected: Vec<u64> = (119_000..120_000).collect();
    assert!(
        rows(&restarted) == expected,
        "the restored rows are not the newest 1000"
    );
    assert!(rows(&table) == expected);
}

#[tokio::test]
async fn corruption_before_the_end_of_the_log_is_refused() {
    let dir = tempfile::tempdir().expect("dir");
    let config = durable_config(dir.path(), 1000);
    let table = Table::new(config.clone()).expect("table");
    let (log, _) = InsertLog::open(&table).expect("open").expect("log mode");
    insert_logged(&table, &log, 0, 5, 20).await;
    drop(log);
    // A second start opens a second segment; the first is now not the newest.
    let again = Table::new(config.clone()).expect("table");
    let (log, _) = InsertLog::open(&again).expect("open").expect("log mode");
    insert_logged(&again, &log, 100, 1, 20).await;
    drop(log);
    let first = dir.path().join("log").join("inserts-00000001.log");
    let mut bytes = std::fs::read(&first).expect("read");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&first, bytes).expect("write");
    let Err(error) = InsertLog::open(&Table::new(config).expect("table")) else {
        panic!("a corrupt segment was accepted");
    };
    assert!(
        matches!(&error, ReplayError::CheckpointFormat { path, .. } if path == &first),
        "{error}"
    );
    assert!(error.to_string().contains("corrupt"), "{error}");
}

#[test]
fn the_log_mode_needs_a_directory() {
    let config = ReplayConfig::from_toml_str("[durability]\nmode = \"log\"\n");
    let Err(ReplayError::Config(message)) = config else {
        panic!("accepted: {config:?}");
    };
    assert!(message.contains("durability.dir"), "{message}");
}
