//! The tonic implementation of `capture.replay.v1.Replay`, and [`serve`],
//! which runs it with health, reflection, message limits and token auth on an
//! already-bound listener.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use capture_proto::replay::v1::replay_server::{Replay, ReplayServer};
use capture_proto::replay::v1::{
    CheckpointRequest, CheckpointResponse, InfoRequest, InfoResponse, InsertAck, InsertRequest,
    SampleRequest, SampleResponse,
};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Server;
use tonic::{Request, Response, Status, Streaming};
use tracing::{error, info};

use crate::auth::{Access, AuthInterceptor, require};
use crate::config::ReplayConfig;
use crate::error::ReplayError;
use crate::insert_log::InsertLog;
use crate::parameters::{ParameterService, ParameterStore, Publishing};
use crate::schedule;
use crate::table::Table;

/// Acks buffered per insert stream before the server stops reading it.
const INSERT_ACK_BUFFER: usize = 64;
/// HTTP/2 flow-control window per stream; the 64 KiB default would cap a
/// stream at one window per round trip.
pub const STREAM_WINDOW_BYTES: u32 = 8 << 20;
/// HTTP/2 flow-control window per connection.
pub const CONNECTION_WINDOW_BYTES: u32 = 32 << 20;

/// The replay service over a shared [`Table`].
#[derive(Debug, Clone)]
pub struct ReplayService {
    table: Arc<Table>,
    pending: Arc<PendingBytes>,
    log: Option<Arc<InsertLog>>,
}

impl ReplayService {
    /// A service over `table`, holding at most the table's `limits.max_pending_insert_bytes`
    /// of decoded insert batches at once.
    pub fn new(table: Arc<Table>) -> Self {
        let max = table.config().limits.max_pending_insert_bytes;
        Self {
            table,
            pending: Arc::new(PendingBytes::new(max)),
            log: None,
        }
    }

    /// The same service acknowledging an insert only once `log` has synced it.
    pub fn with_log(mut self, log: Option<Arc<InsertLog>>) -> Self {
        self.log = log;
        self
    }
}

/// The byte budget of decoded insert batches that wait on the rate limiter or the table.
#[derive(Debug)]
struct PendingBytes {
    max: u64,
    held: std::sync::atomic::AtomicU64,
}

/// Bytes of the budget one batch holds until it is stored or refused.
struct PendingGuard<'a> {
    budget: &'a PendingBytes,
    bytes: u64,
}

impl PendingBytes {
    fn new(max: u64) -> Self {
        Self {
            max,
            held: std::sync::atomic::AtomicU64::new(0),
        }
    }

    /// Takes `bytes` of the budget, or refuses with [`ReplayError::InsertBacklog`].
    fn take(&self, bytes: u64) -> Result<PendingGuard<'_>, ReplayError> {
        use std::sync::atomic::Ordering;
        self.held
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |held| {
                (held + bytes <= self.max).then_some(held + bytes)
            })
            .map_err(|pending| ReplayError::InsertBacklog {
                bytes,
                pending,
                max: self.max,
            })?;
        Ok(PendingGuard {
            budget: self,
            bytes,
        })
    }
}

impl Drop for PendingGuard<'_> {
    fn drop(&mut self) {
        self.budget
            .held
            .fetch_sub(self.bytes, std::sync::atomic::Ordering::AcqRel);
    }
}

async fn insert_one(
    service: &ReplayService,
    request: InsertRequest,
) -> Result<InsertAck, ReplayError> {
    let table = &service.table;
    let sequence = request.sequence;
    let Some(batch) = request.batch else {
        return Err(ReplayError::MissingBatch { sequence });
    };
    // Decoding checks the batch (at most `max_batch` rows); the budget then counts what waits
    // (twice the rows with the log, which writes the wire batch as it came).
    let transitions = table.decode(&batch)?;
    let accepted = batch.count;
    let copies = if service.log.is_some() { 2 } else { 1 };
    let _held = service
        .pending
        .take(copies * u64::from(accepted) * table.config().transition_bytes())?;
    let batch = service.log.is_some().then_some(batch);
    let inserted = table.insert(&transitions).await?;
    if let (Some(log), Some(batch)) = (&service.log, batch) {
        log.append(inserted.total_inserted - u64::from(accepted), &batch)
            .await?;
    }
    Ok(InsertAck {
        sequence,
        accepted,
        size: inserted.size,
        total_inserted: inserted.total_inserted,
    })
}

async fn run_insert_stream(
    service: ReplayService,
    mut inbound: Streaming<InsertRequest>,
    acks: mpsc::Sender<Result<InsertAck, Status>>,
) {
    loop {
        let request = tokio::select! {
            _ = acks.closed() => return,
            _ = service.table.closed() => {
                let _ = acks.send(Err(ReplayError::ShuttingDown.into())).await;
                return;
            }
            message = inbound.message() => message,
        };
        let request = match request {
            Ok(Some(request)) => request,
            Ok(None) => return,
            Err(status) => {
                let _ = acks.send(Err(status)).await;
                return;
            }
        };
        let result = tokio::select! {
            _ = acks.closed() => return,
            result = insert_one(&service, request) => result,
        };
        let failed = result.is_err();
        if acks.send(result.map_err(Status::from)).await.is_err() || failed {
            return;
        }
    }
}

#[tonic::async_trait]
impl Replay for ReplayService {
    type InsertStream = ReceiverStream<Result<InsertAck, Status>>;

    async fn insert(
        &self,
        request: Request<Streaming<InsertRequest>>,
    ) -> Result<Response<Self::InsertStream>, Status> {
        require(&request, Access::Write)?;
        let (acks, receiver) = mpsc::channel(INSERT_ACK_BUFFER);
        tokio::spawn(run_insert_stream(self.clone(), request.into_inner(), acks));
        Ok(Response::new(ReceiverStream::new(receiver)))
    }

    async fn sample(
        &self,
        request: Request<SampleRequest>,
    ) -> Result<Response<SampleResponse>, Status> {
        require(&request, Access::Read)?;
        let request = request.into_inner();
        let timeout = Duration::from_millis(u64::from(request.timeout_ms));
        let sampled = self.table.sample(request.batch_size, timeout).await?;
        Ok(Response::new(SampleResponse {
            batch: Some(sampled.transitions.to_proto()),
            indices: sampled.indices,
            size: sampled.size,
            total_inserted: sampled.total_inserted,
        }))
    }

    async fn info(&self, request: Request<InfoRequest>) -> Result<Response<InfoResponse>, Status> {
        require(&request, Access::Read)?;
        Ok(Response::new(self.table.info()))
    }

    async fn checkpoint(
        &self,
        request: Request<CheckpointRequest>,
    ) -> Result<Response<CheckpointResponse>, Status> {
        require(&request, Access::Write)?;
        let report = self.table.checkpoint().await?;
        Ok(Response::new(CheckpointResponse {
            path: report.path.display().to_string(),
            bytes: report.bytes,
            size: report.size,
            duration_micros: report.duration.as_micros() as u64,
            blocked_micros: report.blocked.as_micros() as u64,
        }))
    }
}

/// How a hosted parameter store takes weights over the wire: only from holders of the write
/// token, so not at all when `[auth]` configures none (every caller would hold write access).
fn hosted_publishing(config: &ReplayConfig) -> Publishing {
    if config.auth.write_token.is_none() {
        return Publishing::Refused(
            "this replay server takes published weights only with a write token: \
             configure [auth] write_token",
        );
    }
    Publishing::WithWriteToken {
        max_weights_bytes: config.max_weights_bytes,
    }
}

/// Opens (restoring a checkpoint if configured) and serves a table until
/// `shutdown` resolves; then writes a final checkpoint when configured.
pub async fn serve(
    listener: TcpListener,
    config: ReplayConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ReplayError> {
    config.validate()?;
    let table = tokio::task::spawn_blocking(move || Table::open(config))
        .await
        .map_err(|error| ReplayError::Task(error.to_string()))??;
    serve_table(listener, Arc::new(table), None, shutdown).await
}

/// Serves an existing table, and a parameter store when given, until
/// `shutdown` resolves. Health turns SERVING once every service is built;
/// on shutdown it turns NOT_SERVING, waiting requests are released with
/// UNAVAILABLE, in-flight requests finish, the checkpoint schedule stops and
/// a final checkpoint is written when `checkpoint.on_shutdown` is set.
///
/// The store takes published weights only with the write token of `[auth]`
/// (none configured: `PublishWeights` is UNIMPLEMENTED), of at most
/// `max_weights_bytes`, and only safetensors. Reflection (v1 and v1alpha) lists
/// the services served: the parameters service only with a store.
pub async fn serve_table(
    listener: TcpListener,
    table: Arc<Table>,
    parameters: Option<Arc<ParameterStore>>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ReplayError> {
    let config = table.config().clone();
    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_not_serving::<ReplayServer<ReplayService>>()
        .await;
    let mut served = vec![capture_proto::replay::v1::replay_server::SERVICE_NAME];
    if parameters.is_some() {
        served.push(capture_proto::learner::v1::parameters_server::SERVICE_NAME);
    }
    let (reflection, reflection_v1alpha) = crate::reflection::services(&served)?;
    let auth = AuthInterceptor::new(&config.auth);
    // The insert log is replayed into the table before anything is served.
    let log_table = table.clone();
    let log = tokio::task::spawn_blocking(move || InsertLog::open(&log_table))
        .await
        .map_err(|error| ReplayError::Task(error.to_string()))??
        .map(|(log, _)| Arc::new(log));
    let durable = log.is_some();
    let replay = ReplayServer::new(ReplayService::new(table.clone()).with_log(log))
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes);
    let closing_parameters = parameters.clone();
    let parameter_service = parameters.map(|store| {
        InterceptedService::new(
            ParameterService::new(store, hosted_publishing(&config)).into_server(),
            auth.clone(),
        )
    });
    // TLS files that are missing or refused fail here, before health or the log says serving
    // and before the checkpoint schedule starts.
    let builder = crate::tls::server_builder(
        crate::transport::bounded(
            crate::transport::server_keepalive(Server::builder()),
            &config.limits,
        ),
        config.tls.as_ref(),
    )?;
    let schedule = config
        .checkpoint
        .interval()
        .map(|interval| schedule::spawn(table.clone(), interval));

    let address = listener.local_addr().ok();
    let incoming = crate::listener::guarded_incoming(
        listener,
        &config.limits,
        Arc::new(crate::listener::ListenerCounters::default()),
    );
    health.set_serving::<ReplayServer<ReplayService>>().await;
    info!(
        address = ?address,
        size = table.info().size,
        auth = auth.enabled(),
        tls = config.tls.is_some(),
        durable,
        "replay server serving"
    );
    let closing_table = table.clone();
    let closing_health = health.clone();
    let result = builder
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
        .add_service(health_service)
        .add_service(reflection)
        .add_service(reflection_v1alpha)
        .add_service(InterceptedService::new(replay, auth))
        .add_optional_service(parameter_service)
        .serve_with_incoming_shutdown(incoming, async move {
            shutdown.await;
            info!("replay server shutting down");
            closing_health
                .set_not_serving::<ReplayServer<ReplayService>>()
                .await;
            closing_table.close();
            if let Some(store) = closing_parameters {
                store.close();
            }
        })
        .await;
    if let Some(schedule) = schedule {
        schedule.stop().await;
    }
    if config.checkpoint.on_shutdown
        && let Err(failure) = schedule::checkpoint_on_shutdown(&table).await
    {
        error!(error = %failure, "shutdown checkpoint failed");
    }
    result?;
    info!("replay server stopped");
    Ok(())
}
