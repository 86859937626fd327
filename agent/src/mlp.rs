//! [`Mlp`]: the 2-hidden-layer ReLU network shared by the policy and the critics.

use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder, linear};

use crate::error::Result;

/// `in → hidden[0] → hidden[1] → out`, ReLU between layers, none after the last.
///
/// Parameters under the builder's prefix: `fc1.weight` `[hidden[0], in]`, `fc1.bias`
/// `[hidden[0]]`, `fc2.weight` `[hidden[1], hidden[0]]`, `fc2.bias`, `fc3.weight`
/// `[out, hidden[1]]`, `fc3.bias` `[out]` (PyTorch `nn.Linear` layout and initialisation).
#[derive(Debug, Clone)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
    fc3: Linear,
}

/// The layer names under a network's prefix, in order.
pub const LAYER_NAMES: [&str; 3] = ["fc1", "fc2", "fc3"];

impl Mlp {
    /// Builds (or loads, for a safetensors-backed builder) the three layers.
    pub fn new(input: usize, hidden: [usize; 2], output: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            fc1: linear(input, hidden[0], vb.pp("fc1"))?,
            fc2: linear(hidden[0], hidden[1], vb.pp("fc2"))?,
            fc3: linear(hidden[1], output, vb.pp("fc3"))?,
        })
    }

    /// `[B, in] → [B, out]`, gradients flowing to the parameters.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.fc1.forward(x)?.relu()?;
        let h = self.fc2.forward(&h)?.relu()?;
        Ok(self.fc3.forward(&h)?)
    }

    /// `[B, in] → [B, out]` with the parameters treated as constants: gradients reach `x` only.
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor> {
        let h = frozen(&self.fc1, x)?.relu()?;
        let h = frozen(&self.fc2, &h)?.relu()?;
        frozen(&self.fc3, &h)
    }
}

fn frozen(layer: &Linear, x: &Tensor) -> Result<Tensor> {
    let weight = layer.weight().detach();
    let y = x.matmul(&weight.t()?)?;
    Ok(match layer.bias() {
        Some(bias) => y.broadcast_add(&bias.detach())?,
        None => y,
    })
}
