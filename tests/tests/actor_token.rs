//! An actor whose replay token the server refuses stops with an error that says so, instead
//! of buffering locally and retrying forever as it does while the server is unreachable:
//! UNAUTHENTICATED (an unknown token) and PERMISSION_DENIED (a read-only token) are not
//! network faults.

use capture_actor::{ActorConfig, ActorError, ActorStatus};
use capture_planner::PlannerKind;
use capture_replay::config::{AuthConfig, ReplayConfig};
use capture_sim::task::{ACT_DIM, OBS_DIM};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_whose_replay_token_is_refused_stops_with_an_error() {
    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = move || {
        let mut rx = stop_rx.clone();
        async move {
            let _ = rx.wait_for(|stop| *stop).await;
        }
    };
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
    let replay_listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let replay_address = format!("http://{}", replay_listener.local_addr().expect("address"));
    let replay_task = tokio::spawn(capture_replay::server::serve(
        replay_listener,
        replay,
        stopped(),
    ));
    let store = Arc::new(capture_learner::ParameterStore::new());
    let parameters_listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let parameters_address = format!(
        "http://{}",
        parameters_listener.local_addr().expect("address")
    );
    let parameters_task = tokio::spawn(
        capture_learner::serve_parameters(
            parameters_listener,
            store,
            &Default::default(),
            None,
            &Default::default(),
            stopped(),
        )
        .expect("parameters server settings"),
    );

    for (token, code) in [
        ("wrong", tonic::Code::Unauthenticated),
        ("reader", tonic::Code::PermissionDenied),
    ] {
        let config = ActorConfig {
            replay: replay_address.clone(),
            parameters: parameters_address.clone(),
            replay_token: Some(token.into()),
            envs: 1,
            threads: 1,
            scenario: "fig11".into(),
            planner: PlannerKind::Analytic,
            // No step budget: only the refusal can end this actor.
            max_env_steps: None,
            ..ActorConfig::default()
        };
        let (status_tx, _status) = watch::channel(ActorStatus::default());
        let run = capture_actor::run(config, status_tx, std::future::pending::<()>());
        let error = tokio::time::timeout(Duration::from_secs(60), run)
            .await
            .expect("the actor stops on its own")
            .expect_err("a refused token is an error");
        match &error {
            ActorError::ReplayTokenRefused { code: got, .. } => assert_eq!(*got, code, "{error}"),
            other => panic!("expected ReplayTokenRefused, got {other}"),
        }
        assert!(error.to_string().contains("replay_token"), "{error}");
    }

    let _ = stop_tx.send(true);
    replay_task.await.expect("join").expect("replay");
    parameters_task.await.expect("join").expect("parameters");
}
