//! Exact resume of a [`FusedLearner`]: its Adam moments and the training-state record of
//! [`crate::checkpoint_state`] beside the learner blob's tensors.

use std::collections::HashMap;

use candle_core::{Device, Tensor};

use super::{FusedLearner, Net, export_flat, load_flat};
use crate::checkpoint_state::{
    ADAM, MOMENTS, TrainingState, check_moments, checkpoint_metadata, insert_state, read_state,
};
use crate::error::{AgentError, Result};
use crate::weights::{self, LOG_ALPHA, POLICY, Q1, Q2};

/// The Adam moments `[m, v]` of `net` loaded from `tensors`, checked finite (and v ≥ 0).
fn load_moments(net: &Net, prefix: &str, tensors: &[(String, Tensor)]) -> Result<[Vec<f32>; 2]> {
    let prefix = format!("{ADAM}.{prefix}");
    let mut moments = [vec![0.0; net.layout.len], vec![0.0; net.layout.len]];
    for (values, suffix) in moments.iter_mut().zip(MOMENTS) {
        load_flat(&net.layout, values, &prefix, suffix, tensors)?;
    }
    check_moments(&prefix, &moments)?;
    Ok(moments)
}

impl FusedLearner {
    /// The Adam moments as named CPU tensors (see the module docs for the names).
    pub fn optimizer_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        for (prefix, net) in [(POLICY, &self.policy), (Q1, &self.q1), (Q2, &self.q2)] {
            let prefix = format!("{ADAM}.{prefix}");
            out.extend(export_flat(&net.layout, &net.adam.m, &prefix, MOMENTS[0])?);
            out.extend(export_flat(&net.layout, &net.adam.v, &prefix, MOMENTS[1])?);
        }
        for (values, suffix) in [&self.alpha_adam.m, &self.alpha_adam.v]
            .into_iter()
            .zip(MOMENTS)
        {
            out.push((
                format!("{ADAM}.{LOG_ALPHA}{suffix}"),
                Tensor::from_vec(values.clone(), 1, &Device::Cpu)?,
            ));
        }
        Ok(out)
    }

    /// A checkpoint blob: the learner blob's tensors, the Adam moments, and in the header
    /// `metadata` plus the optimiser and RNG record under [`crate::checkpoint_state::AGENT_STATE_KEY`] (which
    /// `metadata` must not hold).
    pub fn checkpoint_bytes(&self, mut metadata: HashMap<String, String>) -> Result<Vec<u8>> {
        let state = TrainingState {
            updates: self.updates,
            adam_steps: [
                self.policy.adam.step,
                self.q1.adam.step,
                self.q2.adam.step,
                self.alpha_adam.step,
            ],
            rng: self.rng.clone(),
        };
        insert_state(&mut metadata, &state)?;
        let mut tensors = self.tensors()?;
        tensors.extend(self.optimizer_tensors()?);
        weights::to_safetensors_with_metadata(&tensors, Some(metadata))
    }

    /// Restores everything [`checkpoint_bytes`](Self::checkpoint_bytes) wrote and returns the
    /// header's metadata. A blob without the optimiser record (a plain learner blob), a
    /// missing tensor, a wrong shape (another network size) or a non-finite moment is
    /// [`AgentError::Weights`] and leaves the learner as it was.
    pub fn restore_checkpoint(&mut self, bytes: &[u8]) -> Result<HashMap<String, String>> {
        let metadata = checkpoint_metadata(bytes)?;
        let state = read_state(&metadata)?;
        let tensors: Vec<(String, Tensor)> = weights::from_safetensors(bytes, &Device::Cpu)?
            .into_iter()
            .map(|(n, t)| Ok((n, t.to_dtype(candle_core::DType::F32)?)))
            .collect::<Result<_>>()?;
        let policy = load_moments(&self.policy, POLICY, &tensors)?;
        let q1 = load_moments(&self.q1, Q1, &tensors)?;
        let q2 = load_moments(&self.q2, Q2, &tensors)?;
        let mut alpha = [Vec::new(), Vec::new()];
        for (values, suffix) in alpha.iter_mut().zip(MOMENTS) {
            let name = format!("{ADAM}.{LOG_ALPHA}{suffix}");
            let tensor = tensors
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| t)
                .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
            if tensor.dims() != [1] {
                return Err(AgentError::Weights(format!(
                    "tensor {name} has shape {:?}, expected [1]",
                    tensor.dims()
                )));
            }
            *values = tensor.to_vec1::<f32>()?;
        }
        check_moments(&format!("{ADAM}.{LOG_ALPHA}"), &alpha)?;
        // Everything is read and checked: only now does the learner change.
        self.load_bytes(bytes)?;
        let [policy_step, q1_step, q2_step, alpha_step] = state.adam_steps;
        for (net, [m, v], step) in [
            (&mut self.policy, policy, policy_step),
            (&mut self.q1, q1, q1_step),
            (&mut self.q2, q2, q2_step),
        ] {
            (net.adam.m, net.adam.v, net.adam.step) = (m, v, step);
        }
        let [m, v] = alpha;
        (self.alpha_adam.m, self.alpha_adam.v) = (m, v);
        self.alpha_adam.step = alpha_step;
        self.rng = state.rng;
        self.updates = state.updates;
        Ok(metadata)
    }
}
