//! The learner's weights, as an outside client and a crash see them, over real gRPC on
//! 127.0.0.1:0: nobody but the learner publishes them (its parameters server takes no
//! `PublishWeights`, whatever the token, the claimed size or the blob), a refused attempt
//! neither changes the served weights nor stops the learner, and a learner restarted from its
//! checkpoint after a crash never reissues a version. Reflection answers v1alpha clients.

use bytes::Bytes;
use capture_agent::OacConfig;
use capture_learner::{LearnerConfig, LearnerError, LearnerStatus, ParameterStore};
use capture_proto::learner::v1::WeightsChunk;
use capture_proto::learner::v1::parameters_client::ParametersClient;
use capture_replay::config::{AuthConfig, RateLimiterConfig, ReplayConfig};
use capture_replay::parameters::{WeightsVersion, check_safetensors, chunks};
use capture_replay::{ReplayError, Table, Transition, Transitions};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;
use tonic::transport::Channel;
use tonic::{Code, Request};

const OBS_DIM: usize = 3;
const ACT_DIM: usize = 2;
const WITHIN: Duration = Duration::from_secs(60);

/// A running server and what stops it.
struct Running<T> {
    address: String,
    stop: oneshot::Sender<()>,
    task: JoinHandle<T>,
}

impl<T> Running<T> {
    async fn stop(self) -> T {
        let _ = self.stop.send(());
        self.task.await.expect("server task")
    }
}

/// A replay server holding 1000 transitions of obs 3 / act 2, rate limiter off.
async fn replay() -> Running<Result<(), ReplayError>> {
    let config = ReplayConfig {
        capacity: 1000,
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        max_batch: 256,
        rate_limiter: RateLimiterConfig {
            enabled: false,
            min_size_to_sample: 1,
            ..RateLimiterConfig::default()
        },
        ..ReplayConfig::default()
    };
    let table = Arc::new(Table::new(config).expect("replay config"));
    let mut transitions = Transitions::with_capacity(OBS_DIM, ACT_DIM, 1000);
    for row in 0..1000 {
        let value = row as f32 / 1000.0;
        transitions
            .push(Transition {
                obs: &[value; OBS_DIM],
                action: &[-value; ACT_DIM],
                reward: value,
                next_obs: &[value + 0.001; OBS_DIM],
                terminated: row % 50 == 49,
                truncated: false,
                extras: &[],
            })
            .expect("a transition");
    }
    table.insert(&transitions).await.expect("preload");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let address = format!("http://{}", listener.local_addr().expect("address"));
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(capture_replay::server::serve_table(
        listener,
        table,
        None,
        async move {
            let _ = stopped.await;
        },
    ));
    Running {
        address,
        stop,
        task,
    }
}

/// The learner's parameters server over `store`, with `auth`.
async fn parameters_server(
    store: Arc<ParameterStore>,
    auth: &AuthConfig,
) -> Running<Result<(), LearnerError>> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let address = format!("http://{}", listener.local_addr().expect("address"));
    let (stop, stopped) = oneshot::channel::<()>();
    let serving = capture_learner::serve_parameters(
        listener,
        store,
        auth,
        None,
        &Default::default(),
        async move {
            let _ = stopped.await;
        },
    )
    .expect("parameters server settings");
    Running {
        address,
        stop,
        task: tokio::spawn(serving),
    }
}

/// A small fast learner on `replay`, publishing after every update.
fn learner_config(replay: &str, dir: &Path, max_updates: Option<u64>) -> LearnerConfig {
    LearnerConfig {
        replay: replay.to_string(),
        oac: OacConfig {
            hidden_sizes: [32, 24],
            batch_size: 16,
            seed: 3,
            ..OacConfig::oac_reference()
        },
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
        publish_every: 1,
        checkpoint_dir: Some(dir.to_path_buf()),
        checkpoint_every: 1_000_000,
        max_updates,
        ..LearnerConfig::default()
    }
}

/// A learner run over `store`: its task and what stops it.
struct Learner {
    stop: watch::Sender<bool>,
    task: JoinHandle<Result<(), LearnerError>>,
}

impl Learner {
    fn start(config: LearnerConfig, store: Arc<ParameterStore>) -> Self {
        let (stop, stopped) = watch::channel(false);
        let (status, _) = watch::channel(LearnerStatus::default());
        let task = tokio::spawn(capture_learner::run(config, store, status, async move {
            let mut stopped = stopped;
            let _ = stopped.wait_for(|stop| *stop).await;
        }));
        Self { stop, task }
    }

    /// Waits for the learner to end on its own (`max_updates`) or, when `stop`, stops it.
    async fn finish(self, stop: bool) {
        if stop {
            self.stop.send_replace(true);
        }
        tokio::time::timeout(WITHIN, self.task)
            .await
            .expect("the learner ends within 60 s")
            .expect("learner task")
            .expect("the learner ends cleanly");
    }
}

/// Waits until `store` serves a version of at least `version`; returns the version it serves.
async fn version_at_least(store: &ParameterStore, version: u64) -> Arc<WeightsVersion> {
    let mut published = store.subscribe();
    tokio::time::timeout(
        WITHIN,
        published.wait_for(|latest| latest.as_ref().is_some_and(|w| w.version >= version)),
    )
    .await
    .unwrap_or_else(|_| panic!("no version {version} within 60 s"))
    .expect("store alive")
    .clone()
    .expect("a version")
}

/// The counters of the checkpoint in `dir`.
fn checkpointed(dir: &Path) -> capture_learner::checkpoint::Counters {
    let text =
        std::fs::read(capture_learner::checkpoint::counters_path(dir)).expect("learner.json");
    serde_json::from_slice(&text).expect("counters")
}

async fn client(address: &str) -> ParametersClient<Channel> {
    ParametersClient::connect(address.to_string())
        .await
        .expect("connect")
}

/// Publishes `chunks`, with `token` when given; the refusal's status.
async fn publish(address: &str, chunks: Vec<WeightsChunk>, token: Option<&str>) -> tonic::Status {
    let mut request = Request::new(tokio_stream::iter(chunks));
    if let Some(token) = token {
        let header = format!("Bearer {token}").parse().expect("ascii token");
        request.metadata_mut().insert("authorization", header);
    }
    client(address)
        .await
        .publish_weights(request)
        .await
        .expect_err("the learner's parameters server took published weights")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unauthenticated_publish_is_refused_and_the_learner_keeps_training_and_publishing() {
    let replay = replay().await;
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Arc::new(ParameterStore::new());
    // No `[parameters_auth]`, as deploy/compose.yaml ran it when this was found.
    let server = parameters_server(store.clone(), &AuthConfig::default()).await;
    let learner = Learner::start(
        learner_config(&replay.address, dir.path(), None),
        store.clone(),
    );
    let before = version_at_least(&store, 3).await;

    // A version of 10^12 with a 22-byte blob that is not safetensors, and a first chunk
    // claiming 4 PiB: both answered UNIMPLEMENTED before anything is read or allocated.
    let poison = WeightsVersion::new(
        1_000_000_000_000,
        0,
        Bytes::from_static(b"22 bytes, not weights!"),
    );
    let huge = WeightsChunk {
        version: 1_000_000_000_001,
        training_step: 0,
        chunk_index: 0,
        total_chunks: 1,
        total_bytes: 4 << 50,
        sha256: Bytes::from(vec![0; 32]),
        data: Bytes::from_static(b"tiny"),
    };
    for attempt in [chunks(&poison), vec![huge]] {
        let status = publish(&server.address, attempt, None).await;
        assert_eq!(status.code(), Code::Unimplemented, "{status:?}");
        assert!(status.message().contains("only publisher"), "{status:?}");
    }

    // What is served is still the learner's: its own versions, safetensors, and it goes on.
    let source = capture_actor::weights::WeightsSource::new(&server.address, None, None)
        .expect("weights source");
    let served = capture_actor::weights::fetch(&source, None)
        .await
        .expect("fetch")
        .expect("a version");
    assert!(
        served.version >= before.version && served.version < 1_000_000,
        "{}",
        served.version
    );
    check_safetensors(&served.blob).expect("the served blob is safetensors");
    let later = version_at_least(&store, served.version + 3).await;
    assert!(later.training_step > before.training_step);

    // It stops cleanly when told to, and writes its final checkpoint.
    learner.finish(true).await;
    let saved = checkpointed(dir.path());
    assert!(saved.version >= later.version, "{saved:?}");
    assert!(saved.updates >= later.training_step, "{saved:?}");
    server
        .stop()
        .await
        .expect("parameters server stopped cleanly");
    replay.stop().await.expect("replay stopped cleanly");
}

#[tokio::test]
async fn the_write_token_does_not_make_the_learner_take_published_weights() {
    let store = Arc::new(ParameterStore::new());
    let blob = Bytes::from_static(b"not even safetensors");
    store
        .publish(WeightsVersion::new(7, 70, blob.clone()))
        .expect("publish in process");
    let auth = AuthConfig {
        write_token: Some("publisher".into()),
        read_token: Some("reader".into()),
    };
    let server = parameters_server(store.clone(), &auth).await;
    let attempt = WeightsVersion::new(8, 80, Bytes::from_static(b"other"));
    let status = publish(&server.address, chunks(&attempt), Some("publisher")).await;
    assert_eq!(status.code(), Code::Unimplemented, "{status:?}");
    // Without a token the interceptor answers first.
    let status = publish(&server.address, chunks(&attempt), None).await;
    assert_eq!(status.code(), Code::Unauthenticated, "{status:?}");
    let latest = store.latest().expect("a version");
    assert_eq!((latest.version, latest.blob.clone()), (7, blob));
    server
        .stop()
        .await
        .expect("parameters server stopped cleanly");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn versions_after_a_crash_and_a_restart_are_above_every_earlier_version() {
    let replay = replay().await;
    let dir = tempfile::tempdir().expect("tempdir");

    // A first run checkpoints at update 4 (versions 1 to 5) and stops cleanly.
    let store = Arc::new(ParameterStore::new());
    Learner::start(
        learner_config(&replay.address, dir.path(), Some(4)),
        store.clone(),
    )
    .finish(false)
    .await;
    let checkpoint = checkpointed(dir.path());
    assert_eq!((checkpoint.updates, checkpoint.version), (4, 5));

    // The second run resumes there and publishes past its checkpoint; it writes no other
    // checkpoint until it stops. Its files are copied while it runs: what a crash (kill -9,
    // a lost node) would leave on disk. Every version it published before the copy is
    // known to have been published before the crash.
    let store = Arc::new(ParameterStore::new());
    let second = Learner::start(
        learner_config(&replay.address, dir.path(), None),
        store.clone(),
    );
    version_at_least(&store, checkpoint.version + 5).await;
    let before_crash = store.latest().expect("a version").version;
    let crashed = tempfile::tempdir().expect("tempdir");
    for entry in std::fs::read_dir(dir.path()).expect("checkpoint folder") {
        let path = entry.expect("entry").path();
        let name = path.file_name().expect("file name");
        std::fs::copy(&path, crashed.path().join(name)).expect("copy");
    }
    assert_eq!(
        checkpointed(crashed.path()),
        checkpoint,
        "no checkpoint after the first"
    );
    second.finish(true).await;
    let stopped = checkpointed(dir.path());

    // Restarted from what the crash left: back at update 4, but no version is reissued.
    let store = Arc::new(ParameterStore::new());
    Learner::start(
        learner_config(&replay.address, crashed.path(), Some(checkpoint.updates)),
        store.clone(),
    )
    .finish(false)
    .await;
    let restarted = store.latest().expect("a version");
    assert_eq!(restarted.training_step, checkpoint.updates);
    assert!(
        restarted.version > before_crash,
        "version {} reissued: {before_crash} was published before the crash",
        restarted.version
    );

    // A clean stop gives back the versions it reserved: its restart continues right above it.
    let store = Arc::new(ParameterStore::new());
    Learner::start(
        learner_config(&replay.address, dir.path(), Some(stopped.updates)),
        store.clone(),
    )
    .finish(false)
    .await;
    let resumed = store.latest().expect("a version");
    assert_eq!(resumed.version, stopped.version + 1);
    replay.stop().await.expect("replay stopped cleanly");
}

#[tokio::test]
async fn the_learner_lists_its_services_to_a_v1alpha_reflection_client() {
    use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1alpha::{ServerReflectionRequest, ServiceResponse};

    let server = parameters_server(Arc::new(ParameterStore::new()), &AuthConfig::default()).await;
    let channel = Channel::from_shared(server.address.clone())
        .expect("address")
        .connect()
        .await
        .expect("connect");
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let response = ServerReflectionClient::new(channel)
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .expect("v1alpha reflection is served")
        .into_inner()
        .message()
        .await
        .expect("a response")
        .expect("a response");
    let Some(MessageResponse::ListServicesResponse(list)) = response.message_response else {
        panic!("not a service list: {response:?}");
    };
    let mut names: Vec<String> = list
        .service
        .into_iter()
        .map(|ServiceResponse { name }| name)
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "capture.learner.v1.Parameters",
            "grpc.health.v1.Health",
            "grpc.reflection.v1.ServerReflection",
            "grpc.reflection.v1alpha.ServerReflection",
        ]
    );
    server
        .stop()
        .await
        .expect("parameters server stopped cleanly");
}

/// The tensors of a safetensors blob, as f32 vectors by name.
fn tensors(blob: &[u8]) -> std::collections::BTreeMap<String, Vec<f32>> {
    capture_agent::weights::from_safetensors(blob, &candle_core::Device::Cpu)
        .expect("a blob")
        .into_iter()
        .map(|(name, t)| {
            let values = t
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .expect("f32");
            (name, values)
        })
        .collect()
}

/// Given initial weights (`capture train --init-from`, e.g. a behaviour-cloned policy), the
/// learner starts from them instead of drawing its own: its first published version holds
/// exactly their policy and critics. A file that is not a learner blob of its shape stops it
/// with an error naming the file.
#[tokio::test]
async fn a_learner_given_initial_weights_starts_from_them() {
    let replay = replay().await;
    let dir = tempfile::tempdir().expect("tempdir");
    let config = learner_config(&replay.address, &dir.path().join("checkpoints"), Some(0));
    let other = capture_agent::Learner::new(
        &OacConfig {
            seed: 99,
            ..config.oac.clone()
        },
        capture_agent::Dims {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
        },
        &candle_core::Device::Cpu,
    )
    .expect("a learner");
    let initial = dir.path().join("initial.safetensors");
    other.save(&initial).expect("saved");

    let store = Arc::new(ParameterStore::new());
    Learner::start(
        LearnerConfig {
            initial_weights: Some(initial.clone()),
            ..config.clone()
        },
        store.clone(),
    )
    .finish(false)
    .await;
    let published = store.latest().expect("a version");
    let expected = tensors(&other.actor_bytes().expect("actor blob"));
    assert_eq!(tensors(&published.blob), expected);
    // Without them, the learner draws its own (seed 3), which differ.
    let fresh_store = Arc::new(ParameterStore::new());
    Learner::start(
        learner_config(&replay.address, &dir.path().join("fresh"), Some(0)),
        fresh_store.clone(),
    )
    .finish(false)
    .await;
    assert_ne!(
        tensors(&fresh_store.latest().expect("a version").blob),
        expected
    );

    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, b"not weights").expect("write");
    let (_stop, stopped) = watch::channel(false);
    let (status, _) = watch::channel(LearnerStatus::default());
    let result = tokio::time::timeout(
        WITHIN,
        capture_learner::run(
            LearnerConfig {
                initial_weights: Some(bad.clone()),
                checkpoint_dir: Some(dir.path().join("bad-run")),
                ..config
            },
            Arc::new(ParameterStore::new()),
            status,
            async move {
                let mut stopped = stopped;
                let _ = stopped.wait_for(|stop| *stop).await;
            },
        ),
    )
    .await
    .expect("ends within 60 s");
    let error = result.expect_err("not a blob");
    assert!(error.to_string().contains("bad.safetensors"), "{error}");
    replay.stop().await.expect("replay stopped cleanly");
}
