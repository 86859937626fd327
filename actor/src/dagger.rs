//! [`Dagger`]: behaviour cloning of the scripted controller in rounds, DAgger style (Ross et
//! al. 2011). Round 0 is the controller's own episodes; in round r a share β^r of the episodes
//! is still the controller's and the rest the policy's, and in every episode, whoever acts,
//! the controller labels each state with what it would command there
//! ([`capture_sim::task::labelled`]). The rows of all rounds are kept, and after each round
//! the policy is fitted to all of them ([`capture_agent::cloning::Cloning`]).
//!
//! No RL term enters: this tells whether the network can learn the controller's mapping from
//! the paper's state at all, and its weights are the "BC" of "BC, then RL". Every env step,
//! the controller's and the policy's, is counted.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use candle_core::Tensor;
use capture_agent::cloning::{Cloning, ErrorSums, LabelledBatch};
use capture_agent::{Backend, Dims, Learner, OacConfig};
use capture_planner::PlannerKind;
use capture_sim::CapturePlanner;
use capture_sim::task::labelled::{
    LabelledEnd, LabelledOptions, LabelledRows, run_labelled_episode,
};
use capture_sim::task::scripted::ScriptedController;
use capture_sim::task::{ACT_DIM, CaptureEnv, OBS_DIM, ScenarioSpec, TaskConfig, scenario};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::ActorError;
use crate::policy::DeterministicPolicy;

/// One episode of a round: its index, how it ended and its labelled rows.
type Episode = (usize, LabelledEnd, LabelledRows);

/// Everything a DAgger run is set up with.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DaggerConfig {
    /// The task the episodes run in (its action space is the policy's).
    pub task: TaskConfig,
    /// Scenario the training poses are drawn from.
    pub scenario: String,
    pub planner: PlannerKind,
    pub planner_weights: Option<std::path::PathBuf>,
    /// Network sizes and the seed of the initial weights (only the policy is trained).
    pub oac: OacConfig,
    /// Episodes per round.
    pub episodes_per_round: usize,
    /// β: the share of round r's episodes that the controller acts is β^r (round 0: all).
    pub beta: f64,
    /// Adam steps of behaviour cloning after each round, on all rows so far.
    pub updates_per_round: usize,
    /// Learning rate of behaviour cloning.
    pub lr: f64,
    /// Rows per Adam step.
    pub batch_size: usize,
    /// Whether the controller labels (and demonstrates) as the teacher
    /// (`ScriptedController::teacher`: no pull back onto its planned segment, waypoints count
    /// as passed) instead of as it runs on its own.
    pub teacher: bool,
    /// Noise on what the controller does in its own episodes (DART; its rows keep the clean
    /// label), and where the policy takes over in its own.
    pub episodes: LabelledOptions,
    /// Threads that run episodes side by side, and that the fits use.
    pub threads: usize,
    /// Who takes the fits' Adam steps: the fused CPU kernels or candle's autograd. Both draw
    /// the same minibatches and compute the same gradients.
    #[serde(default)]
    pub backend: Backend,
    /// Whether the fits run on observations standardised by the first fit's rows
    /// ([`Cloning::standardize_inputs`]; the checkpoint is the same function of the raw state).
    #[serde(default)]
    pub standardize_inputs: bool,
    /// Seed of the training poses, of who acts in each episode and of the minibatches.
    pub seed: u64,
}

impl DaggerConfig {
    fn validate(&self) -> Result<(), ActorError> {
        if self.episodes_per_round == 0 || self.threads == 0 || self.batch_size == 0 {
            return Err(ActorError::Config(
                "DAgger needs episodes_per_round, threads and batch_size above 0".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.beta) {
            return Err(ActorError::Config(format!(
                "beta ({}) must be in [0, 1]",
                self.beta
            )));
        }
        self.episodes.validate().map_err(ActorError::Config)?;
        if self.task.action.residual() {
            return Err(ActorError::Config(
                "DAgger labels the policy's own action space: the task must have residual_scale 0"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// What one round did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RoundReport {
    pub round: usize,
    /// Episodes the controller acted in, and how many captured.
    pub expert_episodes: usize,
    pub expert_captured: usize,
    /// Episodes the policy acted in, and how many captured.
    pub policy_episodes: usize,
    pub policy_captured: usize,
    /// Of the policy's episodes, those a finger's touch in the approach ended.
    pub policy_finger_contacts: usize,
    /// Of the policy's episodes, those in which it took over from the controller (all of
    /// them with a hand-over distance of 0).
    pub policy_handed_over: usize,
    /// Median distance of the grasp centre from g at the end of the policy's episodes, m.
    pub policy_median_end_d_p: Option<f64>,
    /// The policy's per-entry error Σ w (tanh μ_T − â)² / Σ w on this round's rows before it
    /// was fitted to them: on states it had not been trained on (DAgger's measure).
    pub error_on_new_rows: f64,
    /// The same on the rows of this round's episodes that the controller acted in (how well
    /// the fit carries over to the controller's motion at poses not seen), and on those the
    /// policy acted in (`None` without such episodes).
    pub error_on_new_expert_rows: Option<f64>,
    pub error_on_new_policy_rows: Option<f64>,
    /// Mean per-entry error over this round's fitting steps.
    pub fit_error: f64,
    /// Rows (= env steps) held after this round, and of them the controller's actions.
    pub rows: usize,
    pub env_steps: u64,
    pub expert_env_steps: u64,
    /// Adam steps so far.
    pub updates: u64,
}

/// A DAgger run in progress.
pub struct Dagger {
    config: DaggerConfig,
    spec: ScenarioSpec,
    planner: Arc<dyn CapturePlanner>,
    learner: Learner,
    cloning: Cloning,
    rows: LabelledRows,
    round: usize,
    env_steps: u64,
    expert_env_steps: u64,
}

impl std::fmt::Debug for Dagger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dagger")
            .field("round", &self.round)
            .field("rows", &self.rows.len())
            .finish_non_exhaustive()
    }
}

const DIMS: Dims = Dims {
    obs_dim: OBS_DIM,
    act_dim: ACT_DIM,
};

impl Dagger {
    /// A fresh policy (drawn from `config.oac.seed`) and no rows; `planner` is the one
    /// `config.planner` and `config.planner_weights` name, built by the caller.
    pub fn new(config: DaggerConfig, planner: Arc<dyn CapturePlanner>) -> Result<Self, ActorError> {
        config.validate()?;
        let spec = scenario::find(&config.scenario, &[])?;
        let learner = Learner::new(&config.oac, DIMS, &candle_core::Device::Cpu)?;
        let cloning = Cloning::on(
            config.backend,
            config.threads,
            &learner,
            config.lr,
            config.batch_size,
            config.seed,
        )?
        .standardize_inputs(config.standardize_inputs);
        Ok(Self {
            config,
            spec,
            planner,
            learner,
            cloning,
            rows: LabelledRows::default(),
            round: 0,
            env_steps: 0,
            expert_env_steps: 0,
        })
    }

    /// The learner whose policy is being cloned (its blob is the checkpoint).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// Runs the next round's episodes (calling `on_episode` after each, from the thread that
    /// ran it) and fits the policy to every row so far.
    pub fn run_round(
        &mut self,
        on_episode: &(dyn Fn(&LabelledEnd) + Sync),
    ) -> Result<RoundReport, ActorError> {
        let round = self.round;
        let n = self.config.episodes_per_round;
        let beta = self.config.beta.powi(round as i32);
        // Who acts in each episode, drawn from the seed alone.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            self.config.seed ^ (round as u64).wrapping_mul(0x9E37_79B9),
        );
        let by_expert: Vec<bool> = (0..n)
            .map(|_| round == 0 || rng.random_bool(beta))
            .collect();
        let blob = self.learner.actor_bytes()?;
        let next = AtomicUsize::new(0);
        let threads = self.config.threads.min(n);
        let results: Vec<Result<Vec<Episode>, ActorError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    let (next, by_expert, blob) = (&next, &by_expert, &blob);
                    let (config, spec, planner) = (&self.config, &self.spec, &self.planner);
                    scope.spawn(move || -> Result<_, ActorError> {
                        let mut env =
                            CaptureEnv::with_planner(config.task.clone(), planner.clone())?;
                        let mut policy =
                            DeterministicPolicy::from_bytes(blob.clone(), &config.oac, DIMS)?;
                        let expert = if config.teacher {
                            ScriptedController::teacher()
                        } else {
                            ScriptedController::default()
                        };
                        let mut done = Vec::new();
                        loop {
                            let j = next.fetch_add(1, Ordering::Relaxed);
                            if j >= by_expert.len() {
                                return Ok(done);
                            }
                            let seed = capture_sim::task::vec_env::episode_seed(
                                config.seed,
                                round,
                                j as u64,
                            );
                            let mut rows = LabelledRows::default();
                            let actor: Option<&mut dyn capture_sim::task::evaluate::Controller> =
                                if by_expert[j] {
                                    None
                                } else {
                                    Some(&mut policy)
                                };
                            let end = run_labelled_episode(
                                &mut env,
                                &expert,
                                actor,
                                &config.episodes,
                                spec,
                                seed,
                                &mut rows,
                            )?;
                            on_episode(&end);
                            done.push((j, end, rows));
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(ActorError::Thread("a DAgger worker panicked".into()))
                    })
                })
                .collect()
        });
        let mut episodes = Vec::with_capacity(n);
        for result in results {
            episodes.extend(result?);
        }
        // In episode order, so that a seed gives the same rows whatever the threads did.
        episodes.sort_by_key(|(j, _, _)| *j);
        let (mut expert_rows, mut policy_rows) = (LabelledRows::default(), LabelledRows::default());
        let mut report = RoundReport {
            round,
            expert_episodes: 0,
            expert_captured: 0,
            policy_episodes: 0,
            policy_captured: 0,
            policy_finger_contacts: 0,
            policy_handed_over: 0,
            policy_median_end_d_p: None,
            error_on_new_rows: 0.0,
            error_on_new_expert_rows: None,
            error_on_new_policy_rows: None,
            fit_error: 0.0,
            rows: 0,
            env_steps: 0,
            expert_env_steps: 0,
            updates: 0,
        };
        let mut end_distances = Vec::new();
        for (_, end, mut rows) in episodes {
            self.env_steps += end.steps as u64;
            if end.by_expert {
                self.expert_env_steps += end.steps as u64;
                report.expert_episodes += 1;
                report.expert_captured += usize::from(end.success);
            } else {
                // The controller's steps before the hand-over are its actions too.
                self.expert_env_steps += end.handed_over_at.unwrap_or(end.steps) as u64;
                report.policy_handed_over += usize::from(end.handed_over_at.is_some());
                report.policy_episodes += 1;
                report.policy_captured += usize::from(end.success);
                report.policy_finger_contacts +=
                    usize::from(end.end == Some(capture_sim::task::EndReason::FingerContact));
                end_distances.push(end.end_d_p);
            }
            if end.by_expert {
                expert_rows.append(&mut rows);
            } else {
                policy_rows.append(&mut rows);
            }
        }
        // The errors before the fit: on the controller's rows, the policy's, and all new ones.
        let expert_sums = ErrorSums::of(&self.learner, batch(&expert_rows))?;
        let policy_sums = ErrorSums::of(&self.learner, batch(&policy_rows))?;
        report.error_on_new_expert_rows = (!expert_rows.is_empty()).then(|| expert_sums.error());
        report.error_on_new_policy_rows = (!policy_rows.is_empty()).then(|| policy_sums.error());
        report.error_on_new_rows = expert_sums.plus(policy_sums).error();
        self.rows.append(&mut expert_rows);
        self.rows.append(&mut policy_rows);
        end_distances.sort_by(f64::total_cmp);
        report.policy_median_end_d_p = end_distances.get(end_distances.len() / 2).copied();
        report.fit_error = self.cloning.fit(
            &self.learner,
            batch(&self.rows),
            self.config.updates_per_round,
        )?;
        report.rows = self.rows.len();
        report.env_steps = self.env_steps;
        report.expert_env_steps = self.expert_env_steps;
        report.updates = self.cloning.updates();
        self.round += 1;
        Ok(report)
    }
}

impl Dagger {
    /// `updates` more Adam steps on every row so far, the learning rate annealed from the
    /// rounds' rate to `lr_end` along half a cosine ([`Cloning::fit_annealed`]); returns the
    /// mean per-entry error before each step, as a round's `fit_error`. With β = 1 (pure
    /// behaviour cloning) the rounds' own fits change no row, so a short fit per round and one
    /// long annealed fit at the end give the policy the data's whole worth.
    pub fn final_fit(&mut self, updates: usize, lr_end: f64) -> Result<f64, ActorError> {
        Ok(self
            .cloning
            .fit_annealed(&self.learner, batch(&self.rows), updates, lr_end)?)
    }

    /// Rows so far.
    pub fn rows(&self) -> usize {
        self.rows.len()
    }

    /// Writes every row so far to `path` as safetensors: `obs` [n, OBS_DIM], `expert_action`
    /// and `expert_weight` [n, ACT_DIM], f32. [`Dagger::load_rows`] reads it back, so that a
    /// fit can be repeated on the same rows without running their episodes again.
    pub fn save_rows(&self, path: &Path) -> Result<(), ActorError> {
        let failed = |e: candle_core::Error| ActorError::Rows {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let n = self.rows.len();
        let device = candle_core::Device::Cpu;
        let tensors = std::collections::HashMap::from([
            (
                ROWS_OBS.to_string(),
                Tensor::from_slice(&self.rows.obs, (n, OBS_DIM), &device).map_err(failed)?,
            ),
            (
                ROWS_LABELS.to_string(),
                Tensor::from_slice(&self.rows.labels, (n, ACT_DIM), &device).map_err(failed)?,
            ),
            (
                ROWS_WEIGHTS.to_string(),
                Tensor::from_slice(&self.rows.weights, (n, ACT_DIM), &device).map_err(failed)?,
            ),
        ]);
        candle_core::safetensors::save(&tensors, path).map_err(failed)
    }

    /// Adds the rows of a file [`Dagger::save_rows`] wrote; returns how many. A file that is
    /// not one (other tensors, shapes or types) is refused and adds nothing.
    pub fn load_rows(&mut self, path: &Path) -> Result<usize, ActorError> {
        let refused = |message: String| ActorError::Rows {
            path: path.to_owned(),
            message,
        };
        let tensors = candle_core::safetensors::load(path, &candle_core::Device::Cpu)
            .map_err(|e| refused(e.to_string()))?;
        let column = |name: &str, width: usize| -> Result<Vec<f32>, ActorError> {
            let tensor = tensors
                .get(name)
                .ok_or_else(|| refused(format!("no `{name}` tensor")))?;
            match tensor.dims() {
                [_, w] if *w == width && tensor.dtype() == candle_core::DType::F32 => tensor
                    .flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .map_err(|e| refused(e.to_string())),
                dims => Err(refused(format!(
                    "`{name}` is {:?} {dims:?}, not f32 [rows, {width}]",
                    tensor.dtype()
                ))),
            }
        };
        let mut rows = LabelledRows {
            obs: column(ROWS_OBS, OBS_DIM)?,
            labels: column(ROWS_LABELS, ACT_DIM)?,
            weights: column(ROWS_WEIGHTS, ACT_DIM)?,
        };
        let n = rows.len();
        if rows.labels.len() != n * ACT_DIM || rows.weights.len() != n * ACT_DIM {
            return Err(refused(format!(
                "{n} observations but {} labels and {} weights",
                rows.labels.len() / ACT_DIM,
                rows.weights.len() / ACT_DIM
            )));
        }
        self.rows.append(&mut rows);
        Ok(n)
    }

    /// Adam steps of behaviour cloning so far, the final fit's included.
    pub fn updates(&self) -> u64 {
        self.cloning.updates()
    }

    /// The mean per-entry error of the policy over every row so far.
    pub fn error_on_rows(&self) -> Result<f64, ActorError> {
        Ok(ErrorSums::of(&self.learner, batch(&self.rows))?.error())
    }
}

/// The tensors of a rows file ([`Dagger::save_rows`]).
const ROWS_OBS: &str = "obs";
const ROWS_LABELS: &str = "expert_action";
const ROWS_WEIGHTS: &str = "expert_weight";

fn batch(rows: &LabelledRows) -> LabelledBatch<'_> {
    LabelledBatch {
        obs: &rows.obs,
        labels: &rows.labels,
        weights: &rows.weights,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use capture_sim::task::action::ArmAction;

    fn config(threads: usize) -> DaggerConfig {
        let mut task = TaskConfig::default();
        task.action.arm = ArmAction::JointVelocity;
        DaggerConfig {
            task,
            scenario: "random".into(),
            planner: PlannerKind::Analytic,
            planner_weights: None,
            oac: OacConfig {
                hidden_sizes: [32, 32],
                ..OacConfig::oac_reference()
            },
            episodes_per_round: 2,
            beta: 0.0,
            updates_per_round: 20,
            lr: 1e-3,
            batch_size: 32,
            teacher: true,
            episodes: LabelledOptions {
                expert_noise: capture_sim::task::labelled::ExpertNoise {
                    sigma: 0.2,
                    rho: 0.9,
                    quiet_m: 0.4,
                },
                hand_over_m: 0.0,
            },
            threads,
            standardize_inputs: false,
            backend: Backend::Fused,
            seed: 5,
        }
    }

    /// Round 0 is the controller's, round 1 (β = 0) the policy's; every env step is a row and
    /// is counted, the controller's apart; the rows do not depend on how many threads ran the
    /// episodes.
    #[test]
    fn rounds_count_every_step_and_do_not_depend_on_the_threads() {
        let planner = || capture_planner::build(PlannerKind::Analytic, None).expect("planner");
        let mut one = Dagger::new(config(1), planner()).expect("dagger");
        let mut two = Dagger::new(config(2), planner()).expect("dagger");
        let first = one.run_round(&|_| {}).expect("round 0");
        assert_eq!((first.expert_episodes, first.policy_episodes), (2, 0));
        assert_eq!(
            first.expert_captured, 2,
            "the controller captures: {first:?}"
        );
        assert_eq!(first.rows as u64, first.env_steps);
        assert_eq!(first.expert_env_steps, first.env_steps);
        assert!(first.error_on_new_policy_rows.is_none());
        let second = one.run_round(&|_| {}).expect("round 1");
        assert_eq!((second.expert_episodes, second.policy_episodes), (0, 2));
        assert_eq!(second.expert_env_steps, first.env_steps);
        assert!(second.env_steps > first.env_steps);
        assert_eq!(second.rows as u64, second.env_steps);
        assert!(second.error_on_new_policy_rows.is_some());
        assert_eq!(second.updates, 40);
        two.run_round(&|_| {}).expect("round 0");
        let again = two.run_round(&|_| {}).expect("round 1");
        assert_eq!(one.rows, two.rows);
        assert_eq!(again.env_steps, second.env_steps);

        let bad = DaggerConfig {
            beta: 1.5,
            ..config(1)
        };
        assert!(matches!(
            Dagger::new(bad, planner()),
            Err(ActorError::Config(_))
        ));
    }
}
