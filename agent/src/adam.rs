//! [`Adam`]: Kingma and Ba's Adam (weight decay 0) over candle variables, with the arithmetic
//! of `candle_nn::AdamW` step for step, and its moments and step count open: candle's
//! optimiser keeps them private, so a checkpoint of the candle [`crate::Learner`] could not
//! carry them, and [`crate::FusedLearner::from_learner`] had to start Adam afresh.
//!
//! The moments are named as in every learner checkpoint (`crate::checkpoint_state`):
//! `adam.<parameter>.m` and `adam.<parameter>.v`, each the parameter's shape.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::error::{AgentError, Result};

/// β1, β2 and ε (the PyTorch and candle defaults; the fused learner's too).
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

/// Prefix and suffixes of the moment tensors' names.
const PREFIX: &str = "adam";
const FIRST: &str = ".m";
const SECOND: &str = ".v";

/// One optimised parameter and its two moments.
struct Slot {
    name: String,
    theta: Var,
    m: Var,
    v: Var,
}

/// Adam over named candle variables.
pub(crate) struct Adam {
    lr: f64,
    step: i32,
    slots: Vec<Slot>,
}

impl Adam {
    /// Adam at learning rate `lr` over `params` (name, variable), moments at zero.
    pub fn new(params: Vec<(String, Var)>, lr: f64) -> Result<Self> {
        let slots = params
            .into_iter()
            .map(|(name, theta)| {
                let zeros = theta.as_tensor().zeros_like()?;
                Ok(Slot {
                    name,
                    m: Var::from_tensor(&zeros)?,
                    v: Var::from_tensor(&zeros)?,
                    theta,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self { lr, step: 0, slots })
    }

    /// Sets the learning rate of the steps to come (the moments stay).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// One step on `grads`: m ← β1 m + (1 − β1) g, v ← β2 v + (1 − β2) g², θ ← θ − lr·m̂/(√v̂ + ε)
    /// with the bias corrections m̂ = m/(1 − β1^t), v̂ = v/(1 − β2^t). A parameter without a
    /// gradient keeps its value and moments; the step count advances regardless, as in
    /// `candle_nn::AdamW`.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let scale_m = 1.0 / (1.0 - BETA1.powi(self.step));
        let scale_v = 1.0 / (1.0 - BETA2.powi(self.step));
        for slot in &self.slots {
            let Some(g) = grads.get(slot.theta.as_tensor()) else {
                continue;
            };
            let next_m = ((slot.m.as_tensor() * BETA1)? + (g * (1.0 - BETA1))?)?;
            let next_v = ((slot.v.as_tensor() * BETA2)? + (g.sqr()? * (1.0 - BETA2))?)?;
            let m_hat = (&next_m * scale_m)?;
            let v_hat = (&next_v * scale_v)?;
            let adjusted = (m_hat / (v_hat.sqrt()? + EPS)?)?;
            let next_theta = (slot.theta.as_tensor() - (adjusted * self.lr)?)?;
            slot.m.set(&next_m)?;
            slot.v.set(&next_v)?;
            slot.theta.set(&next_theta)?;
        }
        Ok(())
    }

    /// Back-propagates `loss` and steps.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// Steps taken (t of the bias corrections).
    pub fn steps(&self) -> i32 {
        self.step
    }

    /// The moments as named tensors on the parameters' device.
    pub fn moments(&self) -> Vec<(String, Tensor)> {
        self.slots
            .iter()
            .flat_map(|slot| {
                [
                    (moment_name(&slot.name, FIRST), slot.m.as_tensor().clone()),
                    (moment_name(&slot.name, SECOND), slot.v.as_tensor().clone()),
                ]
            })
            .collect()
    }

    /// The moments of every parameter, looked up by name in `tensors` and converted to each
    /// parameter's dtype and device, checked for shape and finiteness (v ≥ 0). Nothing is set:
    /// [`Adam::set`] takes the result, so that a caller can check several optimisers before
    /// it changes any.
    pub fn read(&self, tensors: &[(String, Tensor)]) -> Result<Vec<[Tensor; 2]>> {
        self.slots
            .iter()
            .map(|slot| {
                let theta = slot.theta.as_tensor();
                let get = |suffix: &str| -> Result<Tensor> {
                    let name = moment_name(&slot.name, suffix);
                    let tensor = tensors
                        .iter()
                        .find(|(n, _)| *n == name)
                        .map(|(_, t)| t)
                        .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
                    if tensor.dims() != theta.dims() {
                        return Err(AgentError::Weights(format!(
                            "tensor {name} has shape {:?}, expected {:?}",
                            tensor.dims(),
                            theta.dims()
                        )));
                    }
                    Ok(tensor.to_dtype(candle_core::DType::F32)?)
                };
                let (m, v) = (get(FIRST)?, get(SECOND)?);
                let flat = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
                crate::checkpoint_state::check_moments(
                    &format!("{PREFIX}.{}", slot.name),
                    &[flat(&m)?, flat(&v)?],
                )?;
                let place = |t: Tensor| t.to_dtype(theta.dtype())?.to_device(theta.device());
                Ok([place(m)?, place(v)?])
            })
            .collect()
    }

    /// Sets the step count and the moments [`Adam::read`] returned.
    pub fn set(&mut self, step: i32, moments: Vec<[Tensor; 2]>) -> Result<()> {
        if step < 0 || moments.len() != self.slots.len() {
            return Err(AgentError::Weights(format!(
                "Adam state of {} parameters at step {step} for {} parameters",
                moments.len(),
                self.slots.len()
            )));
        }
        for (slot, [m, v]) in self.slots.iter().zip(moments) {
            slot.m.set(&m)?;
            slot.v.set(&v)?;
        }
        self.step = step;
        Ok(())
    }
}

/// `adam.<parameter><suffix>`.
fn moment_name(parameter: &str, suffix: &str) -> String {
    format!("{PREFIX}.{parameter}{suffix}")
}
