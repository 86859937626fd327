//! The training loop of one run in this process: the replay server, the learner and the actors
//! of a [`Training`] started as one [`Cluster`], their status written every few seconds to the
//! run directory's metrics files ([`crate::metrics_files`]) as [`Record`]s, a periodic held-out
//! evaluation of the latest weights beside them, and the final checkpoints written when the
//! actors' step budget runs out or the caller interrupts.
//!
//! A run directory holds `config.json` (whatever the caller resolved, written before anything
//! starts), `metrics.jsonl` and `metrics.csv`, `checkpoints/` (the replay's and the learner's,
//! from which [`Training::resume`] goes on) and one `eval-<env steps>.json` per evaluation.
//! What a caller shows while the run goes on (a progress bar, log lines) is its [`Observer`].

use crate::error::ClusterError;
use crate::metrics_files::{self, MetricsFiles};
use crate::record::Record;
use crate::shutdown;
use crate::{Cluster, ClusterSpec};
use capture_actor::evaluation::{HeldOut, score_weights};
use capture_actor::policy::BasePolicyConfig;
use capture_actor::{ActorConfig, ActorStatus};
use capture_agent::OacConfig;
use capture_learner::{LearnerConfig, LearnerStatus, ParameterStore};
use capture_replay::config::ReplayConfig;
use capture_sim::task::TaskConfig;
use capture_sim::task::evaluate::EvaluationReport;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// How often the roles' status becomes a metrics record.
pub const RECORD_INTERVAL: Duration = Duration::from_secs(5);

/// The periodic evaluation of a run: the deterministic policy of the latest published weights
/// on held-out draws, every `every`, on a blocking thread beside the loop.
#[derive(Clone)]
pub struct PeriodicEvaluation {
    pub every: Duration,
    /// The `--scenarios` set (`all`, `all-facing`) and its episodes per target type.
    pub scenarios: String,
    pub episodes: usize,
    pub seed: u64,
    /// The policy's name in the evaluation files (`oac`, `sac`).
    pub label: String,
    /// The task the evaluations score (the run's own, with its end on success).
    pub task: TaskConfig,
    pub oac: OacConfig,
    /// The frozen network the policy is a residual on, where it is trained as one (the
    /// actor's `base_policy`).
    pub base: Option<BasePolicyConfig>,
    pub planner: Arc<dyn capture_sim::CapturePlanner>,
}

impl std::fmt::Debug for PeriodicEvaluation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeriodicEvaluation")
            .field("every", &self.every)
            .field("scenarios", &self.scenarios)
            .field("episodes", &self.episodes)
            .field("seed", &self.seed)
            .field("label", &self.label)
            .finish_non_exhaustive()
    }
}

/// One training run in this process.
#[derive(Debug)]
pub struct Training {
    /// The run directory.
    pub out: PathBuf,
    /// Go on from the run in `out`: its checkpoints, and the counters of its last record.
    pub resume: bool,
    /// Environment steps over every invocation of the run: this one stops there.
    pub env_steps: u64,
    pub replay: ReplayConfig,
    pub learner: LearnerConfig,
    /// The one actor. Its `max_env_steps` and `seed` are set here from what the run has done;
    /// a roll-in curriculum goes on from the hand-over point the run had reached.
    pub actor: ActorConfig,
    pub evaluation: Option<PeriodicEvaluation>,
}

/// What the caller sees of a run while it goes on.
pub trait Observer {
    /// Before the roles start: the run's env steps so far (0 for a new run).
    fn started(&mut self, _env_steps: u64) {}
    /// A metrics record, just written, with the actor's and the learner's latest status.
    fn record(&mut self, _record: &Record, _actor: &ActorStatus, _learner: &LearnerStatus) {}
    /// A line worth showing (an interrupt, an evaluation written).
    fn note(&mut self, _message: &str) {}
}

/// An observer that shows nothing.
impl Observer for () {}

/// How a run ended.
#[derive(Debug)]
pub struct Outcome {
    /// The last record written, with the final counters.
    pub last: Record,
    /// Whether the caller's interrupt stopped it before its step budget.
    pub interrupted: bool,
    /// The evaluation files written by this invocation.
    pub evaluations: Vec<PathBuf>,
}

fn io_error(path: &Path, error: impl std::fmt::Display) -> ClusterError {
    ClusterError::Run(format!("{}: {error}", path.display()))
}

impl Training {
    /// Checks that `out` can hold this run: a new run may not overwrite one, and a resumed run
    /// needs one there. Then creates it and writes `config` as its `config.json`.
    pub fn prepare(&self, config: &impl serde::Serialize) -> Result<(), ClusterError> {
        if !self.resume && self.out.join("metrics.jsonl").exists() {
            return Err(ClusterError::Run(format!(
                "{} already holds a run; pass --resume to continue it or choose another --out",
                self.out.display()
            )));
        }
        if self.resume && !self.out.join("config.json").is_file() {
            return Err(ClusterError::Run(format!(
                "--resume: {} holds no run to continue (no config.json); leave out --resume to \
                 start a new run there",
                self.out.display()
            )));
        }
        std::fs::create_dir_all(&self.out).map_err(|e| io_error(&self.out, e))?;
        let path = self.out.join("config.json");
        let text = serde_json::to_vec_pretty(config).map_err(|e| io_error(&path, e))?;
        std::fs::write(&path, text).map_err(|e| io_error(&path, e))
    }

    /// Runs until the actor's step budget is spent or `interrupt` completes, then stops the
    /// roles in order (the learner and the replay write their final checkpoints) and appends
    /// the final record. Call [`Training::prepare`] first.
    pub async fn run(
        self,
        observer: &mut dyn Observer,
        interrupt: impl Future<Output = ()>,
    ) -> Result<Outcome, ClusterError> {
        let Training {
            out,
            resume,
            env_steps,
            replay,
            learner,
            mut actor,
            evaluation,
        } = self;
        // A resumed run's counters go on from its last record.
        let before: Record = if resume {
            metrics_files::last_record(&out).unwrap_or_default()
        } else {
            Record::default()
        };
        let previous_steps = before.env_steps;
        actor.seed = actor.seed.wrapping_add(previous_steps);
        actor.max_env_steps = Some(env_steps.saturating_sub(previous_steps));
        if let (Some(_), Some(horizon)) = (actor.roll_in_curriculum, before.roll_in_horizon) {
            actor.roll_in_steps = horizon;
        }
        observer.started(previous_steps);

        let (stop, shutdown) = shutdown::channel();
        let mut cluster = Cluster::start(
            ClusterSpec::in_process(replay, learner, vec![actor]),
            &shutdown,
        )
        .await?;
        let replay_address = cluster
            .replay_address()
            .ok_or_else(|| ClusterError::Run("the replay server did not start here".into()))?
            .to_owned();
        let store = cluster
            .store()
            .ok_or_else(|| ClusterError::Run("the learner did not start here".into()))?
            .clone();
        let learner_status = cluster
            .learner_status()
            .ok_or_else(|| ClusterError::Run("the learner did not start here".into()))?
            .clone();
        let actor_status = cluster.actor_status()[0].clone();

        let columns = metrics_files::csv_columns(&Record::default())?;
        let mut files = MetricsFiles::open::<Record>(&out, &columns)?;
        // Until the actor's first insert is acknowledged it knows no replay size; then it is
        // asked of the replay server (after a resume it holds the restored transitions).
        let mut replay_client: Option<capture_replay::client::ReplayClient> = None;
        let start = Instant::now();
        let mut last_eval = Instant::now();
        let mut tick = tokio::time::interval(RECORD_INTERVAL);
        let mut rates = [None; 3];
        let mut interrupted = false;
        let mut actor_result = None;
        let mut evaluations = Vec::new();
        let mut pending: Option<PendingEvaluation> = None;
        tokio::pin!(interrupt);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = &mut interrupt, if !interrupted => {
                    observer.note("interrupted: writing final checkpoints");
                    interrupted = true;
                }
                result = cluster.actors_finished() => {
                    actor_result = Some(result);
                    break;
                }
            }
            if interrupted {
                break;
            }
            let mut actor = actor_status.borrow().clone();
            let learner = learner_status_or_published(&learner_status, &store);
            if actor.replay_size == 0 {
                actor.replay_size = replay_size(&mut replay_client, &replay_address).await;
            }
            rates = [
                actor.mean_return.or(rates[0]),
                actor.success_rate.or(rates[1]),
                actor.enclose_rate.or(rates[2]),
            ];
            // Evaluations run beside the loop, so metrics keep flowing while one is under way.
            let mut eval_success_rate = None;
            if pending.as_ref().is_some_and(PendingEvaluation::is_finished) {
                let done = pending.take().expect("checked above");
                let at = done.env_steps;
                let (path, report) = done.write(&out).await?;
                let (successes, total) = report.overall();
                eval_success_rate = Some(successes as f64 / total.max(1) as f64);
                observer.note(&format!(
                    "evaluation at {} env steps: {successes}/{total} captured ({})",
                    at,
                    path.display()
                ));
                evaluations.push(path);
            }
            if let Some(evaluation) = &evaluation
                && pending.is_none()
                && last_eval.elapsed() >= evaluation.every
            {
                last_eval = Instant::now();
                if let Some(weights) = store.latest() {
                    pending = Some(PendingEvaluation::start(
                        evaluation.clone(),
                        weights.blob.to_vec(),
                        actor.env_steps + previous_steps,
                    ));
                }
            }
            let record = Record::from_status(
                start.elapsed().as_secs_f64(),
                &before,
                &actor,
                &learner,
                rates,
                eval_success_rate,
            );
            files.append(&record)?;
            observer.record(&record, &actor, &learner);
        }
        stop.fire();
        if let Some(result) = actor_result {
            result?;
        }
        cluster.join().await?;
        let actor = actor_status.borrow().clone();
        let learner = learner_status_or_published(&learner_status, &store);
        let last = Record::from_status(
            start.elapsed().as_secs_f64(),
            &before,
            &actor,
            &learner,
            [
                actor.mean_return.or(rates[0]),
                actor.success_rate.or(rates[1]),
                actor.enclose_rate.or(rates[2]),
            ],
            None,
        );
        files.append(&last)?;
        observer.record(&last, &actor, &learner);
        Ok(Outcome {
            last,
            interrupted,
            evaluations,
        })
    }
}

/// An evaluation under way on a blocking thread.
struct PendingEvaluation {
    env_steps: u64,
    handle: tokio::task::JoinHandle<Result<EvaluationReport, ClusterError>>,
}

impl PendingEvaluation {
    fn start(evaluation: PeriodicEvaluation, blob: Vec<u8>, env_steps: u64) -> Self {
        let handle = tokio::task::spawn_blocking(move || {
            let held_out =
                HeldOut::of_set(&evaluation.scenarios, evaluation.episodes, evaluation.seed)?;
            Ok(score_weights(
                blob,
                &evaluation.oac,
                evaluation.base.as_ref(),
                &evaluation.label,
                &evaluation.task,
                evaluation.planner,
                &held_out,
            )?)
        });
        Self { env_steps, handle }
    }

    fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// The finished report, written to `eval-<env steps>.json` in `out`.
    async fn write(self, out: &Path) -> Result<(PathBuf, EvaluationReport), ClusterError> {
        let report = self.handle.await.map_err(|e| ClusterError::Task {
            role: "evaluation",
            message: e.to_string(),
        })??;
        let path = out.join(format!("eval-{:09}.json", self.env_steps));
        let text = serde_json::to_vec_pretty(&report).map_err(|e| io_error(&path, e))?;
        std::fs::write(&path, text).map_err(|e| io_error(&path, e))?;
        Ok((path, report))
    }
}

/// The learner's latest status, with its update count and weights version no lower than
/// those of the weights it has published: a resumed learner publishes its checkpoint's
/// weights at once, but reports its counters only after its first second of updates.
fn learner_status_or_published(
    status: &watch::Receiver<LearnerStatus>,
    store: &ParameterStore,
) -> LearnerStatus {
    let mut learner = status.borrow().clone();
    if let Some(published) = store.latest() {
        learner.updates = learner.updates.max(published.training_step);
        learner.version = learner.version.max(published.version);
    }
    learner
}

/// The replay server's size, asked over `client` (connected on first use); 0 while it does
/// not answer (it may still be restoring its checkpoint).
async fn replay_size(
    client: &mut Option<capture_replay::client::ReplayClient>,
    address: &str,
) -> u64 {
    let ask = async {
        if client.is_none() {
            let config = capture_replay::client::ClientConfig::new(address.to_string());
            *client = capture_replay::client::ReplayClient::connect(config)
                .await
                .ok();
        }
        client.as_mut()?.info().await.ok().map(|info| info.size)
    };
    tokio::time::timeout(Duration::from_secs(1), ask)
        .await
        .ok()
        .flatten()
        .unwrap_or(0)
}
