//! [`Critic`]: one Q network Q_w(s, a).

use candle_core::Tensor;
use candle_nn::VarBuilder;

use crate::error::Result;
use crate::mlp::Mlp;

/// Q_w(s, a): `[obs, act] → hidden[0] → hidden[1] → 1`.
///
/// Parameters under its prefix (`q1`, `q2`, `q1_target`, `q2_target`): `fc1.weight`
/// `[hidden[0], obs_dim + act_dim]` (observation columns first), `fc1.bias`, `fc2.*`,
/// `fc3.weight` `[1, hidden[1]]`, `fc3.bias` `[1]`.
#[derive(Debug, Clone)]
pub struct Critic {
    net: Mlp,
}

impl Critic {
    /// Builds the network under `vb` (pass e.g. `vb.pp("q1")`).
    pub fn new(obs_dim: usize, act_dim: usize, hidden: [usize; 2], vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            net: Mlp::new(obs_dim + act_dim, hidden, 1, vb)?,
        })
    }

    /// `obs [B, obs_dim]`, `action [B, act_dim]` → Q `[B, 1]`, gradients to the parameters.
    pub fn forward(&self, obs: &Tensor, action: &Tensor) -> Result<Tensor> {
        self.net.forward(&Tensor::cat(&[obs, action], 1)?)
    }

    /// As [`Critic::forward`] with the parameters held constant: gradients reach only the inputs.
    pub fn forward_frozen(&self, obs: &Tensor, action: &Tensor) -> Result<Tensor> {
        self.net.forward_frozen(&Tensor::cat(&[obs, action], 1)?)
    }
}
