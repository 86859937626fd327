//! Replay server, learner (with its parameters server) and an actor, in one process over real
//! gRPC on 127.0.0.1:0: the learner trains for a few hundred updates on transitions the actor
//! streams, and an evaluator fetches a weights version newer than the first. Once with each
//! backend, the learner's and the actor's alike; the candle learner's final checkpoint resumes
//! in the fused learner.

use capture_actor::ActorConfig;
use capture_agent::OacConfig;
use capture_cluster::{Cluster, ClusterSpec, shutdown};
use capture_learner::checkpoint;
use capture_learner::engine::Engine;
use capture_learner::{Backend, LearnerConfig};
use capture_replay::config::ReplayConfig;
use capture_sim::task::{ACT_DIM, OBS_DIM};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn learner_trains_on_streamed_transitions_and_publishes_weights() {
    trains_and_publishes(Backend::Fused, 300, false).await;
}

/// The stand-alone recipe's labels: every row the actor streams carries the scripted
/// controller's action in the replay's extras, and the learner's behaviour-cloning term sees
/// them (its error is measured on them, so it is positive only where labels arrived).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expert_labels_travel_with_the_transitions_to_the_learner() {
    trains_and_publishes(Backend::Fused, 200, true).await;
}

/// The candle backend (on the CPU in this build; on CUDA with the `cuda` feature and a GPU)
/// through the same services, in the learner and in the actor; candle's autograd is slower, so
/// fewer updates.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_candle_backend_trains_publishes_and_checkpoints() {
    let checkpoints = trains_and_publishes(Backend::Candle, 120, false).await;
    let dir = checkpoints.path();
    let counters = serde_json::from_slice::<checkpoint::Counters>(
        &std::fs::read(checkpoint::counters_path(dir)).expect("learner.json"),
    )
    .expect("counters");
    assert_eq!(counters.updates, 120);
    let dims = capture_agent::Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let mut candle =
        Engine::new(Backend::Candle, &OacConfig::oac_reference(), dims).expect("candle");
    let mut fused = Engine::new(Backend::Fused, &OacConfig::oac_reference(), dims).expect("fused");
    let fresh = fused.actor_bytes().expect("actor blob");
    for engine in [&mut candle, &mut fused] {
        assert_eq!(
            checkpoint::restore_engine(dir, engine).expect("restore"),
            Some(counters),
            "{:?}",
            engine.backend()
        );
    }
    let restored = fused.actor_bytes().expect("actor blob");
    assert_ne!(restored, fresh, "the trained weights were restored");
    assert_eq!(restored, candle.actor_bytes().expect("actor blob"));
}

/// Runs the services with the learner and the actor on `backend` for `updates` updates, with
/// the scripted controller's labels on every row where `expert_labels`; checks that the actor
/// acted with published weights; returns the learner's checkpoint folder.
async fn trains_and_publishes(
    backend: Backend,
    updates: u64,
    expert_labels: bool,
) -> tempfile::TempDir {
    let checkpoints = tempfile::tempdir().expect("tempdir");
    let mut oac = OacConfig::oac_reference();
    oac.warmup_steps = 512;
    oac.batch_size = 64;
    if expert_labels {
        oac.bc_weight = 10.0;
    }
    let dims = capture_agent::Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let mut replay = ReplayConfig {
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        extras_dim: if expert_labels {
            capture_agent::expert_extras_dim(dims) as u32
        } else {
            0
        },
        capacity: 50_000,
        ..ReplayConfig::default()
    };
    replay.rate_limiter.min_size_to_sample = 512;
    replay.rate_limiter.samples_per_insert = 16.0;
    replay.rate_limiter.tolerance = 64_000.0;

    let learner_config = LearnerConfig {
        oac: oac.clone(),
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
        publish_every: 50,
        max_updates: Some(updates),
        backend,
        checkpoint_dir: Some(checkpoints.path().to_owned()),
        expert_labels,
        ..LearnerConfig::default()
    };
    let actor_config = ActorConfig {
        envs: 2,
        threads: 1,
        scenario: "fig11".into(),
        oac,
        insert_batch: 128,
        expert_labels,
        backend,
        ..ActorConfig::default()
    };
    let (stop, shutdown) = shutdown::channel();
    let mut cluster = Cluster::start(
        ClusterSpec::in_process(replay, learner_config, vec![actor_config]),
        &shutdown,
    )
    .await
    .expect("cluster");
    let parameters_address = cluster.parameters_address().expect("parameters").to_owned();
    let mut learner_status = cluster.learner_status().expect("learner").clone();
    let actor_status = cluster.actor_status()[0].clone();

    // The learner stops by itself after `updates` updates; wait for that, not for time.
    cluster.learner_finished().await.expect("learner ran");
    let status = learner_status.borrow_and_update().clone();
    assert!(status.updates >= updates, "{status:?}");
    let metrics = status.last.expect("metrics");
    assert!(
        metrics.critic_loss.is_finite()
            && metrics.policy_loss.is_finite()
            && metrics.alpha.is_finite()
    );
    if expert_labels {
        assert!(
            metrics.bc_error.is_finite() && metrics.bc_error > 0.0,
            "labels reached the learner: {metrics:?}"
        );
    } else {
        assert_eq!(metrics.bc_error, 0.0, "no labels, no error: {metrics:?}");
    }

    let source = capture_actor::weights::WeightsSource::new(&parameters_address, None, None)
        .expect("weights source");
    let weights = capture_actor::weights::fetch(&source, Some(1))
        .await
        .expect("fetch")
        .expect("a version newer than 1");
    assert!(weights.version > 1, "version {}", weights.version);
    assert!(weights.training_step >= 50);
    eprintln!("weights blob {} bytes", weights.blob.len());
    let actor = capture_agent::Actor::from_bytes(
        weights.blob.to_vec(),
        &OacConfig::oac_reference(),
        capture_agent::Dims {
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
        },
        &capture_agent::device::default_device().expect("device"),
        0,
    )
    .expect("the published blob holds the policy and both critics");
    assert!(actor.deterministic(&vec![0.0; OBS_DIM]).expect("act").len() == ACT_DIM);

    // The actor picks up published weights as it steps; give it a little while past the
    // learner's end to do so, then check that its policy, on `backend`, acted.
    let mut actor_status = actor_status;
    let acted = tokio::time::timeout(
        std::time::Duration::from_secs(60),
        actor_status.wait_for(|s| s.weights_version >= 1),
    )
    .await
    .map(|waited| waited.is_ok());
    let last = actor_status.borrow().clone();
    assert!(
        matches!(acted, Ok(true)),
        "the actor never acted with published weights: {last:?}"
    );
    stop.fire();
    cluster.join().await.expect("the cluster stops cleanly");
    checkpoints
}
