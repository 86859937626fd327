//! An actor whose replay token the server refuses stops with an error that says so, instead
//! of buffering locally and retrying forever as it does while the server is unreachable:
//! UNAUTHENTICATED (an unknown token) and PERMISSION_DENIED (a read-only token) are not
//! network faults.

use capture_actor::{ActorConfig, ActorError};
use capture_cluster::{Cluster, ClusterError, ClusterSpec, shutdown};
use capture_planner::PlannerKind;
use capture_replay::config::{AuthConfig, ReplayConfig};
use capture_sim::task::{ACT_DIM, OBS_DIM};
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_whose_replay_token_is_refused_stops_with_an_error() {
    let replay = ReplayConfig {
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        capacity: 10_000,
        auth: AuthConfig {
            write_token: Some("writer".into()),
            read_token: Some("reader".into()),
        },
        ..ReplayConfig::default()
    };
    // The servers in one cluster, each actor in a cluster of its own, as separate roles run.
    let servers = ClusterSpec::without_learning(replay, Vec::new());
    let (stop, shutdown) = shutdown::channel();
    let servers = Cluster::start(servers, &shutdown).await.expect("servers");

    for (token, code) in [
        ("wrong", tonic::Code::Unauthenticated),
        ("reader", tonic::Code::PermissionDenied),
    ] {
        let config = ActorConfig {
            replay: servers.replay_address().expect("replay").to_owned(),
            parameters: servers.parameters_address().expect("parameters").to_owned(),
            replay_token: Some(token.into()),
            envs: 1,
            threads: 1,
            scenario: "fig11".into(),
            planner: PlannerKind::Analytic,
            // No step budget: only the refusal can end this actor.
            max_env_steps: None,
            ..ActorConfig::default()
        };
        let spec = ClusterSpec {
            actors: vec![config],
            ..ClusterSpec::default()
        };
        let mut actor = Cluster::start(spec, &shutdown).await.expect("actor");
        let error = tokio::time::timeout(Duration::from_secs(60), actor.actors_finished())
            .await
            .expect("the actor stops on its own")
            .expect_err("a refused token is an error");
        match &error {
            ClusterError::Actor(ActorError::ReplayTokenRefused { code: got, .. }) => {
                assert_eq!(*got, code, "{error}")
            }
            other => panic!("expected ReplayTokenRefused, got {other}"),
        }
        assert!(error.to_string().contains("replay_token"), "{error}");
        actor.join().await.expect("nothing else failed");
    }

    stop.fire();
    servers.join().await.expect("the servers stop cleanly");
}
