//! The fault-and-abuse suite (issue 21): real `capture` processes on 127.0.0.1, attacked the way
//! an outside client could, each test reproducing one failure that was found and checking that
//! it now holds. Figures (RSS, CPU) are printed for the reliability section of docs/operations.md; the
//! assertions are bounds, not timings.
//!
//! The rest of the suite lives beside the code it checks: publishing without a token, with a
//! huge size or a non-safetensors blob (`replay/tests/parameters.rs`, and the learner below);
//! a learner killed with SIGKILL keeps its versions unique (`processes.rs`); v1alpha and v1
//! reflection clients (`replay/tests/reflection.rs`); malformed batches
//! (`replay/tests/bad_input.rs`).

use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_proto::learner::v1::{GetWeightsRequest, WeightsChunk};
use capture_proto::replay::v1::InfoRequest;
use capture_proto::replay::v1::InsertRequest;
use capture_proto::replay::v1::replay_client::ReplayClient as RawReplayClient;
use capture_replay::Transitions;
use capture_tests::{Process, start_server, start_server_with_open_files};
use std::io::Read;
use std::path::Path;
use std::time::{Duration, Instant};
use tonic::Code;
use tonic::transport::{Channel, Endpoint};

const OBS: usize = 66;
const ACT: usize = 14;
const WRITE_TOKEN: &str = "faults-write";

/// A fresh directory holding `replay.toml`, removed when dropped.
fn test_dir(name: &str, replay_toml: &str) -> tempfile::TempDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("faults-{name}-"))
        .tempdir()
        .expect("test dir");
    std::fs::write(dir.path().join("replay.toml"), replay_toml).expect("write replay.toml");
    dir
}

fn start_replay(dir: &Path) -> (Process, String) {
    start_server(
        &[
            "replay",
            "--config",
            "replay.toml",
            "--listen",
            "127.0.0.1:0",
        ],
        dir,
    )
}

async fn channel(address: &str) -> Channel {
    Endpoint::from_shared(format!("http://{address}"))
        .expect("endpoint")
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .expect("connect")
}

fn with_token<T>(message: T) -> tonic::Request<T> {
    let mut request = tonic::Request::new(message);
    request.metadata_mut().insert(
        "authorization",
        format!("Bearer {WRITE_TOKEN}").parse().expect("header"),
    );
    request
}

/// A batch of `rows` transitions of obs 66 / act 14, 596 bytes each.
fn batch(rows: usize) -> capture_proto::replay::v1::TransitionBatch {
    let mut transitions = Transitions::with_capacity(OBS, ACT, rows);
    let (obs, action) = (vec![0.25f32; OBS], vec![0.5f32; ACT]);
    for _ in 0..rows {
        transitions
            .push(capture_replay::Transition {
                obs: &obs,
                action: &action,
                reward: 1.0,
                next_obs: &obs,
                terminated: false,
                truncated: false,
                extras: &[],
            })
            .expect("push");
    }
    transitions.to_proto()
}

/// Streams `batches` batches of `rows` rows to the replay at `address` on one insert stream
/// (no token) and returns the rows acknowledged.
async fn insert_batches(address: &str, batches: u64, rows: usize) -> u64 {
    let mut writer = RawReplayClient::new(channel(address).await);
    let requests = (0..batches).map(move |k| InsertRequest {
        sequence: k,
        batch: Some(batch(rows)),
    });
    let mut acks = writer
        .insert(tokio_stream::iter(requests))
        .await
        .expect("insert")
        .into_inner();
    let mut acknowledged = 0;
    while let Some(ack) = acks.message().await.expect("ack") {
        acknowledged += u64::from(ack.accepted);
    }
    acknowledged
}

/// 200 writers each stream 8 batches of 1024 rows (610 KB each, 976 MB offered in all) while
/// the rate limiter holds every insert after the first 1000 rows. Without a bound the server
/// held about 5.4 MiB per connection (1,096 MiB for 200); now the decoded batches waiting are
/// capped by `limits.max_pending_insert_bytes` (16 MiB here), the inserts beyond it are
/// refused with RESOURCE_EXHAUSTED, and the server answers `Info` throughout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn many_writers_with_batches_pending_stay_within_the_memory_budget() {
    const WRITERS: usize = 200;
    const BATCHES: usize = 8;
    const ROWS: usize = 1024;
    let dir = test_dir(
        "pending",
        &format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\ncapacity = 100000\n\
             [rate_limiter]\nmin_size_to_sample = 1000\nsamples_per_insert = 256.0\ntolerance = 1000.0\n\
             [auth]\nwrite_token = \"{WRITE_TOKEN}\"\n\
             [limits]\nmax_pending_insert_bytes = 16777216\n"
        ),
    );
    let (server, address) = start_replay(dir.path());
    tokio::time::sleep(Duration::from_millis(200)).await;
    let before = server.rss_kib();
    let payload = batch(ROWS);
    let mut writers = Vec::new();
    for writer in 0..WRITERS {
        let address = address.clone();
        let payload = payload.clone();
        writers.push(tokio::spawn(async move {
            let mut client = RawReplayClient::new(channel(&address).await)
                .max_encoding_message_size(16 << 20)
                .max_decoding_message_size(16 << 20);
            let requests = (0..BATCHES).map(move |k| InsertRequest {
                sequence: (writer * BATCHES + k) as u64,
                batch: Some(payload.clone()),
            });
            let outcome = client
                .insert(with_token(tokio_stream::iter(requests)))
                .await;
            // Hold the connection (and whatever the server keeps for it) open while the
            // server's memory is read.
            (client, outcome.map(|response| response.into_inner()))
        }));
    }
    let mut streams = Vec::new();
    for writer in writers {
        streams.push(writer.await.expect("writer task"));
    }
    // Let the server take in what the writers sent.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut refused = 0;
    let mut acknowledged = 0;
    for (_, outcome) in &mut streams {
        match outcome {
            Ok(acks) => loop {
                match tokio::time::timeout(Duration::from_millis(20), acks.message()).await {
                    Ok(Ok(Some(_))) => acknowledged += 1,
                    Ok(Err(status)) if status.code() == Code::ResourceExhausted => {
                        refused += 1;
                        break;
                    }
                    Ok(Err(status)) => panic!("unexpected status {status:?}"),
                    // Ended, or still waiting on the rate limiter.
                    Ok(Ok(None)) | Err(_) => break,
                }
            },
            Err(status) if status.code() == Code::ResourceExhausted => refused += 1,
            Err(status) => panic!("unexpected status {status:?}"),
        }
    }
    let during = server.rss_kib();
    let mut info = RawReplayClient::new(channel(&address).await);
    let info = info
        .info(with_token(InfoRequest {}))
        .await
        .expect("Info while held")
        .into_inner();
    let growth_mib = during.saturating_sub(before) as f64 / 1024.0;
    println!(
        "pending inserts: {WRITERS} writers x {BATCHES} batches of {ROWS} rows offered; \
         RSS {:.1} MiB before, {:.1} MiB held ({growth_mib:.1} MiB more); \
         {acknowledged} batches acknowledged, {refused} streams refused RESOURCE_EXHAUSTED, \
         table size {}",
        before as f64 / 1024.0,
        during as f64 / 1024.0,
        info.size
    );
    assert!(refused > 0, "the budget refused nothing");
    assert!(
        growth_mib < 300.0,
        "the server grew by {growth_mib:.1} MiB holding {WRITERS} writers"
    );
    drop(streams);
}

/// Reads whatever the server sends on a connection (its HTTP/2 SETTINGS) until the server
/// closes it (EOF or reset), returning how long that took, or `None` if it stayed open for
/// `limit`.
fn closed_within(mut stream: std::net::TcpStream, limit: Duration) -> Option<Duration> {
    let start = Instant::now();
    let mut buffer = [0u8; 256];
    loop {
        let left = limit.checked_sub(start.elapsed())?;
        stream
            .set_read_timeout(Some(left.max(Duration::from_millis(1))))
            .expect("read timeout");
        match stream.read(&mut buffer) {
            Ok(0) => return Some(start.elapsed()),
            Ok(_) => continue,
            Err(error)
                if matches!(
                    error.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return None;
            }
            Err(_) => return Some(start.elapsed()),
        }
    }
}

/// 160 idle TCP connections against a replay limited to 128 open files. Before, accept
/// failed with EMFILE in a tight loop (98 % of a core) and a legitimate `Info` timed out, and
/// a connection that never sent its HTTP/2 preface was held forever. Now the accept loop
/// waits between failed accepts, connections that send nothing are closed after the
/// handshake deadline (1 s here), and `Info` gets through.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_connections_cannot_exhaust_descriptors_or_spin_the_server() {
    const IDLE: usize = 160;
    let dir = test_dir(
        "descriptors",
        &format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\ncapacity = 1000\n\
             [rate_limiter]\nenabled = false\n\
             [limits]\nhandshake_timeout_s = 1.0\n"
        ),
    );
    let (server, address) = start_server_with_open_files(
        &[
            "replay",
            "--config",
            "replay.toml",
            "--listen",
            "127.0.0.1:0",
        ],
        dir.path(),
        128,
    );
    let idle: Vec<std::net::TcpStream> = (0..IDLE)
        .filter_map(|_| std::net::TcpStream::connect(&address).ok())
        .collect();
    assert!(idle.len() >= 128, "only {} connections opened", idle.len());
    // While the descriptors are exhausted, the server must not spin.
    let ticks_before = server.cpu_ticks();
    tokio::time::sleep(Duration::from_millis(800)).await;
    let cpu_share = (server.cpu_ticks() - ticks_before) as f64 / 100.0 / 0.8;
    // A legitimate client gets its answer once the idle connections time out.
    let start = Instant::now();
    let answered = loop {
        let attempt = async {
            let channel = Endpoint::from_shared(format!("http://{address}"))
                .expect("endpoint")
                .connect_timeout(Duration::from_secs(2))
                .timeout(Duration::from_secs(2))
                .connect()
                .await
                .ok()?;
            RawReplayClient::new(channel)
                .info(InfoRequest {})
                .await
                .ok()
        };
        if let Some(info) = attempt.await {
            break Some(info);
        }
        if start.elapsed() > Duration::from_secs(20) {
            break None;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let waited = start.elapsed();
    // Every idle connection is closed by the server, not held.
    let held_open = idle
        .into_iter()
        .filter(|stream| {
            closed_within(stream.try_clone().expect("clone"), Duration::from_secs(5)).is_none()
        })
        .count();
    println!(
        "descriptors: {IDLE} idle connections at a limit of 128 open files; server CPU {:.0} % \
         of a core while exhausted; Info answered after {:.1} s; {held_open} idle connections \
         still open 5 s later",
        cpu_share * 100.0,
        waited.as_secs_f64()
    );
    assert!(answered.is_some(), "Info was never answered");
    assert!(
        cpu_share < 0.5,
        "the server spun at {:.0} % of a core",
        cpu_share * 100.0
    );
    assert_eq!(
        held_open, 0,
        "idle connections were held past the handshake deadline"
    );
}

/// A connection that sends part of the HTTP/2 preface and stops (a half-open handshake) is
/// closed at the deadline; one more than `max_connections` is closed at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_open_handshakes_and_excess_connections_are_closed() {
    let dir = test_dir(
        "half-open",
        &format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\ncapacity = 1000\n\
             [rate_limiter]\nenabled = false\n\
             [limits]\nhandshake_timeout_s = 1.0\nmax_connections = 4\n"
        ),
    );
    let (_server, address) = start_replay(dir.path());
    let mut half_open = Vec::new();
    for _ in 0..4 {
        let mut stream = std::net::TcpStream::connect(&address).expect("connect");
        std::io::Write::write_all(&mut stream, b"PRI * HTTP/2.0\r\n").expect("write");
        half_open.push(stream);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let excess = std::net::TcpStream::connect(&address).expect("connect");
    let excess_closed = closed_within(excess, Duration::from_millis(900));
    assert!(
        excess_closed.is_some(),
        "a connection beyond max_connections stayed open"
    );
    for stream in half_open {
        let closed = closed_within(stream, Duration::from_secs(5));
        let closed = closed.expect("a half-open handshake was held past its deadline");
        assert!(
            closed < Duration::from_secs(3),
            "closed only after {closed:?}"
        );
    }
    // With the slots free again, a real client is served.
    let info = RawReplayClient::new(channel(&address).await)
        .info(InfoRequest {})
        .await;
    assert!(
        info.is_ok(),
        "Info after the half-open connections: {info:?}"
    );
}

/// An unauthenticated client publishing to the learner's parameters port: a 22-byte
/// non-safetensors blob at version 10¹², and a first chunk claiming 4 PiB. Before, the first
/// poisoned the weights and then stopped the learner, and the second aborted it. Now every
/// attempt is refused, the learner keeps serving its own weights and keeps training.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn publishing_to_the_learner_is_refused_and_it_keeps_training() {
    let dir = test_dir(
        "publish",
        &format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\ncapacity = 10000\n\
             [rate_limiter]\nmin_size_to_sample = 100\nsamples_per_insert = 16.0\ntolerance = 64000.0\n"
        ),
    );
    std::fs::write(
        dir.path().join("learner.toml"),
        format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\npublish_every = 5\n\
             [oac]\nhidden_sizes = [32, 32]\npolicy_lr = 0.0003\ncritic_lr = 0.0003\n\
             alpha_lr = 0.0003\ngamma = 0.99\ntau = 0.005\nbatch_size = 32\n\
             buffer_capacity = 10000\ninitial_alpha = 1.0\nbeta_ub = 4.66\ndelta = 23.53\n\
             warmup_steps = 0\nepisodes = 10\nlog_std_min = -20.0\nlog_std_max = 2.0\nseed = 0\n"
        ),
    )
    .expect("write learner.toml");
    let (_replay, replay_address) = start_replay(dir.path());
    let (mut learner, parameters) = start_server(
        &[
            "learner",
            "--config",
            "learner.toml",
            "--replay",
            &format!("http://{replay_address}"),
            "--listen",
            "127.0.0.1:0",
        ],
        dir.path(),
    );
    // Feed the replay so that the learner trains and publishes.
    insert_batches(&replay_address, 20, 64).await;
    let mut weights =
        ParametersClient::new(channel(&parameters).await).max_decoding_message_size(64 << 20);
    let first = served_version(&mut weights).await;
    let poison = WeightsChunk {
        version: 1_000_000_000_000,
        training_step: 1_000_000_000_000,
        chunk_index: 0,
        total_chunks: 1,
        total_bytes: 22,
        data: b"not a safetensors file".to_vec().into(),
        ..Default::default()
    };
    let huge = WeightsChunk {
        version: 2,
        chunk_index: 0,
        total_chunks: 1 << 20,
        total_bytes: 4 << 50,
        data: vec![0; 16].into(),
        ..Default::default()
    };
    for attempt in [poison, huge] {
        let refused = weights
            .publish_weights(tokio_stream::iter([attempt]))
            .await
            .expect_err("a publish to the learner was accepted");
        assert_eq!(refused.code(), Code::Unimplemented, "{refused:?}");
    }
    assert!(learner.alive(), "the learner died");
    // It keeps publishing its own weights, with versions that keep rising.
    let later = loop {
        let now = served_version(&mut weights).await;
        if now > first {
            break now;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert!(later < 1_000_000_000_000);
    assert!(learner.alive(), "the learner died");
}

/// The version the parameters server serves, waiting for the first.
async fn served_version(weights: &mut ParametersClient<Channel>) -> u64 {
    loop {
        match weights.get_weights(GetWeightsRequest::default()).await {
            Ok(response) => {
                let mut chunks = response.into_inner();
                let chunk = chunks
                    .message()
                    .await
                    .expect("a weights chunk")
                    .expect("at least one chunk");
                return chunk.version;
            }
            Err(status) if status.code() == Code::NotFound => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(status) => panic!("GetWeights: {status:?}"),
        }
    }
}

/// The durable mode: a replay with `[durability] mode = "log"` acknowledges an insert only
/// once it is synced, so `kill -9` right after the last acknowledgement loses none of them
/// (the default mode lost the 20k rows acknowledged since its last checkpoint). A torn write
/// appended to the log's end, as a crash in the middle of one leaves, is cut off at restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_durable_mode_loses_nothing_acknowledged_across_kill_9() {
    const BATCHES: u64 = 40;
    const ROWS: usize = 500;
    let dir = test_dir(
        "durable",
        &format!(
            "obs_dim = {OBS}\nact_dim = {ACT}\ncapacity = 100000\n\
             [rate_limiter]\nenabled = false\n\
             [durability]\nmode = \"log\"\ndir = \"log\"\nsegment_bytes = 4194304\n"
        ),
    );
    let (mut server, address) = start_replay(dir.path());
    let acknowledged = insert_batches(&address, BATCHES, ROWS).await;
    assert_eq!(acknowledged, BATCHES * ROWS as u64);
    server.0.kill().expect("kill -9");
    let _ = server.0.wait();
    // A torn record at the end, as a crash while writing leaves it.
    let log_dir = dir.path().join("log");
    let newest = std::fs::read_dir(&log_dir)
        .expect("log dir")
        .filter_map(|entry| entry.ok().map(|entry| entry.path()))
        .max()
        .expect("a segment");
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&newest)
        .expect("open segment");
    std::io::Write::write_all(&mut file, b"CRIL\x10\x00\x00\x00 torn").expect("tear");
    drop(file);
    let (_restarted, address) = start_replay(dir.path());
    let info = RawReplayClient::new(channel(&address).await)
        .info(InfoRequest {})
        .await
        .expect("Info after the restart")
        .into_inner();
    println!(
        "durable: {acknowledged} rows acknowledged before kill -9; {} restored ({} total inserted), \
         {} bytes of log",
        info.size,
        info.total_inserted,
        capture_replay::insert_log::log_bytes(&log_dir).expect("log bytes")
    );
    assert_eq!(info.size, acknowledged, "acknowledged rows were lost");
    assert_eq!(info.total_inserted, acknowledged);
}
