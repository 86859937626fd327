//! [`Learner`]: the trainable state (five networks, log α, three Adam optimisers, the noise RNG)
//! and its weight files. The update step itself is in `update.rs`.

use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Init, VarBuilder, VarMap};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::actor::Actor;
use crate::adam::Adam;
use crate::config::{Dims, OacConfig};
use crate::critic::Critic;
use crate::error::{AgentError, Result};
use crate::policy::Policy;
use crate::weights::{self, LOG_ALPHA, POLICY, Q1, Q1_TARGET, Q2, Q2_TARGET};

/// The OAC learner state. [`Learner::update`] takes a batch and returns metrics.
///
/// Update order (as Stable-Baselines3 and the torch reference benchmark): sample a ~ π(·|s),
/// temperature step, bootstrap target, critic step, policy step against the updated critics,
/// Polyak. Adam moments are not part of the weight files; a checkpoint
/// ([`Learner::checkpoint_bytes`]) carries them.
pub struct Learner {
    pub(crate) cfg: OacConfig,
    pub(crate) dims: Dims,
    pub(crate) device: Device,
    pub(crate) varmap: VarMap,
    pub(crate) policy: Policy,
    pub(crate) q1: Critic,
    pub(crate) q2: Critic,
    pub(crate) q1_target: Critic,
    pub(crate) q2_target: Critic,
    pub(crate) log_alpha: Var,
    pub(crate) policy_vars: Vec<Var>,
    pub(crate) critic_vars: Vec<Var>,
    pub(crate) target_pairs: Vec<(Var, Var)>,
    pub(crate) policy_opt: Adam,
    pub(crate) critic_opt: Adam,
    pub(crate) alpha_opt: Adam,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) target_entropy: f64,
    pub(crate) updates: u64,
    /// The gradients of the last update, by blob name, when [`Learner::record_gradients`]
    /// asked for them.
    pub(crate) last_gradients: Option<Vec<(String, Tensor)>>,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner")
            .field("cfg", &self.cfg)
            .field("dims", &self.dims)
            .field("device", &self.device)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

/// `names` with their variables, as an optimiser takes them.
pub(crate) fn named(names: &[String], vars: &[Var]) -> Vec<(String, Var)> {
    names.iter().cloned().zip(vars.iter().cloned()).collect()
}

/// The names of the networks' parameters, in [`weights`]' order.
pub(crate) fn parameter_names(networks: &[&str]) -> Vec<String> {
    networks
        .iter()
        .flat_map(|n| weights::network_parameter_names(n))
        .collect()
}

impl Learner {
    /// Fresh networks (seeded from `cfg.seed`), target critics equal to the online ones,
    /// α = `cfg.initial_alpha`.
    pub fn new(cfg: &OacConfig, dims: Dims, device: &Device) -> Result<Self> {
        cfg.validate()?;
        if dims.obs_dim == 0 || dims.act_dim == 0 {
            return Err(AgentError::Config(format!(
                "dims {dims:?} must be positive"
            )));
        }
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let hidden = cfg.hidden_sizes;
        let (obs, act) = (dims.obs_dim, dims.act_dim);
        let bounds = (cfg.log_std_min, cfg.log_std_max);
        let policy = Policy::new(obs, act, hidden, bounds, vb.pp(POLICY))?;
        let q1 = Critic::new(obs, act, hidden, vb.pp(Q1))?;
        let q2 = Critic::new(obs, act, hidden, vb.pp(Q2))?;
        let q1_target = Critic::new(obs, act, hidden, vb.pp(Q1_TARGET))?;
        let q2_target = Critic::new(obs, act, hidden, vb.pp(Q2_TARGET))?;
        varmap.get(
            1,
            LOG_ALPHA,
            Init::Const(cfg.initial_alpha.ln()),
            DType::F32,
            device,
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        weights::init_linear_uniform(&varmap, &mut rng)?;
        if let Some(log_std) = cfg.initial_log_std {
            weights::init_constant_policy_head(&varmap, act, log_std)?;
        }
        let (policy_names, critic_names) = (parameter_names(&[POLICY]), parameter_names(&[Q1, Q2]));
        let policy_vars = weights::vars(&varmap, &policy_names)?;
        let critic_vars = weights::vars(&varmap, &critic_names)?;
        let target_vars = weights::vars(&varmap, &parameter_names(&[Q1_TARGET, Q2_TARGET]))?;
        let target_pairs: Vec<(Var, Var)> = critic_vars.iter().cloned().zip(target_vars).collect();
        for (online, target) in &target_pairs {
            target.set(online.as_tensor())?;
        }
        let log_alpha = weights::vars(&varmap, &[LOG_ALPHA.to_owned()])?
            .pop()
            .ok_or_else(|| AgentError::Weights(format!("no variable {LOG_ALPHA}")))?;
        Ok(Self {
            policy_opt: Adam::new(named(&policy_names, &policy_vars), cfg.policy_lr)?,
            critic_opt: Adam::new(named(&critic_names, &critic_vars), cfg.critic_lr)?,
            alpha_opt: Adam::new(
                vec![(LOG_ALPHA.to_owned(), log_alpha.clone())],
                cfg.alpha_lr,
            )?,
            target_entropy: cfg.target_entropy_for(act),
            cfg: cfg.clone(),
            dims,
            device: device.clone(),
            varmap,
            policy,
            q1,
            q2,
            q1_target,
            q2_target,
            log_alpha,
            policy_vars,
            critic_vars,
            target_pairs,
            rng,
            updates: 0,
            last_gradients: None,
        })
    }

    /// Keeps the gradients of every update from now on for [`Learner::last_gradients`]
    /// (tests: the fused learner's hand-written gradients are checked against these).
    pub fn record_gradients(&mut self) {
        self.last_gradients.get_or_insert_with(Vec::new);
    }

    /// The gradients of the policy, both critics and log α of the last update, by blob name
    /// (`policy.fc1.weight`, …, `log_alpha`); empty unless [`Learner::record_gradients`] was
    /// called before it.
    pub fn last_gradients(&self) -> &[(String, Tensor)] {
        self.last_gradients.as_deref().unwrap_or(&[])
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &OacConfig {
        &self.cfg
    }

    /// Observation and action sizes.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// The device holding the parameters.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The policy π_θ.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The online critics (Q1, Q2).
    pub fn critics(&self) -> (&Critic, &Critic) {
        (&self.q1, &self.q2)
    }

    /// The target critics (Q̄1, Q̄2).
    pub fn target_critics(&self) -> (&Critic, &Critic) {
        (&self.q1_target, &self.q2_target)
    }

    /// All parameters by name (see [`weights`] for the names).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// α = exp(log α).
    pub fn alpha(&self) -> Result<f64> {
        let log_alpha = self
            .log_alpha
            .as_tensor()
            .to_dtype(DType::F64)?
            .to_vec1::<f64>()?;
        Ok(log_alpha.first().copied().unwrap_or(0.0).exp())
    }

    /// The actor blob: policy, q1, q2 (18 tensors) as one safetensors buffer.
    pub fn actor_bytes(&self) -> Result<Vec<u8>> {
        weights::to_safetensors(&weights::collect(
            &self.varmap,
            &weights::actor_tensor_names(),
        )?)
    }

    /// The learner blob: all five networks and log α (31 tensors) as one safetensors buffer.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        weights::to_safetensors(&weights::collect(
            &self.varmap,
            &weights::learner_tensor_names(),
        )?)
    }

    /// Replaces every parameter with those of a learner blob (see [`Learner::to_bytes`]).
    pub fn load_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        let tensors = weights::from_safetensors(bytes, &self.device)?;
        weights::assign(&self.varmap, &tensors, &weights::learner_tensor_names())
    }

    /// A checkpoint blob in the format of `crate::checkpoint_state`: the learner blob's
    /// 31 tensors, the Adam moments (`adam.<parameter>.m|v`), and in the header `metadata`
    /// plus the record of the Adam step counts, the update count and the noise RNG under
    /// [`crate::checkpoint_state::AGENT_STATE_KEY`] (which `metadata` must not hold). Either learner
    /// restores it exactly.
    pub fn checkpoint_bytes(
        &self,
        mut metadata: std::collections::HashMap<String, String>,
    ) -> Result<Vec<u8>> {
        let critic_steps = self.critic_opt.steps();
        let state = crate::checkpoint_state::TrainingState {
            updates: self.updates,
            adam_steps: [
                self.policy_opt.steps(),
                critic_steps,
                critic_steps,
                self.alpha_opt.steps(),
            ],
            rng: self.rng.clone(),
        };
        crate::checkpoint_state::insert_state(&mut metadata, &state)?;
        let mut tensors = weights::collect(&self.varmap, &weights::learner_tensor_names())?;
        for opt in [&self.policy_opt, &self.critic_opt, &self.alpha_opt] {
            tensors.extend(opt.moments());
        }
        weights::to_safetensors_with_metadata(&tensors, Some(metadata))
    }

    /// Restores everything [`Learner::checkpoint_bytes`] or
    /// `FusedLearner::checkpoint_bytes` wrote: weights, Adam moments and step counts, the
    /// update count and the noise RNG; returns the header's metadata. A blob without the
    /// optimiser record, a missing tensor, a wrong shape, a non-finite moment, or Q1 and Q2
    /// at different Adam steps (this learner steps both critics with one optimiser) is
    /// [`AgentError::Weights`] and leaves the learner as it was.
    pub fn restore_checkpoint(
        &mut self,
        bytes: &[u8],
    ) -> Result<std::collections::HashMap<String, String>> {
        let metadata = crate::checkpoint_state::checkpoint_metadata(bytes)?;
        let state = crate::checkpoint_state::read_state(&metadata)?;
        let [policy_step, q1_step, q2_step, alpha_step] = state.adam_steps;
        if q1_step != q2_step {
            return Err(AgentError::Weights(format!(
                "checkpoint state: Q1 and Q2 at Adam steps {q1_step} and {q2_step}"
            )));
        }
        let tensors: Vec<(String, Tensor)> = weights::from_safetensors(bytes, &Device::Cpu)?
            .into_iter()
            .collect();
        let policy = self.policy_opt.read(&tensors)?;
        let critics = self.critic_opt.read(&tensors)?;
        let alpha = self.alpha_opt.read(&tensors)?;
        // Everything is read and checked: only now does the learner change.
        self.load_bytes(bytes)?;
        self.policy_opt.set(policy_step, policy)?;
        self.critic_opt.set(q1_step, critics)?;
        self.alpha_opt.set(alpha_step, alpha)?;
        self.rng = state.rng;
        self.updates = state.updates;
        Ok(metadata)
    }

    /// Sets the count of updates done, for a learner resumed from a checkpoint (it decides
    /// when the critic burn-in ends).
    pub fn set_updates(&mut self, updates: u64) {
        self.updates = updates;
    }

    /// Writes the learner blob to `path` with `metadata` in its safetensors header (for
    /// example the run manifest under [`crate::checkpoint_state::RUN_CONFIG_KEY`]).
    pub fn save_with_metadata(
        &self,
        path: &Path,
        metadata: std::collections::HashMap<String, String>,
    ) -> Result<()> {
        let bytes = weights::to_safetensors_with_metadata(
            &weights::collect(&self.varmap, &weights::learner_tensor_names())?,
            Some(metadata),
        )?;
        std::fs::write(path, bytes).map_err(|source| AgentError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Writes the learner blob to `path` with `VarMap::save`.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.varmap
            .save(path)
            .map_err(|e| AgentError::Weights(format!("saving {}: {e}", path.display())))
    }

    /// Reads a learner blob written by [`Learner::save`].
    pub fn load(&mut self, path: &Path) -> Result<()> {
        let bytes = std::fs::read(path).map_err(|source| AgentError::Io {
            path: path.to_owned(),
            source,
        })?;
        self.load_bytes(&bytes)
    }

    /// An [`Actor`] holding a copy of the current policy and critics, with its own noise seed.
    pub fn actor(&self, seed: u64) -> Result<Actor> {
        Actor::from_bytes(
            self.actor_bytes()?,
            &self.cfg,
            self.dims,
            &self.device,
            seed,
        )
    }
}
