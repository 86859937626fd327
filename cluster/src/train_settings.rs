//! The settings of one training run in this process (`capture train`'s flags, resolved), and
//! the [`Training`] and run manifest (`config.json`) they make: the agent's hyperparameters from
//! the preset, the recipe and the overrides; the replay, learner and actor configs; the
//! periodic evaluation; and the checks that a resumed run keeps its action space and base.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use capture_actor::ActorConfig;
use capture_actor::policy::{BasePolicyConfig, MAX_ACTION_REPEAT};
use capture_agent::{OacConfig, Preset};
use capture_learner::{Backend, LearnerConfig};
use capture_planner::PlannerKind;
use capture_replay::config::ReplayConfig;
use capture_sim::CapturePlanner;
use capture_sim::task::{ACT_DIM, OBS_DIM, TaskConfig};
use serde::Serialize;

use crate::{ClusterError, PeriodicEvaluation, Recipe, RecipeName, Training, run_config};

/// Everything a run in this process is made from. `capture train` fills it from its flags;
/// [`TrainSettings::prepare`] turns it into the [`Training`] to run.
#[derive(Debug, Clone)]
pub struct TrainSettings {
    /// The run directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoints.
    pub resume: bool,
    /// The env-step budget.
    pub env_steps: u64,
    /// The hyperparameter set the overrides below apply to.
    pub preset: Preset,
    /// β_UB = δ = 0: SAC.
    pub sac: bool,
    /// β_UB (`None`: the preset's).
    pub beta_ub: Option<f64>,
    /// The discount of one control period (`None`: the preset's).
    pub gamma: Option<f64>,
    pub policy_lr: Option<f64>,
    pub critic_lr: Option<f64>,
    /// The temperature α at the start (`None`: the preset's).
    pub initial_alpha: Option<f64>,
    /// Env steps of uniform random actions before the policy acts (`None`: the preset's).
    pub warmup_steps: Option<usize>,
    /// The recipe named, and its choices after the overrides.
    pub recipe_name: RecipeName,
    pub recipe: Recipe,
    /// Environments the actor steps.
    pub envs: usize,
    pub learner_backend: Backend,
    pub actor_backend: Backend,
    /// The training scenario (`random`, a target type, or a named scenario).
    pub scenario: String,
    /// Learner updates per env step.
    pub updates_per_step: f64,
    /// Wall-clock time between the periodic evaluations.
    pub eval_every: Duration,
    /// The evaluations' `--scenarios` set and episodes per target type.
    pub eval_scenarios: String,
    pub eval_episodes: usize,
    pub seed: u64,
    /// The task the evaluations score; the actors train on it without the end on success,
    /// in the recipe's action space.
    pub task: TaskConfig,
    pub planner_kind: PlannerKind,
    pub planner_weights: Option<PathBuf>,
    /// A learner blob the weights start from, with log σ_T and α set where given.
    pub init_from: Option<PathBuf>,
    pub init_log_std: Option<f64>,
    pub init_alpha: Option<f64>,
    /// A frozen learner checkpoint the policy is a residual on, its weight k and the control
    /// periods each residual is held for.
    pub base_policy: Option<PathBuf>,
    pub base_scale: f64,
    pub action_repeat: usize,
}

/// The resolved configuration, written to `config.json` in the run directory (the run
/// manifest [`run_config`] reads back).
#[derive(Debug, Serialize)]
struct RunConfig<'a> {
    preset: &'a str,
    sac: bool,
    /// The recipe named on the command line, and its choices after the flags' overrides.
    recipe: RecipeName,
    resolved_recipe: Recipe,
    /// Environments acting with the scripted controller.
    demonstrators: usize,
    /// Whether every transition carries the scripted controller's action as a label.
    expert_labels: bool,
    env_steps: u64,
    envs: usize,
    scenario: &'a str,
    /// The `--scenarios` set of the periodic evaluations.
    eval_scenarios: &'a str,
    updates_per_step: f64,
    seed: u64,
    oac: &'a OacConfig,
    learner_backend: Backend,
    actor_backend: Backend,
    /// The task the evaluations score.
    task: &'a TaskConfig,
    /// The task the actor trains on.
    train_task: &'a TaskConfig,
    planner: PlannerKind,
    planner_weights: Option<&'a std::path::Path>,
    replay: &'a ReplayConfig,
    /// The learner blob the run's weights started from (`--init-from`), if any.
    init_from: Option<&'a std::path::Path>,
    /// `--init-log-std` and `--init-alpha`, applied to the `init_from` blob.
    init_log_std: Option<f64>,
    init_alpha: Option<f64>,
    /// The frozen network the policy is a residual on (`--base-policy`), if any:
    /// `capture evaluate --checkpoint` reads it from here.
    base_policy: Option<&'a BasePolicyConfig>,
}

fn refuse(message: String) -> ClusterError {
    ClusterError::Run(message)
}

impl TrainSettings {
    /// `oac` or `sac`: the policy's name in the evaluation files and plots.
    pub fn label(&self) -> &'static str {
        if self.sac { "sac" } else { "oac" }
    }

    /// The agent's hyperparameters: the preset's, with the recipe's choices and the overrides.
    pub fn oac(&self) -> Result<OacConfig, ClusterError> {
        let recipe = &self.recipe;
        let mut oac = self.preset.config();
        oac.seed = self.seed;
        if self.sac {
            oac.beta_ub = 0.0;
            oac.delta = 0.0;
        } else {
            oac.beta_ub = self.beta_ub.unwrap_or(oac.beta_ub);
            oac.delta = recipe.delta;
        }
        oac.target_entropy = Some(recipe.target_entropy);
        // One transition spans `action_repeat` control periods.
        oac.gamma = self
            .gamma
            .unwrap_or(oac.gamma)
            .powi(self.action_repeat.clamp(1, MAX_ACTION_REPEAT) as i32);
        oac.policy_lr = self.policy_lr.unwrap_or(oac.policy_lr);
        oac.critic_lr = self.critic_lr.unwrap_or(oac.critic_lr);
        oac.initial_log_std = recipe.initial_log_std;
        oac.initial_alpha = self.initial_alpha.unwrap_or(oac.initial_alpha);
        oac.critic_burn_in_updates = recipe.critic_burn_in_updates;
        oac.warmup_steps = self.warmup_steps.unwrap_or(oac.warmup_steps);
        oac.action_penalty = recipe.action_penalty;
        oac.bc_weight = recipe.bc_weight;
        oac.validate()?;
        Ok(oac)
    }

    /// The run these settings make, with its manifest written to `out/config.json`: refused
    /// where they contradict each other, where `out` holds a run and `resume` is not set (or
    /// holds none and it is), or where a resumed run would change its action space or base.
    /// `planner` plans g for the periodic evaluations.
    pub fn prepare(&self, planner: Arc<dyn CapturePlanner>) -> Result<Training, ClusterError> {
        let recipe = self.recipe;
        let oac = self.oac()?;
        if recipe.expert_labels && recipe.residual_scale != 0.0 {
            return Err(refuse(
                "--expert-labels labels the policy's own action space, so it needs \
                 --residual-scale 0"
                    .into(),
            ));
        }
        let base_policy = match &self.base_policy {
            Some(weights) => Some(BasePolicyConfig {
                weights: weights.clone(),
                hidden_sizes: run_config::oac_config_for(weights)?.hidden_sizes,
                scale: self.base_scale,
                action_repeat: self.action_repeat,
            }),
            None => None,
        };
        let checkpoints = self.out.join("checkpoints");
        let mut task = self.task.clone();
        task.action.arm = recipe.arm_action;
        task.action.residual_scale = recipe.residual_scale;
        task.action.residual_bound = recipe.residual_bound;
        let train_task = TaskConfig {
            end_on_success: false,
            ..task.clone()
        };
        // A transition spans `action_repeat` environment steps.
        let mut replay = crate::spec::training_replay(
            &oac,
            self.updates_per_step * self.action_repeat as f64,
            self.seed,
        );
        if recipe.expert_labels {
            replay.extras_dim =
                capture_agent::expert_extras_dim(capture_agent::CAPTURE_DIMS) as u32;
        }
        replay.checkpoint.dir = Some(checkpoints.join("replay"));
        replay.checkpoint.interval_secs = 600;
        if self.resume {
            self.check_resume(&base_policy, &train_task)?;
        }
        let run_config = RunConfig {
            preset: self.preset.name(),
            sac: self.sac,
            recipe: self.recipe_name,
            resolved_recipe: recipe,
            demonstrators: recipe.demonstrators,
            expert_labels: recipe.expert_labels,
            env_steps: self.env_steps,
            envs: self.envs,
            scenario: &self.scenario,
            eval_scenarios: &self.eval_scenarios,
            updates_per_step: self.updates_per_step,
            seed: self.seed,
            oac: &oac,
            learner_backend: self.learner_backend,
            actor_backend: self.actor_backend,
            task: &task,
            train_task: &train_task,
            planner: self.planner_kind,
            planner_weights: self.planner_weights.as_deref(),
            replay: &replay,
            init_from: self.init_from.as_deref(),
            init_log_std: self.init_log_std,
            init_alpha: self.init_alpha,
            base_policy: base_policy.as_ref(),
        };
        let manifest = serde_json::to_string(&run_config)
            .map_err(|e| refuse(format!("cannot write the run manifest: {e}")))?;
        let learner = LearnerConfig {
            checkpoint_metadata: std::collections::BTreeMap::from([(
                capture_agent::checkpoint_state::RUN_CONFIG_KEY.to_owned(),
                manifest,
            )]),
            oac: oac.clone(),
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
            checkpoint_dir: Some(checkpoints.join("learner")),
            backend: self.learner_backend,
            expert_labels: recipe.expert_labels,
            initial_weights: self.init_from.clone(),
            warm_start_log_std: self.init_log_std,
            warm_start_alpha: self.init_alpha,
            ..LearnerConfig::default()
        };
        let actor = ActorConfig {
            envs: self.envs,
            threads: 2,
            seed: self.seed,
            scenario: self.scenario.clone(),
            task: train_task.clone(),
            planner: self.planner_kind,
            planner_weights: self.planner_weights.clone(),
            oac: oac.clone(),
            backend: self.actor_backend,
            demonstrators: recipe.demonstrators,
            expert_labels: recipe.expert_labels,
            label_rows: recipe.label_rows,
            roll_in_steps: recipe.roll_in_steps,
            roll_in_fraction: recipe.roll_in_fraction,
            roll_in_curriculum: recipe.roll_in_curriculum,
            base_policy: base_policy.clone(),
            ..ActorConfig::default()
        };
        let training = Training {
            out: self.out.clone(),
            resume: self.resume,
            env_steps: self.env_steps,
            replay: replay.clone(),
            learner,
            actor,
            evaluation: Some(PeriodicEvaluation {
                every: self.eval_every,
                scenarios: self.eval_scenarios.clone(),
                episodes: self.eval_episodes,
                seed: self.seed,
                label: self.label().into(),
                task: task.clone(),
                oac: oac.clone(),
                base: base_policy.clone(),
                planner,
            }),
        };
        training.prepare(&run_config)?;
        Ok(training)
    }

    /// A resumed run's policy acts in the action space, and on the base, it was trained with.
    fn check_resume(
        &self,
        base_policy: &Option<BasePolicyConfig>,
        train_task: &TaskConfig,
    ) -> Result<(), ClusterError> {
        let manifest = self.out.join("config.json");
        let before = run_config::base_policy_for(&manifest)?;
        if &before != base_policy {
            return Err(refuse(format!(
                "{} was trained on the base policy {before:?}; resume it with the same \
                 --base-policy and --base-scale, not {base_policy:?}",
                self.out.display(),
            )));
        }
        if let Some(before) = run_config::action_config_for(&manifest)?
            && before != train_task.action
        {
            return Err(refuse(format!(
                "{} was trained with the action space {before:?}; resume it with the same \
                 (--arm-action or [task.action]), not {:?}",
                self.out.display(),
                train_task.action
            )));
        }
        Ok(())
    }
}
