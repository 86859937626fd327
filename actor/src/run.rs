//! The actor loop. Environments step on a dedicated thread (they are CPU-bound); the network
//! side — inserting batches with backpressure and watching weights — runs on the tokio
//! runtime. The two meet in a bounded queue, which is the local buffer kept while the replay
//! server is unreachable.

use crate::config::LabelRows;
use crate::hand_over::{GuidedEnd, HandOver};
use crate::policy::{BasePolicy, ExploringPolicy};
use crate::{ActorConfig, ActorError};
use capture_agent::Dims;
use capture_replay::batch::{Transition, Transitions};
use capture_replay::client::{ClientConfig, ReplayClient};
use capture_replay::error::ReplayError;
use capture_replay::parameters::WeightsVersion;
use capture_sim::task::labelled::label_weights;
use capture_sim::task::scripted::{ScriptedController, ScriptedState};
use capture_sim::task::{ACT_DIM, EndReason, OBS_DIM, VecEnv, scenario};
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;
use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, watch};
use tracing::{error, info, warn};

/// What an actor reports while it runs.
#[derive(Debug, Clone, Default)]
pub struct ActorStatus {
    pub env_steps: u64,
    pub episodes: u64,
    /// Mean return of the episodes finished in the last window.
    pub mean_return: Option<f64>,
    /// Share of successes among episodes finished in the last window.
    pub success_rate: Option<f64>,
    /// Share of the episodes finished in the last window that reached the enclose stage.
    pub enclose_rate: Option<f64>,
    pub env_steps_per_s: f64,
    /// Weights version the policy uses (0 while acting randomly).
    pub weights_version: u64,
    /// Transitions acknowledged by the replay server.
    pub inserted: u64,
    /// Replay size reported by the last acknowledgement.
    pub replay_size: u64,
    /// Seconds the environments have waited for the replay server to take their transitions
    /// (its rate limiter holding inserts back, or the server being down).
    pub backpressure_s: f64,
    /// How every policy episode since the actor started ended.
    pub ends: EndCounts,
    /// How the demonstrators' episodes (`ActorConfig::demonstrators`) ended; they are not in
    /// `episodes`, `ends` or the windowed rates.
    pub demonstration_ends: EndCounts,
    /// How the policy environments' episodes that began with a guided roll-in
    /// (`ActorConfig::roll_in_steps`) ended; they are not in `episodes`, `ends` or the
    /// windowed rates either.
    pub guided_ends: EndCounts,
    /// Of `guided_ends`, the episodes that were handed over, in which the policy acted after
    /// the roll-in (`crate::hand_over::GuidedEnd`).
    pub handed_over_ends: EndCounts,
    /// Environment steps whose action came from the scripted controller: the demonstrators'
    /// and the guided roll-ins' (all of them included in `env_steps`).
    pub expert_env_steps: u64,
    /// The present hand-over horizon of the guided roll-ins, in decisions
    /// (`crate::hand_over`; `ActorConfig::roll_in_steps` until a curriculum moves it back).
    pub roll_in_horizon: usize,
}

/// Episodes by how they ended, counted since the actor started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct EndCounts {
    /// Episodes that reached the enclose stage.
    pub enclosed: u64,
    /// Episodes in which the target was captured (whether or not the capture ended them).
    pub captured: u64,
    pub success: u64,
    pub arm_contact: u64,
    pub palm_contact: u64,
    pub finger_contact: u64,
    pub target_lost: u64,
    pub diverged: u64,
    pub time_limit: u64,
}

impl EndCounts {
    /// Counts one finished episode.
    pub fn add(&mut self, end: EndReason, enclosed: bool, captured: bool) {
        self.enclosed += u64::from(enclosed);
        self.captured += u64::from(captured);
        let slot = match end {
            EndReason::Success => &mut self.success,
            EndReason::ArmContact => &mut self.arm_contact,
            EndReason::PalmContact => &mut self.palm_contact,
            EndReason::FingerContact => &mut self.finger_contact,
            EndReason::TargetLost => &mut self.target_lost,
            EndReason::Diverged => &mut self.diverged,
            EndReason::TimeLimit => &mut self.time_limit,
        };
        *slot += 1;
    }
}

/// The bounded queue between the environment thread and the sender. When it is full the
/// environment thread waits: the replay server's rate limiter (samples per insert) then paces
/// the environments, and nothing collected is ever thrown away.
#[derive(Debug, Default)]
struct Outbox {
    queue: Mutex<VecDeque<Transitions>>,
    queued: AtomicU64,
    /// Signalled whenever the sender takes a batch.
    space: Condvar,
    /// Total time `push` has waited for space, ns.
    waited_ns: AtomicU64,
    ready: Notify,
}

/// Runs an actor until `shutdown` resolves or `max_env_steps` is reached.
pub async fn run(
    config: ActorConfig,
    status: watch::Sender<ActorStatus>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ActorError> {
    // Both clients' addresses and CA files are checked here, once: the loops below retry
    // connections forever, which is right for a server that is down, not for a bad file.
    let weights_source = config.weights_source()?;
    let replay_client = config.replay_client();
    replay_client.endpoint()?;
    if config.demonstrators > config.envs {
        return Err(ActorError::Config(format!(
            "demonstrators ({}) must not exceed envs ({})",
            config.demonstrators, config.envs
        )));
    }
    if (config.expert_labels || config.roll_in_steps > 0) && config.task.action.residual() {
        return Err(ActorError::Config(
            "expert_labels and roll_in_steps need an action space that is not a residual \
             (residual_scale 0): the scripted controller's own command is the label and acts"
                .into(),
        ));
    }
    if config.label_rows == LabelRows::Expert && !config.expert_labels {
        return Err(ActorError::Config(
            "label_rows = expert weighs the labels of the scripted controller's own \
             transitions, so it needs expert_labels"
                .into(),
        ));
    }
    if !(0.0..=1.0).contains(&config.roll_in_fraction) {
        return Err(ActorError::Config(format!(
            "roll_in_fraction ({}) must be in [0, 1]",
            config.roll_in_fraction
        )));
    }
    if let Some(c) = config.roll_in_curriculum
        && (c.step == 0 || c.window == 0 || !(0.0..=1.0).contains(&c.threshold))
    {
        return Err(ActorError::Config(format!(
            "roll_in_curriculum needs step > 0, window > 0 and threshold in [0, 1], not {c:?}"
        )));
    }
    if config.base_policy.is_some()
        && (config.demonstrators > 0
            || config.roll_in_steps > 0
            || config.label_rows == LabelRows::Expert
            || config.task.action.residual())
    {
        return Err(ActorError::Config(
            "base_policy makes the policy's action a residual on a network, so it needs no \
             demonstrators or roll_in_steps, label_rows = all and residual_scale 0"
                .into(),
        ));
    }
    // Loaded here so that a bad file fails before any environment steps.
    let base = config
        .base_policy
        .as_ref()
        .map(BasePolicy::load)
        .transpose()?;
    let spec = scenario::find(&config.scenario, &[])?;
    let planner = capture_planner::build(config.planner, config.planner_weights.as_deref())?;
    let mut env = VecEnv::with_planner(
        config.envs,
        config.task.clone(),
        spec,
        config.seed,
        config.threads,
        planner,
    )?;
    let dims = Dims {
        obs_dim: OBS_DIM,
        act_dim: ACT_DIM,
    };
    let extras_dim = if config.expert_labels {
        capture_agent::expert_extras_dim(dims)
    } else {
        0
    };
    let stop = Arc::new(AtomicBool::new(false));
    let outbox = Arc::new(Outbox::default());
    let replay_size = Arc::new(AtomicU64::new(0));
    let inserted = Arc::new(AtomicU64::new(0));

    let (weights_tx, weights_rx) = watch::channel::<Option<WeightsVersion>>(None);
    let watcher = tokio::spawn(crate::weights::watch_versions(weights_source, weights_tx));
    let sender = tokio::spawn(send_loop(
        config.clone(),
        replay_client,
        outbox.clone(),
        replay_size.clone(),
        inserted.clone(),
        stop.clone(),
    ));

    let thread_stop = stop.clone();
    let thread_outbox = outbox.clone();
    let thread_size = replay_size.clone();
    let thread_inserted = inserted.clone();
    let thread_config = config.clone();
    let worker = std::thread::Builder::new()
        .name(format!("actor-{}", config.seed))
        .spawn(move || -> Result<(), ActorError> {
            let config = thread_config;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed ^ 0xA5A5);
            let mut observations = env.reset()?;
            let n = env.len();
            let mut policy: Option<(u64, ExploringPolicy)> = None;
            let mut returns = vec![0.0f64; n];
            let mut pending =
                Transitions::with_extras(OBS_DIM, ACT_DIM, extras_dim, config.insert_batch);
            let (mut env_steps, mut episodes) = (0u64, 0u64);
            let mut window = (Instant::now(), 0u64, Vec::<f64>::new(), 0u64, 0u64);
            let mut ends = EndCounts::default();
            let mut demonstration_ends = EndCounts::default();
            let demonstrator = ScriptedController::default();
            // The scripted controller's memory for each environment it acts in or labels.
            let experts = if config.expert_labels || config.roll_in_steps > 0 {
                n
            } else {
                config.demonstrators
            };
            // Decisions left in each environment's guided roll-in (0: the policy acts).
            let mut roll_in = vec![0usize; n];
            // The roll-in length each environment's present episode began with (0: none).
            let mut guided = vec![0usize; n];
            let mut hand_over = HandOver::new(config.roll_in_steps, config.roll_in_curriculum);
            let fraction = config.roll_in_fraction;
            let draw_roll_in = |rng: &mut rand_chacha::ChaCha8Rng, hand_over: &HandOver| {
                if hand_over.horizon() > 0 && rng.random_bool(fraction) {
                    hand_over.draw(rng)
                } else {
                    0
                }
            };
            for i in config.demonstrators..n {
                roll_in[i] = draw_roll_in(&mut rng, &hand_over);
                guided[i] = roll_in[i];
            }
            let mut guided_ends = EndCounts::default();
            let mut handed_over_ends = EndCounts::default();
            let mut expert_env_steps = 0u64;
            let mut expert_states = vec![ScriptedState::default(); experts];
            // Each environment's extras row: the label â, then the weight of each entry (the
            // finger entries count only where the fingers answer to the action).
            let mut extras = vec![0.0f32; n * extras_dim];
            // On a base with an action repeat the policy decides every `repeat` control
            // periods (in lockstep across the environments) and its residual is held between;
            // the learner discounts a decision by gamma, so a period is discounted by its
            // `repeat`-th root. `open[i]`: environment i's decision has not yet been stored.
            let repeat = base.as_ref().map_or(1, BasePolicy::action_repeat);
            let period_gamma = config.oac.gamma.powf(1.0 / repeat as f64);
            let mut phase = 0usize;
            let mut held = Vec::<f32>::new();
            let mut decision_obs = vec![0.0f32; if repeat > 1 { n * OBS_DIM } else { 0 }];
            let mut decision_reward = vec![0.0f64; n];
            let mut decision_discount = vec![1.0f64; n];
            let mut open = vec![false; n];
            while !thread_stop.load(Ordering::Relaxed)
                && config.max_env_steps.is_none_or(|max| env_steps < max)
            {
                // Newer weights?
                if let Some(latest) = weights_rx.borrow().as_ref()
                    && policy.as_ref().is_none_or(|(v, _)| *v < latest.version)
                {
                    let actor = ExploringPolicy::from_bytes(
                        config.backend,
                        &latest.blob,
                        &config.oac,
                        dims,
                        config.seed ^ latest.version,
                    )?;
                    policy = Some((latest.version, actor));
                }
                let warm = thread_size.load(Ordering::Relaxed) >= config.oac.warmup_steps as u64;
                if phase == 0 {
                    held = match (&mut policy, warm) {
                        (Some((_, actor)), true) => actor.explore(&observations)?,
                        _ => (0..n * ACT_DIM)
                            .map(|_| rng.random_range(-1.0f32..1.0))
                            .collect(),
                    };
                    if repeat > 1 {
                        decision_obs.copy_from_slice(&observations);
                        decision_reward.fill(0.0);
                        decision_discount.fill(1.0);
                        open.fill(true);
                    }
                }
                let mut actions = held.clone();
                for (i, state) in expert_states.iter_mut().enumerate() {
                    if base.is_some() {
                        // On a base network the label is the base's own action, a residual
                        // of 0: the behaviour-cloning term holds the pair near its base.
                        let row = &mut extras[i * extras_dim..(i + 1) * extras_dim];
                        row[..ACT_DIM].fill(0.0);
                        row[ACT_DIM..].copy_from_slice(&label_weights(&env.envs()[i]));
                        continue;
                    }
                    let expert_acts = i < config.demonstrators || roll_in[i] > 0;
                    let labelled = config.expert_labels
                        && (expert_acts || config.label_rows == LabelRows::All);
                    // With `label_rows = expert` the controller is not run where the policy
                    // acts: a roll-in only begins an episode, so its memory is not needed
                    // again before the next reset.
                    if !(expert_acts || labelled) {
                        if config.expert_labels {
                            extras[i * extras_dim..(i + 1) * extras_dim].fill(0.0);
                        }
                        continue;
                    }
                    let action = demonstrator.act(&env.envs()[i], state);
                    if expert_acts {
                        expert_env_steps += 1;
                        actions[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(&action);
                    }
                    if labelled {
                        let row = &mut extras[i * extras_dim..(i + 1) * extras_dim];
                        row[..ACT_DIM].copy_from_slice(&action);
                        row[ACT_DIM..].copy_from_slice(&label_weights(&env.envs()[i]));
                    }
                }
                let step = match &base {
                    Some(base) => env.step(&base.compose(&observations, &actions)?)?,
                    None => env.step(&actions)?,
                };
                for (i, result) in step.results.iter().enumerate() {
                    let ended = result.terminated || result.truncated;
                    if repeat == 1 {
                        let obs = &observations[i * OBS_DIM..(i + 1) * OBS_DIM];
                        pending
                            .push(Transition {
                                obs,
                                action: &actions[i * ACT_DIM..(i + 1) * ACT_DIM],
                                reward: result.reward as f32,
                                next_obs: &result.observation,
                                terminated: result.terminated,
                                truncated: result.truncated,
                                extras: &extras[i * extras_dim..(i + 1) * extras_dim],
                            })
                            .map_err(ActorError::Replay)?;
                    } else if open[i] {
                        // One transition per decision: from the observation it was made in to
                        // the one after its last period (or the episode's end), with the
                        // periods' rewards discounted within it.
                        decision_reward[i] += decision_discount[i] * result.reward;
                        decision_discount[i] *= period_gamma;
                        if ended || phase + 1 == repeat {
                            pending
                                .push(Transition {
                                    obs: &decision_obs[i * OBS_DIM..(i + 1) * OBS_DIM],
                                    action: &actions[i * ACT_DIM..(i + 1) * ACT_DIM],
                                    reward: decision_reward[i] as f32,
                                    next_obs: &result.observation,
                                    terminated: result.terminated,
                                    truncated: result.truncated,
                                    extras: &extras[i * extras_dim..(i + 1) * extras_dim],
                                })
                                .map_err(ActorError::Replay)?;
                            open[i] = false;
                        }
                        if ended {
                            // The next episode runs on the base alone until the next decision.
                            held[i * ACT_DIM..(i + 1) * ACT_DIM].fill(0.0);
                        }
                    }
                    if i < config.demonstrators {
                        if let Some(end) = result.info.end {
                            demonstration_ends.add(
                                end,
                                result.info.enclose_start_error.is_some(),
                                result.info.captured_at.is_some(),
                            );
                        }
                    } else if guided[i] > 0 {
                        if let Some(end) = result.info.end {
                            let captured = result.info.captured_at.is_some();
                            guided_ends.add(
                                end,
                                result.info.enclose_start_error.is_some(),
                                captured,
                            );
                            // Training episodes go on after a capture, so a target the
                            // controller captured before the hand-over is the controller's.
                            let handed_over_at =
                                guided[i] as f64 * env.envs()[i].config().control_period_s;
                            let by_controller = result
                                .info
                                .captured_at
                                .is_some_and(|t| t <= handed_over_at + 1e-9);
                            let guided_end = if roll_in[i] > 0 || by_controller {
                                GuidedEnd::ControllerFinished
                            } else {
                                handed_over_ends.add(
                                    end,
                                    result.info.enclose_start_error.is_some(),
                                    captured,
                                );
                                if captured {
                                    GuidedEnd::Captured
                                } else {
                                    GuidedEnd::Failed
                                }
                            };
                            if let Some(moved) = hand_over.record(guided[i], guided_end) {
                                let by = if moved.by_policy {
                                    "the policy's captures after the hand-over"
                                } else {
                                    "the controller finishing before the hand-over"
                                };
                                info!(
                                    horizon = moved.horizon,
                                    by, "the roll-ins hand over earlier"
                                );
                            }
                        }
                    } else if result.terminated || result.truncated {
                        returns[i] += result.reward;
                        episodes += 1;
                        window.2.push(returns[i]);
                        if result.info.end == Some(EndReason::Success)
                            || result.info.captured_at.is_some()
                        {
                            window.3 += 1;
                        }
                        if result.info.enclose_start_error.is_some() {
                            window.4 += 1;
                        }
                        if let Some(end) = result.info.end {
                            ends.add(
                                end,
                                result.info.enclose_start_error.is_some(),
                                result.info.captured_at.is_some(),
                            );
                        }
                        returns[i] = 0.0;
                    } else {
                        returns[i] += result.reward;
                    }
                    if (result.terminated || result.truncated || result.info.end.is_some())
                        && let Some(state) = expert_states.get_mut(i)
                    {
                        *state = ScriptedState::default();
                    }
                    if i >= config.demonstrators {
                        if result.terminated || result.truncated {
                            roll_in[i] = draw_roll_in(&mut rng, &hand_over);
                            guided[i] = roll_in[i];
                        } else {
                            roll_in[i] = roll_in[i].saturating_sub(1);
                        }
                    }
                    let next = step.reset_observations[i]
                        .as_deref()
                        .unwrap_or(&result.observation);
                    observations[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(next);
                }
                phase = (phase + 1) % repeat;
                env_steps += n as u64;
                window.1 += n as u64;
                metrics::counter!("capture_actor_env_steps_total").increment(n as u64);
                if pending.count() >= config.insert_batch {
                    let full = std::mem::replace(
                        &mut pending,
                        Transitions::with_extras(OBS_DIM, ACT_DIM, extras_dim, config.insert_batch),
                    );
                    thread_outbox.push(full, config.local_buffer, &thread_stop);
                }
                if window.0.elapsed() >= Duration::from_secs(1) {
                    let finished = window.2.len();
                    metrics::gauge!("capture_actor_env_steps_per_second")
                        .set(window.1 as f64 / window.0.elapsed().as_secs_f64());
                    if finished > 0 {
                        metrics::gauge!("capture_actor_episode_return")
                            .set(window.2.iter().sum::<f64>() / finished as f64);
                        metrics::gauge!("capture_actor_success_rate")
                            .set(window.3 as f64 / finished as f64);
                        metrics::gauge!("capture_actor_enclose_rate")
                            .set(window.4 as f64 / finished as f64);
                    }
                    status.send_replace(ActorStatus {
                        env_steps,
                        episodes,
                        mean_return: (finished > 0)
                            .then(|| window.2.iter().sum::<f64>() / finished as f64),
                        success_rate: (finished > 0).then(|| window.3 as f64 / finished as f64),
                        enclose_rate: (finished > 0).then(|| window.4 as f64 / finished as f64),
                        env_steps_per_s: window.1 as f64 / window.0.elapsed().as_secs_f64(),
                        weights_version: if warm {
                            policy.as_ref().map_or(0, |(v, _)| *v)
                        } else {
                            0
                        },
                        inserted: thread_inserted.load(Ordering::Relaxed),
                        replay_size: thread_size.load(Ordering::Relaxed),
                        backpressure_s: thread_outbox.waited_ns.load(Ordering::Relaxed) as f64
                            * 1e-9,
                        ends,
                        demonstration_ends,
                        guided_ends,
                        handed_over_ends,
                        expert_env_steps,
                        roll_in_horizon: hand_over.horizon(),
                    });
                    window = (Instant::now(), 0, Vec::new(), 0, 0);
                }
            }
            if pending.count() > 0 {
                thread_outbox.push(pending, config.local_buffer, &thread_stop);
            }
            // The last window may be shorter than a second: report the final counters.
            status.send_modify(|s| {
                s.env_steps = env_steps;
                s.episodes = episodes;
                s.ends = ends;
                s.demonstration_ends = demonstration_ends;
                s.guided_ends = guided_ends;
                s.handed_over_ends = handed_over_ends;
                s.expert_env_steps = expert_env_steps;
            });
            Ok(())
        })
        .map_err(|e| ActorError::Thread(e.to_string()))?;

    let finished = tokio::task::spawn_blocking(move || worker.join());
    tokio::pin!(finished);
    let early = tokio::select! {
        _ = shutdown => None,
        joined = &mut finished => Some(joined),
    };
    stop.store(true, Ordering::Relaxed);
    let joined = match early {
        Some(joined) => joined,
        None => finished.await,
    }
    .map_err(|e| ActorError::Thread(e.to_string()))?;
    // Let the sender drain what is queued, briefly, then stop it.
    stop.store(true, Ordering::Relaxed);
    outbox.ready.notify_one();
    let mut sender = sender;
    let sent = tokio::time::timeout(Duration::from_secs(5), &mut sender).await;
    if sent.is_err() {
        // Dropping a JoinHandle leaves the task running: a sender still reconnecting to a
        // replay server that is gone would outlive the actor.
        sender.abort();
    }
    watcher.abort();
    // A sender the replay server refused stopped the environments: that is why they ended.
    if let Ok(Ok(Err(refused))) = sent {
        return Err(refused);
    }
    joined.map_err(|_| ActorError::Thread("the environment thread panicked".into()))?
}

impl Outbox {
    /// Queues `batch`, first waiting while `limit` transitions are already queued (unless
    /// the queue is empty, or `stop` is set).
    fn push(&self, batch: Transitions, limit: usize, stop: &AtomicBool) {
        let mut queue = self
            .queue
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let start = Instant::now();
        while self.queued.load(Ordering::Relaxed) >= limit as u64
            && !queue.is_empty()
            && !stop.load(Ordering::Relaxed)
        {
            // Wake the sender in case it sleeps, then wait for it to take a batch.
            self.ready.notify_one();
            queue = self
                .space
                .wait_timeout(queue, Duration::from_millis(100))
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
        self.waited_ns
            .fetch_add(start.elapsed().as_nanos() as u64, Ordering::Relaxed);
        self.queued
            .fetch_add(batch.count() as u64, Ordering::Relaxed);
        queue.push_back(batch);
        drop(queue);
        self.ready.notify_one();
    }

    fn pop(&self) -> Option<Transitions> {
        let mut queue = self
            .queue
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let batch = queue.pop_front()?;
        self.queued
            .fetch_sub(batch.count() as u64, Ordering::Relaxed);
        self.space.notify_all();
        Some(batch)
    }
}

/// The error to stop with when the replay server refused the actor's token (UNAUTHENTICATED:
/// none or an unknown one; PERMISSION_DENIED: a read-only one): retrying cannot mend that,
/// unlike a server that is down. `None` for every other failure.
fn token_refused(error: &ReplayError) -> Option<ActorError> {
    match error {
        ReplayError::Status(status)
            if matches!(
                status.code(),
                tonic::Code::Unauthenticated | tonic::Code::PermissionDenied
            ) =>
        {
            Some(ActorError::ReplayTokenRefused {
                code: status.code(),
                message: status.message().to_string(),
            })
        }
        _ => None,
    }
}

/// Sends queued batches over one insert stream; on failure reconnects with exponential
/// backoff (100 ms doubling to 5 s) and resends the batch it was holding. A token the replay
/// server refuses stops the actor instead ([`ActorError::ReplayTokenRefused`]): the sender
/// sets `stop`, so the environments end too.
async fn send_loop(
    config: ActorConfig,
    client_config: ClientConfig,
    outbox: Arc<Outbox>,
    replay_size: Arc<AtomicU64>,
    inserted: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> Result<(), ActorError> {
    let refuse = |refused: ActorError| -> Result<(), ActorError> {
        error!(error = %refused, "replay refused the actor's token; stopping");
        stop.store(true, Ordering::Relaxed);
        outbox.space.notify_all();
        Err(refused)
    };
    let mut delay = Duration::from_millis(100);
    let mut holding: Option<Transitions> = None;
    loop {
        let session = match ReplayClient::connect(client_config.clone()).await {
            Ok(mut client) => client.open_insert(config.max_in_flight).await,
            Err(error) => Err(error),
        };
        let mut session = match session {
            Ok(session) => {
                delay = Duration::from_millis(100);
                session
            }
            Err(error) => {
                if let Some(refused) = token_refused(&error) {
                    return refuse(refused);
                }
                if stop.load(Ordering::Relaxed)
                    && holding.is_none()
                    && outbox.queued.load(Ordering::Relaxed) == 0
                {
                    return Ok(());
                }
                warn!(%error, delay_ms = delay.as_millis() as u64, "replay unreachable; buffering locally");
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        loop {
            let batch = match holding.take().or_else(|| outbox.pop()) {
                Some(batch) => batch,
                None => {
                    if stop.load(Ordering::Relaxed) {
                        if let Ok(acks) = session.finish().await {
                            for ack in acks {
                                inserted.fetch_add(u64::from(ack.accepted), Ordering::Relaxed);
                                replay_size.store(ack.size, Ordering::Relaxed);
                            }
                        }
                        info!(
                            inserted = inserted.load(Ordering::Relaxed),
                            "actor sender stopped"
                        );
                        return Ok(());
                    }
                    let _ =
                        tokio::time::timeout(Duration::from_millis(200), outbox.ready.notified())
                            .await;
                    continue;
                }
            };
            match session.send(batch.to_proto()).await {
                Ok(ack) => {
                    if let Some(ack) = ack {
                        inserted.fetch_add(u64::from(ack.accepted), Ordering::Relaxed);
                        replay_size.store(ack.size, Ordering::Relaxed);
                    }
                }
                Err(error) => {
                    if let Some(refused) = token_refused(&error) {
                        return refuse(refused);
                    }
                    warn!(%error, "insert stream broke; reconnecting");
                    holding = Some(batch);
                    break;
                }
            }
        }
    }
}
