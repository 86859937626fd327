//! Parameter names, seeded initialisation and safetensors (de)serialisation.
//!
//! Names are the contract with weight files and Python (`safetensors.torch.load_file` opens
//! them): `{network}.{layer}.{weight|bias}` with network ∈ {`policy`, `q1`, `q2`, `q1_target`,
//! `q2_target`} and layer ∈ {`fc1`, `fc2`, `fc3`}, plus `log_alpha` `[1]`. Weights are
//! `[out, in]` (PyTorch `nn.Linear` layout), all float32.
//!
//! Two blobs exist: the *actor* blob (`policy`, `q1`, `q2`: 18 tensors, what an actor needs for
//! the OAC gradient) and the *learner* blob (all five networks and `log_alpha`: 31 tensors, a
//! checkpoint). Both are one safetensors file each.

use std::borrow::Cow;
use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use safetensors::{Dtype, View};

use crate::error::{AgentError, Result};
use crate::mlp::LAYER_NAMES;

/// Prefix of the policy's parameters.
pub const POLICY: &str = "policy";
/// Prefix of the first critic.
pub const Q1: &str = "q1";
/// Prefix of the second critic.
pub const Q2: &str = "q2";
/// Prefix of the first critic's target copy.
pub const Q1_TARGET: &str = "q1_target";
/// Prefix of the second critic's target copy.
pub const Q2_TARGET: &str = "q2_target";
/// Name of the temperature parameter log α, shape `[1]`.
pub const LOG_ALPHA: &str = "log_alpha";

/// Networks in an actor blob.
pub const ACTOR_NETWORKS: [&str; 3] = [POLICY, Q1, Q2];
/// Networks in a learner blob (which also holds [`LOG_ALPHA`]).
pub const LEARNER_NETWORKS: [&str; 5] = [POLICY, Q1, Q2, Q1_TARGET, Q2_TARGET];

/// The six parameter names of one network, e.g. `q1.fc1.weight`, `q1.fc1.bias`, … `q1.fc3.bias`.
pub fn network_parameter_names(network: &str) -> Vec<String> {
    LAYER_NAMES
        .iter()
        .flat_map(|layer| {
            [
                format!("{network}.{layer}.weight"),
                format!("{network}.{layer}.bias"),
            ]
        })
        .collect()
}

/// The 18 names of an actor blob.
pub fn actor_tensor_names() -> Vec<String> {
    ACTOR_NETWORKS
        .iter()
        .flat_map(|network| network_parameter_names(network))
        .collect()
}

/// The 31 names of a learner blob.
pub fn learner_tensor_names() -> Vec<String> {
    let mut names: Vec<String> = LEARNER_NETWORKS
        .iter()
        .flat_map(|network| network_parameter_names(network))
        .collect();
    names.push(LOG_ALPHA.to_owned());
    names
}

/// Overwrites every `*.weight` `[out, in]` and its `*.bias` `[out]` in `varmap` with
/// U(−1/√in, 1/√in) draws from `rng` (PyTorch's `nn.Linear` default), in name order, so that
/// a seed fixes the initial parameters. Other variables are left alone.
pub fn init_linear_uniform(varmap: &VarMap, rng: &mut ChaCha8Rng) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| AgentError::Weights("variable map lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().filter(|n| n.ends_with(".weight")).collect();
    names.sort();
    for weight_name in names {
        let weight = &data[weight_name];
        let (out, input) = weight.as_tensor().dims2()?;
        let bound = 1.0 / (input as f64).sqrt();
        let device = weight.as_tensor().device().clone();
        let draw = |rng: &mut ChaCha8Rng, n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect()
        };
        let dtype = weight.as_tensor().dtype();
        let values = Tensor::from_vec(draw(rng, out * input), (out, input), &device)?;
        weight.set(&values.to_dtype(dtype)?)?;
        let bias_name = format!("{}.bias", weight_name.trim_end_matches(".weight"));
        if let Some(bias) = data.get(&bias_name) {
            bias.set(&Tensor::from_vec(draw(rng, out), out, &device)?.to_dtype(dtype)?)?;
        }
    }
    Ok(())
}

/// Sets the policy's output layer (`policy.fc3`) to zero weights and the bias to 0 for the
/// `act_dim` μ_T outputs and `log_std` for the log σ_T outputs (`OacConfig::initial_log_std`).
pub fn init_constant_policy_head(varmap: &VarMap, act_dim: usize, log_std: f64) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| AgentError::Weights("variable map lock poisoned".into()))?;
    let find = |name: &str| {
        data.get(name)
            .ok_or_else(|| AgentError::Weights(format!("no variable {name}")))
    };
    let (weight, bias) = (find("policy.fc3.weight")?, find("policy.fc3.bias")?);
    let (out, _) = weight.as_tensor().dims2()?;
    if out != 2 * act_dim {
        return Err(AgentError::Weights(format!(
            "policy.fc3 has {out} outputs, expected 2 × {act_dim}"
        )));
    }
    weight.set(&weight.as_tensor().zeros_like()?)?;
    let values: Vec<f32> = (0..out)
        .map(|k| if k < act_dim { 0.0 } else { log_std as f32 })
        .collect();
    let device = bias.as_tensor().device().clone();
    let dtype = bias.as_tensor().dtype();
    bias.set(&Tensor::from_vec(values, out, &device)?.to_dtype(dtype)?)?;
    Ok(())
}

/// A learner blob made ready for RL from a behaviour-cloned start (`capture train
/// --init-from`): every tensor as it is, except that the log σ_T outputs of `policy.fc3` get
/// zero weights and bias `log_std` when it is given (a clone's log σ head was never fitted),
/// and `log_alpha` is ln `alpha` when it is given. The μ_T outputs, the clone's behaviour,
/// stay. A blob without `policy.fc3` or `log_alpha`, or whose `policy.fc3` does not have
/// 2 × `act_dim` outputs, is [`AgentError::Weights`].
pub fn warm_start_blob(
    bytes: &[u8],
    act_dim: usize,
    log_std: Option<f64>,
    alpha: Option<f64>,
) -> Result<Vec<u8>> {
    if log_std.is_some_and(|v| !v.is_finite()) || alpha.is_some_and(|a| !(a.is_finite() && a > 0.0))
    {
        return Err(AgentError::Weights(format!(
            "a warm start needs a finite log σ and a positive, finite α (got {log_std:?}, {alpha:?})"
        )));
    }
    if log_std.is_none() && alpha.is_none() {
        // Nothing to change: the blob is loaded as it is (and checked there).
        return Ok(bytes.to_vec());
    }
    let mut tensors = from_safetensors(bytes, &Device::Cpu)?;
    let take = |tensors: &mut HashMap<String, Tensor>, name: &str| {
        tensors
            .remove(name)
            .ok_or_else(|| AgentError::Weights(format!("the blob has no tensor {name}")))
    };
    if let Some(log_std) = log_std {
        let weight = take(&mut tensors, "policy.fc3.weight")?.to_dtype(DType::F32)?;
        let bias = take(&mut tensors, "policy.fc3.bias")?.to_dtype(DType::F32)?;
        let (out, inputs) = weight.dims2()?;
        if out != 2 * act_dim || bias.dims1()? != out {
            return Err(AgentError::Weights(format!(
                "policy.fc3 has {out} outputs, expected 2 × {act_dim}"
            )));
        }
        let weight = Tensor::cat(
            &[
                weight.narrow(0, 0, act_dim)?,
                Tensor::zeros((act_dim, inputs), DType::F32, &Device::Cpu)?,
            ],
            0,
        )?;
        let bias = Tensor::cat(
            &[
                bias.narrow(0, 0, act_dim)?,
                Tensor::full(log_std as f32, act_dim, &Device::Cpu)?,
            ],
            0,
        )?;
        tensors.insert("policy.fc3.weight".into(), weight);
        tensors.insert("policy.fc3.bias".into(), bias);
    }
    if let Some(alpha) = alpha {
        take(&mut tensors, LOG_ALPHA)?;
        tensors.insert(
            LOG_ALPHA.into(),
            Tensor::new(&[alpha.ln() as f32], &Device::Cpu)?,
        );
    }
    let mut named: Vec<(String, Tensor)> = tensors.into_iter().collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    to_safetensors(&named)
}

/// A tensor's bytes as float32 little-endian, for `safetensors::serialize`.
#[derive(Debug)]
struct F32View {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl F32View {
    fn new(tensor: &Tensor) -> Result<Self> {
        let values = tensor
            .to_dtype(DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(Self {
            shape: tensor.dims().to_vec(),
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        })
    }
}

impl View for &F32View {
    fn dtype(&self) -> Dtype {
        Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Serialises named tensors (any float dtype, stored as f32) to one safetensors blob.
pub fn to_safetensors(tensors: &[(String, Tensor)]) -> Result<Vec<u8>> {
    to_safetensors_with_metadata(tensors, None)
}

/// [`to_safetensors`] with a string map in the header's `__metadata__`.
pub fn to_safetensors_with_metadata(
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<Vec<u8>> {
    let views = tensors
        .iter()
        .map(|(name, tensor)| Ok((name.as_str(), F32View::new(tensor)?)))
        .collect::<Result<Vec<_>>>()?;
    Ok(safetensors::serialize(
        views.iter().map(|(name, view)| (*name, view)),
        metadata,
    )?)
}

/// Parses a safetensors blob into named tensors on `device`; a malformed blob is
/// [`AgentError::Weights`].
pub fn from_safetensors(bytes: &[u8], device: &Device) -> Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load_buffer(bytes, device)
        .map_err(|e| AgentError::Weights(format!("not a readable safetensors blob: {e}")))
}

/// Copies `tensors[name]` into each variable of `varmap` named in `names`; every name must be
/// present with the variable's shape. Everything is checked before anything is copied, so a
/// blob that does not fit leaves `varmap` as it was.
pub fn assign(varmap: &VarMap, tensors: &HashMap<String, Tensor>, names: &[String]) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| AgentError::Weights("variable map lock poisoned".into()))?;
    let mut pairs = Vec::with_capacity(names.len());
    for name in names {
        let var = data
            .get(name)
            .ok_or_else(|| AgentError::Weights(format!("the model has no variable {name}")))?;
        let value = tensors
            .get(name)
            .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
        if value.dims() != var.as_tensor().dims() {
            return Err(AgentError::Weights(format!(
                "tensor {name} has shape {:?}, expected {:?}",
                value.dims(),
                var.as_tensor().dims()
            )));
        }
        pairs.push((var, value.to_dtype(var.as_tensor().dtype())?));
    }
    for (var, value) in pairs {
        var.set(&value)?;
    }
    Ok(())
}

/// The named variables of `varmap`, in the order of `names`.
pub fn collect(varmap: &VarMap, names: &[String]) -> Result<Vec<(String, Tensor)>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| AgentError::Weights("variable map lock poisoned".into()))?;
    names
        .iter()
        .map(|name| {
            data.get(name)
                .map(|var| (name.clone(), var.as_tensor().clone()))
                .ok_or_else(|| AgentError::Weights(format!("the model has no variable {name}")))
        })
        .collect()
}

/// The named variables themselves (sharing storage with `varmap`), in the order of `names`.
pub fn vars(varmap: &VarMap, names: &[String]) -> Result<Vec<candle_core::Var>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| AgentError::Weights("variable map lock poisoned".into()))?;
    names
        .iter()
        .map(|name| {
            data.get(name)
                .cloned()
                .ok_or_else(|| AgentError::Weights(format!("the model has no variable {name}")))
        })
        .collect()
}
