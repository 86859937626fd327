//! Starting and stopping a cluster's servers: a bad listen address is a clear error before
//! anything runs, and a server role alone stays up until its shutdown fires.

use capture_cluster::{Cluster, ClusterError, ClusterSpec, LearnerRole, ReplayRole, shutdown};
use capture_learner::LearnerConfig;
use capture_replay::config::ReplayConfig;
use std::time::Duration;

fn replay_role(listen: &str) -> ReplayRole {
    ReplayRole {
        config: ReplayConfig::default(),
        listen: listen.into(),
    }
}

#[tokio::test]
async fn a_bad_listen_address_is_a_clear_error() {
    let (_stop, shutdown) = shutdown::channel();
    let spec = ClusterSpec {
        replay: Some(replay_role("not-an-address")),
        ..ClusterSpec::default()
    };
    let error = Cluster::start(spec, &shutdown)
        .await
        .expect_err("no such address");
    assert!(
        matches!(&error, ClusterError::Listen { address, .. } if address == "not-an-address"),
        "{error}"
    );
}

#[tokio::test]
async fn servers_alone_stay_up_until_the_shutdown_fires() {
    let (stop, shutdown) = shutdown::channel();
    let spec = ClusterSpec {
        replay: Some(replay_role("127.0.0.1:0")),
        learner: Some(LearnerRole {
            config: LearnerConfig::default(),
            listen: "127.0.0.1:0".into(),
            learn: false,
        }),
        actors: Vec::new(),
    };
    let cluster = Cluster::start(spec, &shutdown).await.expect("servers");
    let replay = cluster.replay_address().expect("replay here").to_owned();
    assert!(replay.starts_with("http://127.0.0.1:"), "{replay}");
    assert!(cluster.parameters_address().is_some() && cluster.store().is_some());
    assert!(
        cluster.learner_status().is_none(),
        "no learner was asked for"
    );
    let mut joining = tokio::spawn(cluster.join());
    assert!(
        tokio::time::timeout(Duration::from_millis(300), &mut joining)
            .await
            .is_err(),
        "the servers stopped before the shutdown fired"
    );
    // The replay server answers meanwhile.
    let mut client = capture_replay::client::ReplayClient::connect(
        capture_replay::client::ClientConfig::new(replay),
    )
    .await
    .expect("connect");
    assert_eq!(client.info().await.expect("info").size, 0);
    stop.fire();
    tokio::time::timeout(Duration::from_secs(10), joining)
        .await
        .expect("the servers stop once the shutdown fires")
        .expect("join task")
        .expect("clean stop");
}
