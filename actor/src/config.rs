//! The actor's configuration.

use capture_agent::{Backend, OacConfig};
use capture_planner::PlannerKind;
use capture_replay::client::ClientConfig;
use capture_replay::tls::ClientTls;
use capture_sim::task::TaskConfig;
use serde::{Deserialize, Serialize};

use crate::ActorError;
use crate::hand_over::RollInCurriculum;
use crate::policy::BasePolicyConfig;
use crate::weights::WeightsSource;

/// Which labelled transitions (`ActorConfig::expert_labels`) count in the behaviour-cloning
/// term.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelRows {
    /// Every transition: the scripted controller's command in the policy's own states too, as
    /// in DAgger (Ross et al. 2011).
    #[default]
    All,
    /// Only the transitions the scripted controller acted in (a demonstrator's, or a guided
    /// roll-in's before the hand-over); the policy's own transitions carry weight 0, so the
    /// term regularises towards the demonstrations alone, as in TD3+BC (Fujimoto and Gu 2021)
    /// on the expert's data.
    Expert,
}

impl std::str::FromStr for LabelRows {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "all" => Ok(Self::All),
            "expert" => Ok(Self::Expert),
            other => Err(format!("unknown label rows `{other}`: use all or expert")),
        }
    }
}

/// Everything an actor needs; every field has a typed default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorConfig {
    /// Replay server, `http://host:port`.
    pub replay: String,
    /// Write token for inserts.
    pub replay_token: Option<String>,
    /// CA to trust when the replay server serves TLS (`[replay_tls]`: `ca`, optional
    /// `domain`); `replay` is then `https://host:port`. Default none: plaintext.
    pub replay_tls: Option<ClientTls>,
    /// Parameters service (the learner), `http://host:port`.
    pub parameters: String,
    /// Token for the parameters service (its read token suffices).
    pub parameters_token: Option<String>,
    /// CA to trust when the parameters service serves TLS (`[parameters_tls]`: `ca`,
    /// optional `domain`); `parameters` is then `https://host:port`. Default none.
    pub parameters_tls: Option<ClientTls>,
    /// Environments stepped together (K).
    pub envs: usize,
    /// Worker threads for the environments.
    pub threads: usize,
    /// Base seed; environment i of episode e draws `vec_env::episode_seed(seed, i, e)`.
    pub seed: u64,
    /// Scenario to draw episodes from.
    pub scenario: String,
    pub task: TaskConfig,
    /// Where the environments take the capture pose g from: `network` (§3.2) or `analytic`.
    pub planner: PlannerKind,
    /// Weights of the planning network (absent: the shipped `planner/planner.safetensors`).
    pub planner_weights: Option<std::path::PathBuf>,
    /// OAC settings used for exploration (β_UB, δ) and the warm-up count.
    pub oac: OacConfig,
    /// What computes the exploratory actions: `fused` (the hand-written CPU kernels) or
    /// `candle` (on `capture_agent::default_device()`). Both draw the same noise and act
    /// alike to float rounding.
    pub backend: Backend,
    /// Transitions per insert batch.
    pub insert_batch: usize,
    /// Insert batches in flight before the actor waits (backpressure).
    pub max_in_flight: usize,
    /// Largest number of transitions queued locally for the replay server. Beyond it the
    /// environments wait: this is how the replay's rate limiter paces the actor, and how an
    /// actor rides out a replay restart without losing a transition.
    pub local_buffer: usize,
    /// Stop after this many environment steps (none: run until shut down).
    pub max_env_steps: Option<u64>,
    /// How many of the `envs` environments (the first ones) are demonstrators: they act with
    /// the scripted controller (`capture_sim::task::scripted`) instead of the policy, warm-up
    /// included, and stream their transitions like the others, so the replay holds approaches
    /// and captures the random warm-up almost never produces (learning from demonstrations,
    /// as in DDPGfD and SACfD). Their episodes are counted apart in `ActorStatus`. Default 0.
    pub demonstrators: usize,
    /// Whether every transition carries an expert label in the replay's extras
    /// (`capture_agent::expert_extras_dim`: â, then its weight w = 1): what the scripted
    /// controller commands in the transition's state, computed beside the policy in each
    /// environment (DAgger, Ross et al. 2011), and the action itself in a demonstrator's.
    /// The replay must store `act_dim + 1` extras. The label never enters the observation.
    /// Needs an action space that is not a residual on the scripted controller. With
    /// `base_policy` the label is 0 instead, the base's own action, and no scripted
    /// controller runs. Default false.
    pub expert_labels: bool,
    /// Which of the labelled transitions count in the behaviour-cloning term
    /// ([`LabelRows`]). Default `all`.
    pub label_rows: LabelRows,
    /// Guided roll-ins (Jump-Start RL, Uchendu et al. 2023): at the start of half of the
    /// policy environments' episodes a roll-in length h is drawn uniformly from
    /// `0..=roll_in_steps` decisions, for which the scripted controller acts before the policy
    /// takes over, so that the policy also starts from the states late in the task (near the
    /// capture pose) that it does not reach yet by itself. Such episodes are counted apart
    /// (`ActorStatus::guided_ends`). 0 (the default) turns roll-ins off. Needs an action space
    /// that is not a residual.
    pub roll_in_steps: usize,
    /// Share of the policy environments' episodes that begin with a guided roll-in, in
    /// [0, 1]. Default 0.5.
    pub roll_in_fraction: f64,
    /// Moves the hand-over point back as the policy learns to finish from it
    /// (`crate::hand_over`): h is then drawn from a band below the present horizon, which
    /// starts at `roll_in_steps`. Default none: h uniform in `0..=roll_in_steps`.
    pub roll_in_curriculum: Option<RollInCurriculum>,
    /// A frozen network the policy's action is a residual on ([`BasePolicyConfig`]): the
    /// environments apply clamp(base + k·a, −1, 1) and the replay stores a. Default none:
    /// the policy's action is applied as it is. Needs no demonstrators or roll-ins (their
    /// actions are not residuals), `label_rows = all` and an action space that is not a
    /// residual on the scripted controller; with `expert_labels` every row's label is a
    /// residual of 0, the base's own action.
    pub base_policy: Option<BasePolicyConfig>,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            replay: "http://127.0.0.1:50051".into(),
            replay_token: None,
            replay_tls: None,
            parameters: "http://127.0.0.1:50052".into(),
            parameters_token: None,
            parameters_tls: None,
            envs: 4,
            threads: 2,
            seed: 0,
            scenario: "random".into(),
            task: TaskConfig::default(),
            planner: PlannerKind::default(),
            planner_weights: None,
            oac: OacConfig::oac_reference(),
            backend: Backend::Fused,
            insert_batch: 256,
            max_in_flight: 4,
            local_buffer: 4096,
            max_env_steps: None,
            demonstrators: 0,
            expert_labels: false,
            label_rows: LabelRows::All,
            roll_in_steps: 0,
            roll_in_fraction: 0.5,
            roll_in_curriculum: None,
            base_policy: None,
        }
    }
}

impl ActorConfig {
    /// How to reach the replay server: address, token and TLS trust.
    pub fn replay_client(&self) -> ClientConfig {
        let mut client = ClientConfig::new(self.replay.clone());
        client.token = self.replay_token.clone();
        client.tls = self.replay_tls.clone();
        client
    }

    /// Where weights come from: address, token and TLS trust, with the CA file read.
    pub fn weights_source(&self) -> Result<WeightsSource, ActorError> {
        WeightsSource::new(
            &self.parameters,
            self.parameters_token.as_deref(),
            self.parameters_tls.as_ref(),
        )
    }
}
