//! [`FusedLearner`]: the same OAC update as [`Learner::update`](crate::Learner::update), on the
//! CPU in f32, written by hand over flat buffers: `gemm` called directly on a gemm-friendly
//! weight layout, bias + ReLU fused into the forward pass, one-pass Adam and Polyak over each
//! network's flat buffer, and activation buffers reused across updates (no per-op allocation).
//!
//! It starts from a [`Learner`] (same initial parameters, same noise stream), produces the same
//! numbers up to float rounding (tested against it), and writes the same weight blobs.

mod actor;
pub(crate) mod cloning;
mod dense;
mod flops;
pub(crate) mod state;
mod step;

pub use crate::checkpoint_state::{AGENT_STATE_KEY, checkpoint_metadata};
pub use actor::FusedActor;
pub use flops::{peak_matmul_gflops, update_matmul_flops};

use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::config::{Dims, OacConfig};
use crate::error::{AgentError, Result};
use crate::learner::Learner;
use crate::weights::{self, LOG_ALPHA, POLICY, Q1, Q1_TARGET, Q2, Q2_TARGET};
use dense::{Adam, Cache, Layout, Scratch};

/// One network: flat parameters (see `dense`), gradients and Adam moments.
#[derive(Debug, Clone)]
struct Net {
    layout: Layout,
    params: Vec<f32>,
    grads: Vec<f32>,
    adam: Adam,
}

impl Net {
    fn new(layout: Layout, lr: f64) -> Self {
        Self {
            layout,
            params: vec![0.0; layout.len],
            grads: vec![0.0; layout.len],
            adam: Adam::new(layout.len, lr),
        }
    }

    /// Loads `{prefix}.fcN.weight` `[out, in]` / `.bias` from named tensors (transposing).
    fn load(&mut self, prefix: &str, tensors: &[(String, Tensor)]) -> Result<()> {
        load_flat(&self.layout, &mut self.params, prefix, "", tensors)
    }

    /// `{prefix}.fcN.weight` `[out, in]` and `.bias` `[out]` as CPU tensors.
    fn export(&self, prefix: &str) -> Result<Vec<(String, Tensor)>> {
        export_flat(&self.layout, &self.params, prefix, "")
    }
}

/// Fills `values` (a flat buffer in `layout`) from `{prefix}.fcN.{weight|bias}{suffix}`
/// tensors, weights `[out, in]` (transposed into the flat `[in, out]`); a missing tensor or a
/// wrong shape is [`AgentError::Weights`] and leaves `values` partly written, so callers load
/// into a copy.
fn load_flat(
    layout: &Layout,
    values: &mut [f32],
    prefix: &str,
    suffix: &str,
    tensors: &[(String, Tensor)],
) -> Result<()> {
    let find = |name: String, dims: &[usize]| -> Result<Vec<f32>> {
        let tensor = tensors
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
        if tensor.dims() != dims {
            return Err(AgentError::Weights(format!(
                "tensor {name} has shape {:?}, expected {dims:?}",
                tensor.dims()
            )));
        }
        Ok(tensor.flatten_all()?.to_vec1::<f32>()?)
    };
    for (index, layer) in layout.layers.iter().enumerate() {
        let name = format!("{prefix}.fc{}", index + 1);
        let weight = find(
            format!("{name}.weight{suffix}"),
            &[layer.out_dim, layer.in_dim],
        )?;
        let bias = find(format!("{name}.bias{suffix}"), &[layer.out_dim])?;
        for o in 0..layer.out_dim {
            for i in 0..layer.in_dim {
                values[layer.w_off + i * layer.out_dim + o] = weight[o * layer.in_dim + i];
            }
        }
        values[layer.b_off..layer.b_off + layer.out_dim].copy_from_slice(&bias);
    }
    Ok(())
}

/// `{prefix}.fcN.weight{suffix}` `[out, in]` and `.bias{suffix}` `[out]` of a flat buffer in
/// `layout`, as CPU tensors.
fn export_flat(
    layout: &Layout,
    values: &[f32],
    prefix: &str,
    suffix: &str,
) -> Result<Vec<(String, Tensor)>> {
    let mut out = Vec::with_capacity(6);
    for (index, layer) in layout.layers.iter().enumerate() {
        let name = format!("{prefix}.fc{}", index + 1);
        let mut weight = vec![0.0f32; layer.in_dim * layer.out_dim];
        for o in 0..layer.out_dim {
            for i in 0..layer.in_dim {
                weight[o * layer.in_dim + i] = values[layer.w_off + i * layer.out_dim + o];
            }
        }
        let bias = values[layer.b_off..layer.b_off + layer.out_dim].to_vec();
        let (o, i) = (layer.out_dim, layer.in_dim);
        out.push((
            format!("{name}.weight{suffix}"),
            Tensor::from_vec(weight, (o, i), &Device::Cpu)?,
        ));
        out.push((
            format!("{name}.bias{suffix}"),
            Tensor::from_vec(bias, o, &Device::Cpu)?,
        ));
    }
    Ok(out)
}

/// Buffers of one policy pass (`[B, act_dim]` each unless noted), reused across updates.
#[derive(Debug, Default)]
struct PolicyPass {
    cache: Cache,
    /// ε.
    eps: Vec<f32>,
    /// u = μ + σε.
    pre_tanh: Vec<f32>,
    /// a = tanh u.
    action: Vec<f32>,
    /// σ.
    std: Vec<f32>,
    /// Whether log σ lay inside its clamp (gradient passes).
    clamp_open: Vec<bool>,
    /// log π(a|s): `[B]`.
    log_prob: Vec<f32>,
}

/// Buffers of one critic: its pass on (s, a), its pass on (s, a_π) (first used for the target
/// network on (s', a')), backward scratch and output gradient `[B]`.
#[derive(Debug, Default)]
struct CriticPass {
    data: Cache,
    pi: Cache,
    scratch: Scratch,
    dy: Vec<f32>,
}

/// Reused per-update buffers.
#[derive(Debug, Default)]
struct Buffers {
    current: PolicyPass,
    next: PolicyPass,
    side1: CriticPass,
    side2: CriticPass,
    target: Vec<f32>,
    d_action: Vec<f32>,
    d_policy_out: Vec<f32>,
}

/// The fused CPU learner (see the module docs). Build it from a [`Learner`].
#[derive(Debug)]
pub struct FusedLearner {
    cfg: OacConfig,
    dims: Dims,
    policy: Net,
    q1: Net,
    q2: Net,
    q1_target: Vec<f32>,
    q2_target: Vec<f32>,
    log_alpha: f32,
    alpha_adam: Adam,
    target_entropy: f64,
    rng: ChaCha8Rng,
    buffers: Buffers,
    threads: usize,
    updates: u64,
    /// ∂J(α)/∂log α of the last update.
    last_alpha_grad: f32,
}

impl FusedLearner {
    /// Copies parameters, α, configuration, the update count, the Adam moments and step
    /// counts and the noise RNG state of `learner` (through its checkpoint blob), so that
    /// both go on alike from here.
    pub fn from_learner(learner: &Learner) -> Result<Self> {
        let cfg = learner.cfg.clone();
        let dims = learner.dims;
        let hidden = cfg.hidden_sizes;
        let policy_layout = Layout::new(dims.obs_dim, hidden, 2 * dims.act_dim);
        let critic_layout = Layout::new(dims.obs_dim + dims.act_dim, hidden, 1);
        // Empty buffers of the right sizes; the checkpoint fills every one of them.
        let mut fused = Self {
            log_alpha: 0.0,
            alpha_adam: Adam::new(1, cfg.alpha_lr),
            target_entropy: learner.target_entropy,
            rng: learner.rng.clone(),
            policy: Net::new(policy_layout, cfg.policy_lr),
            q1: Net::new(critic_layout, cfg.critic_lr),
            q2: Net::new(critic_layout, cfg.critic_lr),
            q1_target: vec![0.0; critic_layout.len],
            q2_target: vec![0.0; critic_layout.len],
            cfg,
            dims,
            buffers: Buffers::default(),
            threads: candle_core::utils::get_num_threads(),
            updates: 0,
            last_alpha_grad: 0.0,
        };
        fused.restore_checkpoint(&learner.checkpoint_bytes(Default::default())?)?;
        Ok(fused)
    }

    /// The gradients the last update computed for the policy, both critics and log α, by
    /// blob name (`policy.fc1.weight` `[out, in]`, …, `log_alpha`), as
    /// [`Learner::last_gradients`] names them. The critics' are those of eq. (11), the
    /// policy's those of eq. (12) against the updated critics.
    pub fn last_gradients(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (net, prefix) in [(&self.policy, POLICY), (&self.q1, Q1), (&self.q2, Q2)] {
            out.extend(export_flat(&net.layout, &net.grads, prefix, "")?);
        }
        out.push((
            LOG_ALPHA.to_owned(),
            Tensor::new(&[self.last_alpha_grad], &Device::Cpu)?,
        ));
        Ok(out)
    }

    /// Sets how many threads an update uses (1: the single-thread path; the default is
    /// candle's thread count).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// A fresh learner, as `Learner::new(cfg, dims, &Device::Cpu)` would build it.
    pub fn new(cfg: &OacConfig, dims: Dims) -> Result<Self> {
        Self::from_learner(&Learner::new(cfg, dims, &Device::Cpu)?)
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// α = exp(log α).
    pub fn alpha(&self) -> f64 {
        (self.log_alpha as f64).exp()
    }

    /// All 31 named tensors of the learner blob, on the CPU (`[out, in]` weights).
    pub fn tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.policy.export(POLICY)?;
        out.extend(self.q1.export(Q1)?);
        out.extend(self.q2.export(Q2)?);
        let mut target = self.q1.clone();
        target.params.clone_from(&self.q1_target);
        out.extend(target.export(Q1_TARGET)?);
        target.params.clone_from(&self.q2_target);
        out.extend(target.export(Q2_TARGET)?);
        out.push((
            LOG_ALPHA.to_owned(),
            Tensor::new(&[self.log_alpha], &Device::Cpu)?,
        ));
        Ok(out)
    }

    /// The learner blob (same names and layout as [`Learner::to_bytes`]).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        weights::to_safetensors(&self.tensors()?)
    }

    /// Replaces every parameter and α with those of a learner blob (Adam moments are kept).
    pub fn load_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        let mut loaded = weights::from_safetensors(bytes, &Device::Cpu)?;
        let names = weights::learner_tensor_names();
        if let Some(missing) = names.iter().find(|n| !loaded.contains_key(*n)) {
            return Err(AgentError::Weights(format!("missing tensor {missing}")));
        }
        let tensors: Vec<(String, Tensor)> = names
            .iter()
            .filter_map(|n| loaded.remove(n).map(|t| (n.clone(), t)))
            .map(|(n, t)| Ok((n, t.to_dtype(candle_core::DType::F32)?)))
            .collect::<Result<_>>()?;
        let mut policy = self.policy.clone();
        policy.load(POLICY, &tensors)?;
        let (mut q1, mut q2) = (self.q1.clone(), self.q2.clone());
        q1.load(Q1, &tensors)?;
        q2.load(Q2, &tensors)?;
        let mut target = self.q1.clone();
        target.load(Q1_TARGET, &tensors)?;
        let q1_target = std::mem::take(&mut target.params);
        target.params = vec![0.0; target.layout.len];
        target.load(Q2_TARGET, &tensors)?;
        let log_alpha = tensors
            .iter()
            .find(|(n, _)| n == LOG_ALPHA)
            .map(|(_, t)| t.flatten_all()?.to_vec1::<f32>())
            .transpose()?
            .and_then(|v| v.first().copied())
            .ok_or_else(|| AgentError::Weights(format!("{LOG_ALPHA} must hold one value")))?;
        (self.policy, self.q1, self.q2) = (policy, q1, q2);
        (self.q1_target, self.q2_target) = (q1_target, target.params);
        self.log_alpha = log_alpha;
        Ok(())
    }

    /// Writes the learner blob to `path` (readable by [`Learner::load`] and Python).
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        std::fs::write(path, self.to_bytes()?).map_err(|source| AgentError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// The actor blob (policy, q1, q2; same as [`Learner::actor_bytes`]).
    pub fn actor_bytes(&self) -> Result<Vec<u8>> {
        let names = weights::actor_tensor_names();
        let tensors: Vec<(String, Tensor)> = self
            .tensors()?
            .into_iter()
            .filter(|(n, _)| names.contains(n))
            .collect();
        weights::to_safetensors(&tensors)
    }
}
