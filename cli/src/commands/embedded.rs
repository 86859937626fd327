//! The services of an embedded cluster, in this process on 127.0.0.1 ports the OS picks: the
//! replay server, the learner's parameters server (plaintext, no tokens) and the learner,
//! through the same service code the separate roles run. `capture train` and `capture bench
//! cluster` start them here and add their actors.

use anyhow::Context;
use capture_learner::{LearnerConfig, LearnerError, LearnerStatus, ParameterStore};
use capture_replay::config::ReplayConfig;
use capture_replay::error::ReplayError;
use std::future::Future;
use std::sync::Arc;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// Resolves once `signal` turns true, or its sender is gone.
pub(crate) fn stopped(signal: &watch::Receiver<bool>) -> impl Future<Output = ()> + Send + 'static {
    let mut signal = signal.clone();
    async move {
        let _ = signal.wait_for(|stop| *stop).await;
    }
}

/// The running services; [`Services::join`] waits for them after the shutdown signal.
#[derive(Debug)]
pub(crate) struct Services {
    /// `http://127.0.0.1:port` of the replay server.
    pub replay_address: String,
    /// `http://127.0.0.1:port` of the parameters server.
    pub parameters_address: String,
    /// The weights the learner publishes.
    pub store: Arc<ParameterStore>,
    pub learner_status: watch::Receiver<LearnerStatus>,
    replay_task: JoinHandle<Result<(), ReplayError>>,
    parameters_task: JoinHandle<Result<(), LearnerError>>,
    learner_task: JoinHandle<Result<(), LearnerError>>,
    /// Stops the replay and parameters servers once the learner has stopped.
    stop_servers: watch::Sender<bool>,
}

impl Services {
    /// Starts the replay server with `replay`, the parameters server and the learner with
    /// `learner` (its `replay` address is filled in). The learner stops when `shutdown` turns
    /// true; the two servers stay up until [`Services::join`] has seen it stop, so that the
    /// learner never loses its replay server mid-sample.
    pub(crate) async fn start(
        replay: ReplayConfig,
        learner: LearnerConfig,
        shutdown: &watch::Receiver<bool>,
    ) -> anyhow::Result<Self> {
        let (stop_servers, servers_stop) = watch::channel(false);
        let replay_listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let replay_address = format!("http://{}", replay_listener.local_addr()?);
        let replay_task = tokio::spawn(capture_replay::server::serve(
            replay_listener,
            replay,
            stopped(&servers_stop),
        ));
        let store = Arc::new(ParameterStore::new());
        let parameters_listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let parameters_address = format!("http://{}", parameters_listener.local_addr()?);
        let parameters_task = tokio::spawn(capture_learner::serve_parameters(
            parameters_listener,
            store.clone(),
            &Default::default(),
            None,
            &Default::default(),
            stopped(&servers_stop),
        )?);
        let learner = LearnerConfig {
            replay: replay_address.clone(),
            ..learner
        };
        let (learner_tx, learner_status) = watch::channel(LearnerStatus::default());
        let learner_task = tokio::spawn(capture_learner::run(
            learner,
            store.clone(),
            learner_tx,
            stopped(shutdown),
        ));
        Ok(Self {
            replay_address,
            parameters_address,
            store,
            learner_status,
            replay_task,
            parameters_task,
            learner_task,
            stop_servers,
        })
    }

    /// Waits for the learner to stop (it writes its final checkpoint), then stops the replay
    /// and parameters servers and waits for them; the first error wins.
    pub(crate) async fn join(self) -> anyhow::Result<()> {
        let learner = self.learner_task.await.context("learner task");
        let _ = self.stop_servers.send(true);
        learner??;
        self.replay_task.await.context("replay task")??;
        self.parameters_task.await.context("parameters task")??;
        Ok(())
    }
}
