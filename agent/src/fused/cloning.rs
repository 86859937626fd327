//! [`FusedCloning`]: one behaviour-cloning step, Σ w (tanh μ_T − â)² / B minimised by Adam over
//! the policy's parameters, written by hand over the fused learner's flat buffers (`dense`):
//! the same loss and arithmetic as [`crate::cloning::Cloning`]'s candle step, without candle's
//! per-op allocation and graph. The candle policy stays the one the rest of the program reads:
//! the flat copy is loaded from it before a fit and written back after it.

use candle_core::{Tensor, Var};
use gemm::Parallelism;

use super::dense::{Adam, Cache, Layout, Scratch, Wants, backward, forward};
use super::{export_flat, load_flat};
use crate::error::{AgentError, Result};
use crate::learner::{Learner, named, parameter_names};
use crate::weights::POLICY;

/// The policy's flat parameters, their gradients, Adam's moments and the reused buffers.
#[derive(Debug)]
pub(crate) struct FusedCloning {
    layout: Layout,
    act_dim: usize,
    params: Vec<f32>,
    grads: Vec<f32>,
    adam: Adam,
    /// The minibatch is always cut into these two halves (whatever the thread count, so that
    /// the sums, and so the fit, do not depend on it); with two threads they run side by side.
    halves: [Half; 2],
    threads: usize,
}

/// Below this many rows a minibatch is not cut in two.
const SPLIT_ROWS: usize = 8;

/// The buffers of one half of a minibatch.
#[derive(Debug, Default)]
struct Half {
    cache: Cache,
    scratch: Scratch,
    /// ∂L/∂(network output) `[rows, 2·act_dim]`: the μ_T columns; the log σ_T columns stay 0.
    dy: Vec<f32>,
    grads: Vec<f32>,
}

impl Half {
    /// Forward and backward over `rows` rows of a minibatch of `total` rows: leaves this
    /// half's share of the parameter gradients in `self.grads` and returns its share of
    /// Σ w (tanh μ_T − â)² (not yet divided by `total`).
    #[allow(clippy::too_many_arguments)] // the rows' three columns and their counts
    fn pass(
        &mut self,
        layout: &Layout,
        params: &[f32],
        act: usize,
        obs: &[f32],
        labels: &[f32],
        weights: &[f32],
        rows: usize,
        total: usize,
    ) -> f64 {
        let par = Parallelism::None;
        self.cache.prepare(layout, rows);
        self.cache.x.copy_from_slice(&obs[..rows * layout.input()]);
        forward(layout, params, &mut self.cache, par);
        self.dy.clear();
        self.dy.resize(rows * 2 * act, 0.0);
        self.grads.resize(layout.len, 0.0);
        let scale = 1.0 / total as f32;
        let mut loss = 0.0f64;
        for row in 0..rows {
            for j in 0..act {
                let k = row * act + j;
                let out = row * 2 * act + j;
                let mean_action = self.cache.y[out].tanh();
                let gap = mean_action - labels[k];
                loss += f64::from(weights[k] * gap * gap);
                self.dy[out] = 2.0 * weights[k] * gap * (1.0 - mean_action * mean_action) * scale;
            }
        }
        backward(
            layout,
            params,
            &mut self.grads,
            &self.cache,
            &self.dy,
            &mut self.scratch,
            Wants {
                params: true,
                accumulate: false,
                input: false,
            },
            par,
        );
        loss
    }
}

/// The learner's policy variables with their blob names (`policy.fc1.weight`, …).
fn policy_vars(learner: &Learner) -> Vec<(String, Var)> {
    named(&parameter_names(&[POLICY]), &learner.policy_vars)
}

impl FusedCloning {
    /// Flat buffers for `learner`'s policy, Adam at `lr` with zero moments, `threads` threads
    /// for the products (1: none spawned).
    pub fn new(learner: &Learner, lr: f64, threads: usize) -> Result<Self> {
        let dims = learner.dims();
        let layout = Layout::new(
            dims.obs_dim,
            learner.config().hidden_sizes,
            2 * dims.act_dim,
        );
        let mut fused = Self {
            layout,
            act_dim: dims.act_dim,
            params: vec![0.0; layout.len],
            grads: vec![0.0; layout.len],
            adam: Adam::new(layout.len, lr),
            halves: Default::default(),
            threads: threads.max(1),
        };
        fused.load_from(learner)?;
        Ok(fused)
    }

    /// Copies `learner`'s policy parameters into the flat buffer (the moments stay).
    pub fn load_from(&mut self, learner: &Learner) -> Result<()> {
        let tensors: Vec<(String, Tensor)> = policy_vars(learner)
            .into_iter()
            .map(|(name, var)| Ok((name, var.as_tensor().to_device(&candle_core::Device::Cpu)?)))
            .collect::<Result<_>>()?;
        load_flat(&self.layout, &mut self.params, POLICY, "", &tensors)
    }

    /// Writes the flat parameters back into `learner`'s policy variables.
    pub fn store_into(&self, learner: &Learner) -> Result<()> {
        let exported = export_flat(&self.layout, &self.params, POLICY, "")?;
        for (name, var) in policy_vars(learner) {
            let (_, tensor) = exported
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))?;
            var.set(&tensor.to_device(learner.device())?)?;
        }
        Ok(())
    }

    /// One Adam step at rate `lr` on `rows` rows (`obs` `[rows, obs_dim]`, `labels` and
    /// `weights` `[rows, act_dim]`); returns the loss Σ w (tanh μ_T − â)² / rows before the
    /// step. The gradient of the μ_T output is 2 w (tanh μ_T − â)(1 − tanh² μ_T) / rows; log σ_T
    /// gets none.
    pub fn step(
        &mut self,
        obs: &[f32],
        labels: &[f32],
        weights: &[f32],
        rows: usize,
        lr: f64,
    ) -> f64 {
        let loss = self.gradients_of(obs, labels, weights, rows);
        self.adam.lr = lr;
        self.adam.step(&mut self.params, &self.grads);
        loss
    }
}

impl FusedCloning {
    /// Forward and backward on one minibatch: leaves the gradients in `self.grads` and returns
    /// the loss.
    pub(crate) fn gradients_of(
        &mut self,
        obs: &[f32],
        labels: &[f32],
        weights: &[f32],
        rows: usize,
    ) -> f64 {
        let (layout, act) = (&self.layout, self.act_dim);
        let params = &self.params;
        let [first, second] = &mut self.halves;
        if rows < SPLIT_ROWS {
            let loss = first.pass(layout, params, act, obs, labels, weights, rows, rows);
            self.grads.copy_from_slice(&first.grads);
            return loss / rows as f64;
        }
        let cut = rows / 2;
        let o = layout.input();
        let (obs_a, obs_b) = obs[..rows * o].split_at(cut * o);
        let (labels_a, labels_b) = labels[..rows * act].split_at(cut * act);
        let (weights_a, weights_b) = weights[..rows * act].split_at(cut * act);
        let mut run_a = || first.pass(layout, params, act, obs_a, labels_a, weights_a, cut, rows);
        let mut run_b = || {
            second.pass(
                layout,
                params,
                act,
                obs_b,
                labels_b,
                weights_b,
                rows - cut,
                rows,
            )
        };
        let (loss_a, loss_b) = if self.threads > 1 {
            rayon::join(run_a, run_b)
        } else {
            (run_a(), run_b())
        };
        for ((g, a), b) in self.grads.iter_mut().zip(&first.grads).zip(&second.grads) {
            *g = a + b;
        }
        (loss_a + loss_b) / rows as f64
    }

    /// The gradients of the last step by blob name (`policy.fc1.weight` `[out, in]`, …).
    #[cfg(test)]
    pub fn gradients(&self) -> Result<Vec<(String, Tensor)>> {
        export_flat(&self.layout, &self.grads, POLICY, "")
    }
}
