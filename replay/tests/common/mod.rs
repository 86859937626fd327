//! A real replay server on 127.0.0.1:0 for the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

pub mod certificates;

use std::sync::Arc;

use capture_replay::config::RateLimiterConfig;
use capture_replay::parameters::ParameterStore;
use capture_replay::server::serve_table;
use capture_replay::{
    ClientConfig, ReplayClient, ReplayConfig, ReplayError, Table, Transition, Transitions,
};
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

pub const OBS_DIM: u32 = 3;
pub const ACT_DIM: u32 = 2;
/// Extras per row of [`extras_config`] and [`extras_batch`].
pub const EXTRAS_DIM: u32 = 4;

pub struct TestServer {
    pub endpoint: String,
    pub table: Arc<Table>,
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<(), ReplayError>>,
}

impl TestServer {
    pub async fn start(config: ReplayConfig) -> Self {
        Self::start_with(Arc::new(Table::open(config).unwrap()), None).await
    }

    pub async fn start_with(table: Arc<Table>, parameters: Option<Arc<ParameterStore>>) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let endpoint = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(serve_table(
            listener,
            table.clone(),
            parameters,
            async move {
                let _ = stopped.await;
            },
        ));
        Self {
            endpoint,
            table,
            stop,
            task,
        }
    }

    pub async fn client(&self) -> ReplayClient {
        ReplayClient::connect(ClientConfig::new(self.endpoint.clone()))
            .await
            .unwrap()
    }

    pub async fn client_with_token(&self, token: &str) -> ReplayClient {
        ReplayClient::connect(ClientConfig::new(self.endpoint.clone()).with_token(token))
            .await
            .unwrap()
    }

    pub async fn stop(self) -> Result<(), ReplayError> {
        let _ = self.stop.send(());
        self.task.await.unwrap()
    }
}

/// A small server: obs 3, act 2, capacity 1000, rate limiter off.
pub fn small_config() -> ReplayConfig {
    ReplayConfig {
        capacity: 1000,
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
        max_batch: 256,
        rate_limiter: RateLimiterConfig {
            enabled: false,
            min_size_to_sample: 1,
            ..RateLimiterConfig::default()
        },
        ..ReplayConfig::default()
    }
}

/// [`small_config`] whose rows carry [`EXTRAS_DIM`] extras.
pub fn extras_config() -> ReplayConfig {
    ReplayConfig {
        extras_dim: EXTRAS_DIM,
        ..small_config()
    }
}

/// Transitions `start..start + count` with values that identify them.
pub fn transitions(start: usize, count: usize, obs_dim: usize, act_dim: usize) -> Transitions {
    transitions_with_extras(start, count, obs_dim, act_dim, 0)
}

/// Like [`transitions`], with `extras_dim` extras per row: element `k` of row
/// `index` is `1000 + index + k / 8`, so a row's extras identify it as its obs do.
pub fn transitions_with_extras(
    start: usize,
    count: usize,
    obs_dim: usize,
    act_dim: usize,
    extras_dim: usize,
) -> Transitions {
    let mut batch = Transitions::with_extras(obs_dim, act_dim, extras_dim, count);
    for index in start..start + count {
        let base = index as f32;
        let obs: Vec<f32> = (0..obs_dim).map(|k| base + k as f32 * 1e-3).collect();
        let next_obs: Vec<f32> = (0..obs_dim).map(|k| -base - k as f32 * 1e-3).collect();
        let action: Vec<f32> = (0..act_dim).map(|k| base * 0.5 + k as f32).collect();
        let extras: Vec<f32> = (0..extras_dim)
            .map(|k| 1000.0 + base + k as f32 / 8.0)
            .collect();
        batch
            .push(Transition {
                obs: &obs,
                action: &action,
                reward: base * 0.25 + 0.1,
                next_obs: &next_obs,
                terminated: index % 7 == 0,
                truncated: index % 11 == 0,
                extras: &extras,
            })
            .unwrap();
    }
    batch
}

pub fn small_batch(start: usize, count: usize) -> Transitions {
    transitions(start, count, OBS_DIM as usize, ACT_DIM as usize)
}

/// [`small_batch`] with [`EXTRAS_DIM`] extras per row, for [`extras_config`].
pub fn extras_batch(start: usize, count: usize) -> Transitions {
    transitions_with_extras(
        start,
        count,
        OBS_DIM as usize,
        ACT_DIM as usize,
        EXTRAS_DIM as usize,
    )
}

/// The latest weights version from a `Parameters` client, assembled from its chunks.
pub async fn get_latest(
    client: &mut capture_proto::learner::v1::parameters_client::ParametersClient<
        tonic::transport::Channel,
    >,
) -> Option<capture_replay::parameters::WeightsVersion> {
    let mut stream = client
        .get_weights(capture_proto::learner::v1::GetWeightsRequest {
            newer_than_version: None,
        })
        .await
        .unwrap()
        .into_inner();
    let mut assembler = capture_replay::parameters::ChunkAssembler::default();
    let mut got = None;
    while let Some(chunk) = stream.message().await.unwrap() {
        got = assembler.push(chunk).unwrap();
    }
    got
}
