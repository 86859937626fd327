//! The planning network f of §3.2: g = (P | R) = f(target type, p_t, r_t), an MLP in candle.
//!
//! **Input** (16 values): the target type one-hot (4), p_t relative to the centre of the
//! sampling box and divided by its half-size (3), and r_t as its full rotation matrix, row by
//! row (9; a continuous encoding, where Euler angles jump at ±π).
//!
//! **Output** (9 values): P − p_t in metres (3), then two 3-vectors a, b that Gram–Schmidt
//! turns into the first two columns of R (the continuous 6D rotation of Zhou et al. 2019); the
//! third column is their cross product.
//!
//! **Weights file** (safetensors, f32): `fc{i}.weight` of shape (out, in) and `fc{i}.bias`
//! of shape (out) for layer i = 0…L−1 (ReLU between layers), `input.offset` and
//! `input.scale` of shape (3) for the position normalisation. The hidden sizes are read from
//! the shapes.

use crate::{PlannerError, Result};
use candle_core::{D, DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use capture_sim::CapturePlanner;
use capture_sim::pose::Pose;
use capture_sim::targets::TargetKind;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::collections::HashMap;

/// Length of the input vector.
pub const INPUT_DIM: usize = 16;
/// Length of the output vector.
pub const OUTPUT_DIM: usize = 9;
/// Guards the Gram–Schmidt norms against zero.
pub(crate) const NORM_EPSILON: f64 = 1e-8;

/// Names of layer `i`'s tensors.
pub(crate) fn layer_name(i: usize) -> String {
    format!("fc{i}")
}

/// The position normalisation: input = (p_t − offset) · scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normaliser {
    pub offset: [f32; 3],
    pub scale: [f32; 3],
}

impl Normaliser {
    /// Centre and inverse half-size of the generator's sampling box.
    pub fn from_sampling_box() -> Self {
        let (lo, hi) = crate::dataset::sampling_box();
        Self {
            offset: std::array::from_fn(|k| (0.5 * (lo[k] + hi[k])) as f32),
            scale: std::array::from_fn(|k| (2.0 / (hi[k] - lo[k])) as f32),
        }
    }
}

/// The network's input for a `kind` target at `target`.
pub fn features(kind: TargetKind, target: &Pose, normaliser: &Normaliser) -> [f32; INPUT_DIM] {
    let mut x = [0.0f32; INPUT_DIM];
    x[kind.index()] = 1.0;
    for k in 0..3 {
        x[4 + k] = (target.position[k] as f32 - normaliser.offset[k]) * normaliser.scale[k];
    }
    let m = target.rotation.to_rotation_matrix().into_inner();
    for row in 0..3 {
        for col in 0..3 {
            x[7 + 3 * row + col] = m[(row, col)] as f32;
        }
    }
    x
}

/// The first two columns of `rotation`, as the network's rotation output is compared to them.
pub fn rotation_columns(rotation: &UnitQuaternion<f64>) -> [f32; 6] {
    let m = rotation.to_rotation_matrix().into_inner();
    [
        m[(0, 0)] as f32,
        m[(1, 0)] as f32,
        m[(2, 0)] as f32,
        m[(0, 1)] as f32,
        m[(1, 1)] as f32,
        m[(2, 1)] as f32,
    ]
}

/// g from one output row and the target position.
pub fn decode(output: &[f32], target_position: &Vector3<f64>) -> Result<Pose> {
    if output.len() != OUTPUT_DIM || output.iter().any(|v| !v.is_finite()) {
        return Err(PlannerError::Invalid(format!(
            "the network's output {output:?} is not {OUTPUT_DIM} finite values"
        )));
    }
    let v = |k: usize| Vector3::new(output[k] as f64, output[k + 1] as f64, output[k + 2] as f64);
    let a = v(3);
    let b = v(6);
    let x = a / a.norm().max(NORM_EPSILON);
    let y = b - x * x.dot(&b);
    let y = y / y.norm().max(NORM_EPSILON);
    let z = x.cross(&y);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Ok(Pose::new(
        target_position + v(0),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// Gram–Schmidt on a batch of raw 6D rotations (B, 6) → the first two columns of R (B, 6).
pub(crate) fn orthonormalise(raw: &Tensor) -> candle_core::Result<Tensor> {
    let unit = |v: &Tensor| -> candle_core::Result<Tensor> {
        let norm = (v.sqr()?.sum_keepdim(D::Minus1)? + NORM_EPSILON)?.sqrt()?;
        v.broadcast_div(&norm)
    };
    let x = unit(&raw.narrow(1, 0, 3)?)?;
    let b = raw.narrow(1, 3, 3)?;
    let along = (&x * &b)?.sum_keepdim(D::Minus1)?;
    let y = unit(&(b - x.broadcast_mul(&along)?)?)?;
    Tensor::cat(&[x, y], 1)
}

/// The MLP.
#[derive(Debug, Clone)]
pub struct PlannerNet {
    layers: Vec<Linear>,
}

impl PlannerNet {
    /// `hidden` sizes between the 16 inputs and the 9 outputs; names `fc0`, `fc1`, ….
    pub fn new(hidden: &[usize], vb: VarBuilder) -> candle_core::Result<Self> {
        let sizes: Vec<usize> = std::iter::once(INPUT_DIM)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(OUTPUT_DIM))
            .collect();
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, pair)| candle_nn::linear(pair[0], pair[1], vb.pp(layer_name(i))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self { layers })
    }

    /// The hidden sizes.
    pub fn hidden(&self) -> Vec<usize> {
        self.layers[..self.layers.len() - 1]
            .iter()
            .map(|layer| layer.weight().dim(0))
            .collect::<candle_core::Result<Vec<_>>>()
            .unwrap_or_default()
    }
}

impl Module for PlannerNet {
    /// (B, 16) → (B, 9).
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }
}

/// The same layers as nalgebra matrices, for one pose at a time: candle's per-operation
/// overhead made a single-pose forward cost about a quarter of an environment step
/// (`capture bench env`), while the env calls the planner every control step.
#[derive(Debug, Clone)]
struct DenseLayers {
    /// (weight (out × in), bias (out)) per layer.
    layers: Vec<(DMatrix<f32>, DVector<f32>)>,
}

impl DenseLayers {
    fn from_net(net: &PlannerNet) -> Result<Self> {
        let layers = net
            .layers
            .iter()
            .map(|layer| {
                let (out, inp) = layer.weight().dims2()?;
                let weight: Vec<f32> = layer.weight().flatten_all()?.to_vec1()?;
                let bias: Vec<f32> = match layer.bias() {
                    Some(b) => b.to_vec1()?,
                    None => vec![0.0; out],
                };
                Ok((
                    DMatrix::from_row_slice(out, inp, &weight),
                    DVector::from_vec(bias),
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { layers })
    }

    /// (16) → (9), as [`PlannerNet::forward`] computes it.
    fn forward(&self, input: &[f32; INPUT_DIM]) -> Vec<f32> {
        let mut h = DVector::from_column_slice(input);
        for (i, (weight, bias)) in self.layers.iter().enumerate() {
            h = weight * h + bias;
            if i + 1 < self.layers.len() {
                h.apply(|v| *v = v.max(0.0));
            }
        }
        h.as_slice().to_vec()
    }
}

/// The planning network as the environment's [`CapturePlanner`].
#[derive(Debug, Clone)]
pub struct NetworkPlanner {
    net: PlannerNet,
    dense: DenseLayers,
    normaliser: Normaliser,
    /// The weights file's tensors, kept for saving.
    tensors: HashMap<String, Tensor>,
}

impl NetworkPlanner {
    /// A planner from a safetensors blob (see the module docs for the tensor names).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| PlannerError::Weights(format!("not a readable safetensors blob: {e}")))?;
        Self::from_tensors(tensors)
    }

    /// A planner from a weights file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| PlannerError::io(path, e))?;
        Self::from_bytes(&bytes)
            .map_err(|e| PlannerError::Weights(format!("{}: {e}", path.display())))
    }

    /// A planner from named tensors (layers and normaliser).
    pub fn from_tensors(tensors: HashMap<String, Tensor>) -> Result<Self> {
        let tensors: HashMap<String, Tensor> = tensors
            .into_iter()
            .map(|(name, t)| Ok((name, t.to_dtype(DType::F32)?)))
            .collect::<Result<_>>()?;
        let vector = |name: &str| -> Result<[f32; 3]> {
            let values: Vec<f32> = tensors
                .get(name)
                .ok_or_else(|| PlannerError::Weights(format!("missing tensor `{name}`")))?
                .flatten_all()?
                .to_vec1()?;
            <[f32; 3]>::try_from(values.as_slice())
                .map_err(|_| PlannerError::Weights(format!("`{name}` must hold 3 values")))
        };
        let normaliser = Normaliser {
            offset: vector("input.offset")?,
            scale: vector("input.scale")?,
        };
        let mut hidden = Vec::new();
        let mut fan_in = INPUT_DIM;
        for i in 0.. {
            let name = format!("{}.weight", layer_name(i));
            let Some(weight) = tensors.get(&name) else {
                break;
            };
            let (out, inp) = weight
                .dims2()
                .map_err(|_| PlannerError::Weights(format!("`{name}` is not a matrix")))?;
            if inp != fan_in {
                return Err(PlannerError::Weights(format!(
                    "`{name}` takes {inp} inputs, the layer before gives {fan_in}"
                )));
            }
            hidden.push(out);
            fan_in = out;
        }
        if hidden.pop() != Some(OUTPUT_DIM) {
            return Err(PlannerError::Weights(format!(
                "the last layer must give {OUTPUT_DIM} outputs (layers fc0, fc1, …)"
            )));
        }
        let vb = VarBuilder::from_tensors(tensors.clone(), DType::F32, &Device::Cpu);
        let net = PlannerNet::new(&hidden, vb)
            .map_err(|e| PlannerError::Weights(format!("layers do not fit: {e}")))?;
        Ok(Self {
            dense: DenseLayers::from_net(&net)?,
            net,
            normaliser,
            tensors,
        })
    }

    /// The network and its normaliser.
    pub(crate) fn from_parts(
        net: PlannerNet,
        normaliser: Normaliser,
        tensors: HashMap<String, Tensor>,
    ) -> Result<Self> {
        Ok(Self {
            dense: DenseLayers::from_net(&net)?,
            net,
            normaliser,
            tensors,
        })
    }

    /// The hidden sizes.
    pub fn hidden(&self) -> Vec<usize> {
        self.net.hidden()
    }

    /// Number of parameters.
    pub fn parameters(&self) -> usize {
        self.tensors
            .iter()
            .filter(|(name, _)| name.starts_with("fc"))
            .map(|(_, t)| t.elem_count())
            .sum()
    }

    /// Writes the weights file.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        candle_core::safetensors::save(&self.tensors, path)
            .map_err(|e| PlannerError::Weights(format!("cannot write {}: {e}", path.display())))
    }

    /// g for one target, from the same weights outside candle (what the environment calls
    /// every control step; agrees with [`NetworkPlanner::plan_batch`] to float rounding).
    pub fn plan_one(&self, kind: TargetKind, target: &Pose) -> Result<Pose> {
        capture_sim::planner::check_finite(target)?;
        let output = self
            .dense
            .forward(&features(kind, target, &self.normaliser));
        decode(&output, &target.position)
    }

    /// g for several targets at once, through the candle network.
    pub fn plan_batch(&self, targets: &[(TargetKind, Pose)]) -> Result<Vec<Pose>> {
        if targets.is_empty() {
            return Ok(Vec::new());
        }
        let mut inputs = Vec::with_capacity(targets.len() * INPUT_DIM);
        for (kind, pose) in targets {
            capture_sim::planner::check_finite(pose)?;
            inputs.extend(features(*kind, pose, &self.normaliser));
        }
        let x = Tensor::from_vec(inputs, (targets.len(), INPUT_DIM), &Device::Cpu)?;
        let output: Vec<Vec<f32>> = self.net.forward(&x)?.to_vec2()?;
        output
            .iter()
            .zip(targets)
            .map(|(row, (_, pose))| decode(row, &pose.position))
            .collect()
    }
}

impl CapturePlanner for NetworkPlanner {
    fn name(&self) -> &str {
        "network"
    }

    fn plan(&self, kind: TargetKind, target: &Pose) -> capture_sim::Result<Pose> {
        self.plan_one(kind, target).map_err(|e| match e {
            PlannerError::Sim(sim) => sim,
            other => capture_sim::SimError::InvalidPose(format!("planning network: {other}")),
        })
    }
}
