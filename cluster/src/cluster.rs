//! Starting, wiring and stopping the roles of a [`ClusterSpec`].

use crate::error::ClusterError;
use crate::shutdown::{self, Shutdown, ShutdownTrigger};
use crate::spec::ClusterSpec;
use capture_actor::{ActorError, ActorStatus};
use capture_learner::{LearnerError, LearnerStatus, ParameterStore};
use capture_replay::error::ReplayError;
use std::sync::Arc;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tracing::debug;

/// The running roles. Drop it only after [`Cluster::join`]: dropping it detaches the tasks.
#[derive(Debug)]
pub struct Cluster {
    replay_address: Option<String>,
    parameters_address: Option<String>,
    store: Option<Arc<ParameterStore>>,
    learner_status: Option<watch::Receiver<LearnerStatus>>,
    actor_status: Vec<watch::Receiver<ActorStatus>>,
    replay_task: Option<JoinHandle<Result<(), ReplayError>>>,
    parameters_task: Option<JoinHandle<Result<(), LearnerError>>>,
    learner_task: Option<JoinHandle<Result<(), LearnerError>>>,
    /// Whether a learner runs (or ran) here.
    learner_ran: bool,
    actor_tasks: Vec<Option<JoinHandle<Result<(), ActorError>>>>,
    /// Fired once the workers have stopped: the servers stop then.
    stop_servers: ShutdownTrigger,
    shutdown: Shutdown,
}

async fn bind(address: &str) -> Result<TcpListener, ClusterError> {
    TcpListener::bind(address)
        .await
        .map_err(|source| ClusterError::Listen {
            address: address.into(),
            source,
        })
}

fn url(listener: &TcpListener, tls: bool, address: &str) -> Result<String, ClusterError> {
    let local = listener
        .local_addr()
        .map_err(|source| ClusterError::Listen {
            address: address.into(),
            source,
        })?;
    Ok(format!("{}://{local}", if tls { "https" } else { "http" }))
}

async fn joined<E>(
    role: &'static str,
    task: &mut JoinHandle<Result<(), E>>,
) -> Result<(), ClusterError>
where
    ClusterError: From<E>,
{
    match task.await {
        Ok(result) => result.map_err(ClusterError::from),
        Err(error) => Err(ClusterError::Task {
            role,
            message: error.to_string(),
        }),
    }
}

impl Cluster {
    /// Binds every server the spec runs here, then starts the roles. The learner and the actors
    /// stop when `shutdown` fires (or an actor when its step budget runs out); the servers
    /// stay up until [`Cluster::join`] has seen the workers stop. A bad listen address, TLS
    /// file or token fails here, before any role starts working.
    pub async fn start(spec: ClusterSpec, shutdown: &Shutdown) -> Result<Self, ClusterError> {
        let (stop_servers, servers_stop) = shutdown::channel();
        let ClusterSpec {
            replay,
            learner,
            actors,
        } = spec;

        let mut replay_address = None;
        let mut replay_task = None;
        if let Some(role) = replay {
            let listener = bind(&role.listen).await?;
            let address = url(&listener, role.config.tls.is_some(), &role.listen)?;
            debug!(%address, "replay server starts");
            replay_address = Some(address);
            replay_task = Some(tokio::spawn(capture_replay::server::serve(
                listener,
                role.config,
                servers_stop.wait(),
            )));
        }

        let (mut parameters_address, mut parameters_task) = (None, None);
        let (mut store, mut learner_status, mut learner_task) = (None, None, None);
        if let Some(role) = learner {
            let mut config = role.config;
            if let Some(address) = &replay_address {
                config.replay = address.clone();
            }
            let listener = bind(&role.listen).await?;
            let address = url(&listener, config.parameters_tls.is_some(), &role.listen)?;
            let weights = Arc::new(ParameterStore::new());
            let serving = capture_learner::serve_parameters(
                listener,
                weights.clone(),
                &config.parameters_auth,
                config.parameters_tls.as_ref(),
                &config.parameters_limits,
                servers_stop.wait(),
            )?;
            debug!(%address, learn = role.learn, "parameters server starts");
            parameters_task = Some(tokio::spawn(serving));
            parameters_address = Some(address);
            if role.learn {
                let (status_tx, status) = watch::channel(LearnerStatus::default());
                learner_task = Some(tokio::spawn(capture_learner::run(
                    config,
                    weights.clone(),
                    status_tx,
                    shutdown.wait(),
                )));
                learner_status = Some(status);
            }
            store = Some(weights);
        }

        let mut actor_status = Vec::with_capacity(actors.len());
        let mut actor_tasks = Vec::with_capacity(actors.len());
        for mut config in actors {
            if let Some(address) = &replay_address {
                config.replay = address.clone();
            }
            if let Some(address) = &parameters_address {
                config.parameters = address.clone();
            }
            let (status_tx, status) = watch::channel(ActorStatus::default());
            actor_tasks.push(Some(tokio::spawn(capture_actor::run(
                config,
                status_tx,
                shutdown.wait(),
            ))));
            actor_status.push(status);
        }
        Ok(Self {
            replay_address,
            parameters_address,
            store,
            learner_status,
            actor_status,
            replay_task,
            parameters_task,
            learner_ran: learner_task.is_some(),
            learner_task,
            actor_tasks,
            stop_servers,
            shutdown: shutdown.clone(),
        })
    }

    /// `http(s)://host:port` of the replay server run here.
    pub fn replay_address(&self) -> Option<&str> {
        self.replay_address.as_deref()
    }

    /// `http(s)://host:port` of the parameters server run here.
    pub fn parameters_address(&self) -> Option<&str> {
        self.parameters_address.as_deref()
    }

    /// The weights the parameters server run here hands out (the learner's, or the ones a
    /// test publishes into it).
    pub fn store(&self) -> Option<&Arc<ParameterStore>> {
        self.store.as_ref()
    }

    /// The learner's status, where it runs here.
    pub fn learner_status(&self) -> Option<&watch::Receiver<LearnerStatus>> {
        self.learner_status.as_ref()
    }

    /// The status of each actor run here, in the spec's order.
    pub fn actor_status(&self) -> &[watch::Receiver<ActorStatus>] {
        &self.actor_status
    }

    /// Resolves once every actor run here has stopped by itself (its step budget ran out) or
    /// with an error, which it returns. Safe to cancel and to call again; with no actors it
    /// never resolves.
    pub async fn actors_finished(&mut self) -> Result<(), ClusterError> {
        if self.actor_tasks.is_empty() {
            return std::future::pending().await;
        }
        for slot in &mut self.actor_tasks {
            if let Some(task) = slot {
                let result = joined("actor", task).await;
                *slot = None;
                result?;
            }
        }
        Ok(())
    }

    /// Resolves once the learner run here has stopped by itself (it reached
    /// `max_updates`) or with an error, which it returns. Safe to cancel and to call again;
    /// with no learner here it never resolves.
    pub async fn learner_finished(&mut self) -> Result<(), ClusterError> {
        let Some(task) = &mut self.learner_task else {
            return std::future::pending().await;
        };
        let result = joined("learner", task).await;
        self.learner_task = None;
        self.learner_ran = true;
        result
    }

    /// Waits for the workers (actors, then the learner, which writes its final checkpoint),
    /// then stops the servers and waits for them. The workers stop when `shutdown` fires, when
    /// their budget runs out, or with an error; a cluster with no workers here (a server role
    /// alone) stops its servers when `shutdown` fires. The first error wins.
    pub async fn join(mut self) -> Result<(), ClusterError> {
        let workers = self.learner_ran || !self.actor_tasks.is_empty();
        let mut first: Option<ClusterError> = None;
        let mut keep = |result: Result<(), ClusterError>| {
            if let Err(error) = result
                && first.is_none()
            {
                first = Some(error);
            }
        };
        for task in self.actor_tasks.iter_mut().flatten() {
            keep(joined("actor", task).await);
        }
        if let Some(task) = &mut self.learner_task {
            keep(joined("learner", task).await);
        }
        if !workers {
            self.shutdown.wait().await;
        }
        self.stop_servers.fire();
        if let Some(task) = &mut self.replay_task {
            keep(joined("replay", task).await);
        }
        if let Some(task) = &mut self.parameters_task {
            keep(joined("parameters", task).await);
        }
        first.map_or(Ok(()), Err)
    }
}
