//! An actor with a demonstrator environment (`ActorConfig::demonstrators`), streaming to a real
//! replay server on 127.0.0.1:0: the scripted controller captures the Fig. 11 satellite in its
//! environment while the other acts randomly, every transition of both reaches the replay, and
//! the demonstrator's episodes are counted apart from the policy's.

use capture_actor::{ActorConfig, ActorError, ActorStatus};
use capture_cluster::{Cluster, ClusterSpec, LearnerRole, ReplayRole, shutdown};
use capture_learner::LearnerConfig;
use capture_planner::PlannerKind;
use capture_replay::config::ReplayConfig;
use capture_sim::task::{ACT_DIM, OBS_DIM};
use tokio::sync::watch;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_demonstrator_environment_captures_and_streams_beside_the_policy() {
    let replay = ReplayConfig {
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        capacity: 10_000,
        ..ReplayConfig::default()
    };
    let steps_per_env = 300u64;
    let config = ActorConfig {
        envs: 2,
        threads: 1,
        demonstrators: 1,
        scenario: "fig11".into(),
        planner: PlannerKind::Analytic,
        max_env_steps: Some(2 * steps_per_env),
        ..ActorConfig::default()
    };
    // A parameters server with no weights (no learner): the policy environment acts randomly
    // throughout.
    let spec = ClusterSpec {
        replay: Some(ReplayRole {
            config: replay,
            listen: "127.0.0.1:0".into(),
        }),
        learner: Some(LearnerRole {
            config: LearnerConfig::default(),
            listen: "127.0.0.1:0".into(),
            learn: false,
        }),
        actors: vec![config.clone()],
    };
    let (stop, shutdown) = shutdown::channel();
    let mut cluster = Cluster::start(spec, &shutdown).await.expect("cluster");
    cluster.actors_finished().await.expect("actor");
    let (replay_address, parameters_address) = (
        cluster.replay_address().expect("replay").to_owned(),
        cluster.parameters_address().expect("parameters").to_owned(),
    );
    let status = &cluster.actor_status()[0];
    let status = status.borrow().clone();
    assert_eq!(status.env_steps, 2 * steps_per_env);
    // The scripted controller captures fig11 in about 13 s (264 steps); the default task ends
    // the episode there, and the environment starts the next.
    assert!(
        status.demonstration_ends.success >= 1,
        "demonstrator: {:?}",
        status.demonstration_ends
    );
    assert_eq!(
        status.demonstration_ends.captured,
        status.demonstration_ends.success
    );
    let policy_ended: u64 = [
        status.ends.success,
        status.ends.arm_contact,
        status.ends.palm_contact,
        status.ends.finger_contact,
        status.ends.target_lost,
        status.ends.diverged,
        status.ends.time_limit,
    ]
    .iter()
    .sum();
    assert_eq!(
        policy_ended, status.episodes,
        "policy episodes counted apart"
    );

    // Every transition of both environments is in the replay.
    let mut client = capture_replay::client::ReplayClient::connect(
        capture_replay::client::ClientConfig::new(replay_address.clone()),
    )
    .await
    .expect("connect");
    let info = client.info().await.expect("info");
    assert_eq!(info.size, 2 * steps_per_env, "{info:?}");

    // More demonstrators than environments is a config error, before anything runs.
    let (status_tx, _status) = watch::channel(ActorStatus::default());
    let error = capture_actor::run(
        ActorConfig {
            demonstrators: 3,
            replay: replay_address,
            parameters: parameters_address,
            ..config
        },
        status_tx,
        std::future::pending::<()>(),
    )
    .await
    .expect_err("3 demonstrators of 2 envs");
    assert!(matches!(error, ActorError::Config(_)), "{error}");

    stop.fire();
    cluster.join().await.expect("the cluster stops cleanly");
}
