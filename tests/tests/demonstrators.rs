//! An actor with a demonstrator environment (`ActorConfig::demonstrators`), streaming to a real
//! replay server on 127.0.0.1:0: the scripted controller captures the Fig. 11 satellite in its
//! environment while the other acts randomly, every transition of both reaches the replay, and
//! the demonstrator's episodes are counted apart from the policy's. With labels, the rows'
//! label weights follow `ActorConfig::label_rows`.

use capture_actor::config::LabelRows;
use capture_actor::{ActorConfig, ActorError, ActorStatus};
use capture_cluster::{Cluster, ClusterSpec, shutdown};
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
    let spec = ClusterSpec::without_learning(replay, vec![config.clone()]);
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

/// Streams `steps_per_env` decisions of one demonstrator and one randomly acting environment
/// with the scripted controller's labels, and returns every row in the replay as (action,
/// label, weights).
async fn labelled_rows(
    label_rows: LabelRows,
    steps_per_env: u64,
) -> Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> {
    let dims = capture_agent::Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    // Sampling starts once the actor is done (it holds 2 · steps_per_env rows).
    let replay = capture_tests::test_replay(capture_agent::expert_extras_dim(dims));
    let config = ActorConfig {
        envs: 2,
        threads: 1,
        demonstrators: 1,
        expert_labels: true,
        label_rows,
        scenario: "fig11".into(),
        planner: PlannerKind::Analytic,
        max_env_steps: Some(2 * steps_per_env),
        ..ActorConfig::default()
    };
    let (cluster, stop, mut client) =
        capture_tests::actors_into_replay(replay.clone(), vec![config]).await;
    // Uniform draws with replacement: 4,000 of 400 rows see nearly all of them.
    let mut rows = Vec::new();
    for _ in 0..4 {
        let batch = capture_tests::sample_transitions(&mut client, &replay, 1_000).await;
        let extras = batch.extras_dim;
        for i in 0..batch.count() {
            let row = &batch.extras[i * extras..(i + 1) * extras];
            rows.push((
                batch.action[i * ACT_DIM..(i + 1) * ACT_DIM].to_vec(),
                row[..ACT_DIM].to_vec(),
                row[ACT_DIM..].to_vec(),
            ));
        }
    }
    stop.fire();
    cluster.join().await.expect("the cluster stops cleanly");
    rows
}

/// `label_rows = expert`: the demonstrator's rows (its action is its label) keep their label
/// weights, and the randomly acting environment's rows weigh 0; `all` weighs both.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expert_label_rows_weigh_only_what_the_scripted_controller_did() {
    let steps_per_env = 200;
    for label_rows in [LabelRows::Expert, LabelRows::All] {
        let rows = labelled_rows(label_rows, steps_per_env).await;
        let (mut expert, mut policy) = (0, 0);
        for (action, label, weights) in &rows {
            let weighed = weights.iter().any(|&w| w > 0.0);
            if action == label {
                expert += 1;
                assert!(weighed, "{label_rows:?}: a demonstrator row without weight");
            } else {
                policy += 1;
                assert_eq!(
                    weighed,
                    label_rows == LabelRows::All,
                    "{label_rows:?}: a policy row's weights {weights:?}"
                );
            }
        }
        assert!(
            expert > 1_000 && policy > 1_000,
            "{label_rows:?}: both kinds drawn ({expert} expert, {policy} policy rows)"
        );
    }
}

/// `label_rows = expert` without labels is a config error before anything runs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expert_label_rows_need_labels() {
    let (status_tx, _status) = watch::channel(ActorStatus::default());
    let error = capture_actor::run(
        ActorConfig {
            label_rows: LabelRows::Expert,
            expert_labels: false,
            ..ActorConfig::default()
        },
        status_tx,
        std::future::pending::<()>(),
    )
    .await
    .expect_err("expert rows without labels");
    assert!(
        matches!(&error, ActorError::Config(message) if message.contains("expert_labels")),
        "{error}"
    );
}
