//! Fitting the planning network to a dataset.
//!
//! **Loss** per sample: `POSITION_WEIGHT · ‖P̂ − P‖²` (m²) plus the squared distance of R̂'s
//! first two columns to the *nearest* equivalent grasp's (min over the target's symmetry
//! turns, so the loss is invariant to the symmetry: any equivalent grasp is a correct answer).
//! Adam with a cosine-decayed learning rate, uniform minibatches, seeded initialisation.

use crate::dataset::{Dataset, Sample};
use crate::network::{self, INPUT_DIM, NetworkPlanner, Normaliser, PlannerNet};
use crate::{PlannerError, Result};
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// Weight of the squared position error (m²) against the squared column distance.
pub const POSITION_WEIGHT: f64 = 10.0;
/// Most equivalent grasps of any target (the plate's four).
const MAX_EQUIVALENTS: usize = 4;

/// Training settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Gradient steps.
    pub steps: usize,
    pub batch_size: usize,
    /// Initial learning rate; it decays along a cosine to `learning_rate · FINAL_LR_FRACTION`.
    pub learning_rate: f64,
    pub seed: u64,
}

/// Share of the initial learning rate left at the last step.
pub const FINAL_LR_FRACTION: f64 = 0.01;

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            hidden: vec![128, 128],
            steps: 40_000,
            batch_size: 512,
            learning_rate: 2e-3,
            seed: 0,
        }
    }
}

/// A loss reading during training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossPoint {
    pub step: usize,
    pub loss: f64,
}

/// The accepted samples as tensors.
struct Batchable {
    inputs: Tensor,
    /// P − p_t, (N, 3).
    offsets: Tensor,
    /// First two columns of every equivalent R, padded by repetition, (N, 4, 6).
    columns: Tensor,
    len: usize,
}

fn tensors(samples: &[&Sample], normaliser: &Normaliser) -> Result<Batchable> {
    let mut inputs = Vec::with_capacity(samples.len() * INPUT_DIM);
    let mut offsets = Vec::with_capacity(samples.len() * 3);
    let mut columns = Vec::with_capacity(samples.len() * MAX_EQUIVALENTS * 6);
    for sample in samples {
        let target = sample.target_pose()?;
        let g = sample.capture_pose()?;
        inputs.extend(network::features(sample.target, &target, normaliser));
        offsets.extend((g.position - target.position).iter().map(|&v| v as f32));
        let equivalents = sample.target.grasp_region().equivalents_of(&g);
        for k in 0..MAX_EQUIVALENTS {
            columns.extend(network::rotation_columns(
                &equivalents[k % equivalents.len()].rotation,
            ));
        }
    }
    let n = samples.len();
    let device = &Device::Cpu;
    Ok(Batchable {
        inputs: Tensor::from_vec(inputs, (n, INPUT_DIM), device)?,
        offsets: Tensor::from_vec(offsets, (n, 3), device)?,
        columns: Tensor::from_vec(columns, (n, MAX_EQUIVALENTS, 6), device)?,
        len: n,
    })
}

/// The symmetry-invariant loss of a batch, as a scalar tensor.
fn loss(
    net: &PlannerNet,
    inputs: &Tensor,
    offsets: &Tensor,
    columns: &Tensor,
) -> candle_core::Result<Tensor> {
    let out = net.forward(inputs)?;
    let position = (out.narrow(1, 0, 3)? - offsets)?.sqr()?.sum_keepdim(1)?;
    let rotation = network::orthonormalise(&out.narrow(1, 3, 6)?)?;
    let distance = rotation
        .unsqueeze(1)?
        .broadcast_sub(columns)?
        .sqr()?
        .sum(2)?
        .min_keepdim(1)?;
    ((position * POSITION_WEIGHT)? + distance)?.mean_all()
}

/// Seeded uniform initialisation, U(−1/√fan_in, 1/√fan_in), of every tensor in `varmap`.
fn initialise(varmap: &VarMap, rng: &mut ChaCha8Rng) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PlannerError::Invalid("the variable map is poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let fan_in = if name.ends_with(".weight") {
            dims[1]
        } else {
            let weight = name.replace(".bias", ".weight");
            data.get(&weight).map(|w| w.dims()[1]).unwrap_or(1)
        };
        let bound = 1.0 / (fan_in as f32).sqrt();
        let values: Vec<f32> = (0..var.elem_count())
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        var.set(&Tensor::from_vec(values, dims, &Device::Cpu)?)?;
    }
    Ok(())
}

/// Trains a network on the accepted samples of `data`; `progress` sees the loss every
/// `report_every` steps.
pub fn train(
    data: &Dataset,
    options: &TrainOptions,
    report_every: usize,
    mut progress: impl FnMut(LossPoint),
) -> Result<NetworkPlanner> {
    if options.steps == 0 || options.batch_size == 0 {
        return Err(PlannerError::Invalid(
            "steps and batch size must be positive".into(),
        ));
    }
    if !(options.learning_rate > 0.0 && options.learning_rate.is_finite()) {
        return Err(PlannerError::Invalid(
            "the learning rate must be positive".into(),
        ));
    }
    if options.hidden.is_empty() || options.hidden.contains(&0) {
        return Err(PlannerError::Invalid(
            "hidden sizes must be positive (at least one layer)".into(),
        ));
    }
    let samples: Vec<&Sample> = data.accepted().collect();
    let normaliser = Normaliser::from_sampling_box();
    let all = tensors(&samples, &normaliser)?;
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let net = PlannerNet::new(&options.hidden, vb)?;
    initialise(&varmap, &mut rng)?;
    let mut optimiser = AdamW::new(
        varmap.all_vars(),
        ParamsAdamW {
            lr: options.learning_rate,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        },
    )?;
    let batch = options.batch_size.min(all.len);
    for step in 0..options.steps {
        let progress_share = step as f64 / options.steps as f64;
        let cosine = 0.5 * (1.0 + (std::f64::consts::PI * progress_share).cos());
        optimiser.set_learning_rate(
            options.learning_rate * (FINAL_LR_FRACTION + (1.0 - FINAL_LR_FRACTION) * cosine),
        );
        let index: Vec<u32> = (0..batch)
            .map(|_| rng.random_range(0..all.len as u32))
            .collect();
        let index = Tensor::from_vec(index, batch, &Device::Cpu)?;
        let value = loss(
            &net,
            &all.inputs.index_select(&index, 0)?,
            &all.offsets.index_select(&index, 0)?,
            &all.columns.index_select(&index, 0)?,
        )?;
        optimiser.backward_step(&value)?;
        if report_every > 0 && (step % report_every == 0 || step + 1 == options.steps) {
            progress(LossPoint {
                step,
                loss: f64::from(value.to_scalar::<f32>()?),
            });
        }
    }
    let mut tensors: HashMap<String, Tensor> = varmap
        .data()
        .lock()
        .map_err(|_| PlannerError::Invalid("the variable map is poisoned".into()))?
        .iter()
        .map(|(name, var)| (name.clone(), var.as_tensor().clone()))
        .collect();
    tensors.insert(
        "input.offset".into(),
        Tensor::new(&normaliser.offset, &Device::Cpu)?,
    );
    tensors.insert(
        "input.scale".into(),
        Tensor::new(&normaliser.scale, &Device::Cpu)?,
    );
    // Detached copies: the planner must not share storage with the optimiser's variables.
    let tensors = tensors
        .into_iter()
        .map(|(name, t)| Ok((name, t.copy()?)))
        .collect::<Result<HashMap<_, _>>>()?;
    let vb = VarBuilder::from_tensors(tensors.clone(), DType::F32, &Device::Cpu);
    let net = PlannerNet::new(&options.hidden, vb)?;
    NetworkPlanner::from_parts(net, normaliser, tensors)
}
