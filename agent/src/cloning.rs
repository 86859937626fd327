//! [`Cloning`]: behaviour cloning of the policy's deterministic action tanh(μ_T) on rows
//! labelled by an expert, with no RL term: the pre-training of "BC, then RL", and the fit of
//! each DAgger round (Ross et al. 2011).
//!
//! The loss is [`losses::behaviour_cloning`], Σ w (tanh μ_T − â)² / B, minimised by its own
//! Adam over the policy's parameters of a [`Learner`]. Those parameters are the learner's, so
//! the learner's blob (`Learner::to_bytes`, `Learner::save`) holds the cloned policy, with
//! the critics and α as they were: a checkpoint that `capture evaluate` scores and that RL
//! goes on from. log σ_T is not trained.
//!
//! Two engines take the steps, chosen by [`Backend`]: candle's autograd (on the learner's
//! device) or the fused CPU kernels ([`crate::fused`]), which hold a flat copy of the policy and
//! write it back after each fit. Both draw the same minibatches from the same seed and compute
//! the same gradients (tested tensor by tensor below).
//!
//! With [`Cloning::standardize_inputs`] the fits take their steps on standardised
//! observations, (o − m) / s per entry with the mean m and standard deviation s of the rows of
//! the first fit (the usual input normalisation of behaviour cloning, as in robomimic). The
//! policy's first layer is moved into those coordinates before each fit,
//! W' = W·diag(s), b' = b + W·m, and back after it, so the network outside a fit is the same
//! function of the raw observation and every checkpoint keeps its format. The paper's state
//! mixes metres of distance with rad/s of joint speed and centimetres of P − x near the
//! grasp; standardised, every entry reaches the first layer at the same scale.

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::backend::Backend;
use crate::error::{AgentError, Result};
use crate::fused::cloning::FusedCloning;
use crate::learner::Learner;
use crate::losses;

/// Rows an expert labelled, borrowed: `obs` `[N, obs_dim]`, `labels` â and `weights` w
/// `[N, act_dim]`, row-major.
#[derive(Debug, Clone, Copy)]
pub struct LabelledBatch<'a> {
    pub obs: &'a [f32],
    pub labels: &'a [f32],
    pub weights: &'a [f32],
}

impl LabelledBatch<'_> {
    fn rows(&self, learner: &Learner) -> Result<usize> {
        let dims = learner.dims();
        let n = self.obs.len() / dims.obs_dim;
        let check = |column: &'static str, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(AgentError::Shape {
                    column,
                    expected,
                    got,
                })
            }
        };
        check("obs", self.obs.len(), n * dims.obs_dim)?;
        check("expert_action", self.labels.len(), n * dims.act_dim)?;
        check("expert_weight", self.weights.len(), n * dims.act_dim)?;
        Ok(n)
    }
}

/// Who takes the Adam steps.
enum Engine {
    Candle(crate::adam::Adam),
    Fused(Box<FusedCloning>),
}

/// The optimiser and sampler of behaviour cloning.
pub struct Cloning {
    engine: Engine,
    /// Whether the fits run on standardised observations, and, once the first fit has
    /// measured them, the rows' per-entry mean and scale.
    standardize: bool,
    input_scale: Option<InputScale>,
    rng: ChaCha8Rng,
    /// The learning rate it was made with.
    lr: f64,
    batch_size: usize,
    updates: u64,
}

impl std::fmt::Debug for Cloning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let engine = match self.engine {
            Engine::Candle(_) => Backend::Candle,
            Engine::Fused(_) => Backend::Fused,
        };
        f.debug_struct("Cloning")
            .field("engine", &engine)
            .field("batch_size", &self.batch_size)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl Cloning {
    /// Adam at learning rate `lr` over `learner`'s policy parameters, stepped by candle's
    /// autograd; minibatches of `batch_size` rows drawn with replacement, seeded by `seed`.
    pub fn new(learner: &Learner, lr: f64, batch_size: usize, seed: u64) -> Result<Self> {
        Self::on(Backend::Candle, 1, learner, lr, batch_size, seed)
    }

    /// As [`Cloning::new`], with the steps taken by `backend`: [`Backend::Fused`] runs them on
    /// the CPU kernels with `threads` threads (the learner must be on the CPU), and
    /// [`Backend::Candle`] on the learner's device.
    pub fn on(
        backend: Backend,
        threads: usize,
        learner: &Learner,
        lr: f64,
        batch_size: usize,
        seed: u64,
    ) -> Result<Self> {
        if !(lr > 0.0 && lr.is_finite()) || batch_size == 0 {
            return Err(AgentError::Config(format!(
                "behaviour cloning needs lr > 0 and batch_size > 0, not {lr} and {batch_size}"
            )));
        }
        let engine = match backend {
            Backend::Candle => Engine::Candle(crate::adam::Adam::new(
                crate::learner::named(
                    &crate::learner::parameter_names(&[crate::weights::POLICY]),
                    &learner.policy_vars,
                ),
                lr,
            )?),
            Backend::Fused => {
                if !learner.device().is_cpu() {
                    return Err(AgentError::Config(
                        "the fused behaviour cloning runs on the CPU; use the candle backend \
                         for a learner on a GPU"
                            .into(),
                    ));
                }
                Engine::Fused(Box::new(FusedCloning::new(learner, lr, threads)?))
            }
        };
        Ok(Self {
            engine,
            standardize: false,
            input_scale: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
            lr,
            batch_size,
            updates: 0,
        })
    }

    /// Fits on standardised observations (module docs). The mean and scale are measured on
    /// the rows of the first fit and kept for every later one, so that Adam's moments stay in
    /// one set of coordinates.
    pub fn standardize_inputs(mut self, on: bool) -> Self {
        self.standardize = on;
        self
    }

    /// The per-entry mean and scale the fits standardise with (`None` before the first fit, or
    /// without [`Cloning::standardize_inputs`]).
    pub fn input_scale(&self) -> Option<&InputScale> {
        self.input_scale.as_ref()
    }

    /// Steps taken so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// `updates` Adam steps on minibatches drawn from `rows`; returns the mean over those
    /// steps of the per-entry error Σ w (tanh μ_T − â)² / Σ w before each step.
    pub fn fit(
        &mut self,
        learner: &Learner,
        rows: LabelledBatch<'_>,
        updates: usize,
    ) -> Result<f64> {
        let lr = self.lr;
        self.fit_scheduled(learner, rows, updates, &|_| lr)
    }

    /// As [`Cloning::fit`], with the learning rate of step k (of `updates`) annealed from the
    /// rate it was made with down to `lr_end` along half a cosine,
    /// lr_k = lr_end + (lr − lr_end)·(1 + cos(π·k/updates))/2. The fit of a network to a
    /// teacher's labels ends in Adam's noise floor at a constant rate; annealing lowers that
    /// floor. The rate goes back to the one it was made with afterwards.
    pub fn fit_annealed(
        &mut self,
        learner: &Learner,
        rows: LabelledBatch<'_>,
        updates: usize,
        lr_end: f64,
    ) -> Result<f64> {
        if !(lr_end >= 0.0 && lr_end.is_finite()) {
            return Err(AgentError::Config(format!(
                "behaviour cloning's final learning rate must be finite and >= 0, not {lr_end}"
            )));
        }
        let lr = self.lr;
        let error = self.fit_scheduled(learner, rows, updates, &|k| {
            cosine_rate(lr, lr_end, k, updates)
        });
        if let Engine::Candle(optimizer) = &mut self.engine {
            optimizer.set_lr(lr);
        }
        error
    }

    /// `updates` Adam steps at the rate `rate(k)` for step k.
    fn fit_scheduled(
        &mut self,
        learner: &Learner,
        rows: LabelledBatch<'_>,
        updates: usize,
        rate: &dyn Fn(usize) -> f64,
    ) -> Result<f64> {
        let n = rows.rows(learner)?;
        if n == 0 {
            return Err(AgentError::Shape {
                column: "obs",
                expected: learner.dims().obs_dim,
                got: 0,
            });
        }
        let dims = learner.dims();
        let (o, a) = (dims.obs_dim, dims.act_dim);
        let b = self.batch_size;
        if self.standardize && self.input_scale.is_none() {
            self.input_scale = Some(InputScale::of(rows.obs, o));
        }
        let scale = self.input_scale.clone();
        if let Some(scale) = &scale {
            scale.move_first_layer(learner, Direction::IntoStandard)?;
        }
        let (mut obs, mut labels, mut weights) = (
            Vec::with_capacity(b * o),
            Vec::with_capacity(b * a),
            Vec::with_capacity(b * a),
        );
        if let Engine::Fused(fused) = &mut self.engine {
            fused.load_from(learner)?;
        }
        let mut total = 0.0;
        for k in 0..updates {
            obs.clear();
            labels.clear();
            weights.clear();
            for _ in 0..b {
                let r = self.rng.random_range(0..n);
                obs.extend_from_slice(&rows.obs[r * o..(r + 1) * o]);
                if let Some(scale) = &scale {
                    let at = obs.len() - o;
                    scale.apply(&mut obs[at..]);
                }
                labels.extend_from_slice(&rows.labels[r * a..(r + 1) * a]);
                weights.extend_from_slice(&rows.weights[r * a..(r + 1) * a]);
            }
            let value = match &mut self.engine {
                Engine::Candle(optimizer) => {
                    optimizer.set_lr(rate(k));
                    let device = learner.device();
                    let obs_t = Tensor::from_slice(&obs, (b, o), device)?;
                    let labels_t = Tensor::from_slice(&labels, (b, a), device)?;
                    let weights_t = Tensor::from_slice(&weights, (b, a), device)?;
                    let mean_action = learner.policy.forward(&obs_t)?.mean.tanh()?;
                    let loss = losses::behaviour_cloning(&mean_action, &labels_t, &weights_t)?;
                    let value = loss.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
                    optimizer.backward_step(&loss)?;
                    value
                }
                Engine::Fused(fused) => fused.step(&obs, &labels, &weights, b, rate(k)),
            };
            let weight_sum: f64 = weights.iter().map(|&w| f64::from(w)).sum();
            total += crate::update::bc_error(value, b, weight_sum);
            self.updates += 1;
        }
        if let Engine::Fused(fused) = &self.engine {
            fused.store_into(learner)?;
        }
        if let Some(scale) = &scale {
            scale.move_first_layer(learner, Direction::OutOfStandard)?;
        }
        Ok(if updates > 0 {
            total / updates as f64
        } else {
            0.0
        })
    }

    /// The per-entry error Σ w (tanh μ_T − â)² / Σ w of `learner`'s policy over every row of
    /// `rows` (no step taken): the fit on rows it was not trained on.
    pub fn error(learner: &Learner, rows: LabelledBatch<'_>) -> Result<f64> {
        Ok(ErrorSums::of(learner, rows)?.error())
    }
}

/// Below this standard deviation an observation entry is scaled by it instead (an entry
/// that barely varies in the rows is not blown up).
pub const INPUT_STD_FLOOR: f32 = 1e-2;

/// The per-entry mean m and scale s = max(std, [`INPUT_STD_FLOOR`]) of observations.
#[derive(Debug, Clone, PartialEq)]
pub struct InputScale {
    pub mean: Vec<f32>,
    pub scale: Vec<f32>,
}

/// Which way [`InputScale::move_first_layer`] moves the first layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    /// W' = W·diag(s), b' = b + W·m: the same function of (o − m) / s as before of o.
    IntoStandard,
    /// The inverse.
    OutOfStandard,
}

impl InputScale {
    /// The statistics of the rows of `obs` (`dim` entries each), summed in f64.
    pub fn of(obs: &[f32], dim: usize) -> Self {
        let n = (obs.len() / dim.max(1)).max(1) as f64;
        let mut sum = vec![0.0f64; dim];
        let mut square = vec![0.0f64; dim];
        for row in obs.chunks_exact(dim) {
            for (k, &x) in row.iter().enumerate() {
                sum[k] += f64::from(x);
                square[k] += f64::from(x) * f64::from(x);
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let scale = square
            .iter()
            .zip(&mean)
            .map(|(q, m)| ((q / n - m * m).max(0.0).sqrt() as f32).max(INPUT_STD_FLOOR))
            .collect();
        Self {
            mean: mean.into_iter().map(|m| m as f32).collect(),
            scale,
        }
    }

    /// Standardises one observation in place.
    pub fn apply(&self, row: &mut [f32]) {
        for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
            *x = (*x - m) / s;
        }
    }

    /// Rewrites `learner`'s `policy.fc1` (weight `[hidden, obs_dim]`, bias `[hidden]`) so
    /// that the network computes the same function in the other coordinates.
    fn move_first_layer(&self, learner: &Learner, direction: Direction) -> Result<()> {
        let vars = crate::learner::named(
            &crate::learner::parameter_names(&[crate::weights::POLICY]),
            &learner.policy_vars,
        );
        let find = |name: &str| {
            vars.iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| v.clone())
                .ok_or_else(|| AgentError::Weights(format!("missing tensor {name}")))
        };
        let (weight, bias) = (find("policy.fc1.weight")?, find("policy.fc1.bias")?);
        let device = learner.device();
        let mut w = weight
            .as_tensor()
            .to_device(&candle_core::Device::Cpu)?
            .to_vec2::<f32>()?;
        let mut b = bias
            .as_tensor()
            .to_device(&candle_core::Device::Cpu)?
            .to_vec1::<f32>()?;
        let (hidden, input) = (w.len(), self.mean.len());
        for (row, bias) in w.iter_mut().zip(b.iter_mut()) {
            if row.len() != input {
                return Err(AgentError::Shape {
                    column: "obs",
                    expected: row.len(),
                    got: input,
                });
            }
            if direction == Direction::OutOfStandard {
                for (x, s) in row.iter_mut().zip(&self.scale) {
                    *x /= s;
                }
            }
            let shift: f64 = row
                .iter()
                .zip(&self.mean)
                .map(|(x, m)| f64::from(*x) * f64::from(*m))
                .sum();
            *bias = match direction {
                Direction::IntoStandard => (f64::from(*bias) + shift) as f32,
                Direction::OutOfStandard => (f64::from(*bias) - shift) as f32,
            };
            if direction == Direction::IntoStandard {
                for (x, s) in row.iter_mut().zip(&self.scale) {
                    *x *= s;
                }
            }
        }
        let flat: Vec<f32> = w.into_iter().flatten().collect();
        weight.set(&Tensor::from_vec(flat, (hidden, input), device)?)?;
        bias.set(&Tensor::from_vec(b, hidden, device)?)?;
        Ok(())
    }
}

/// The learning rate of step `k` of `n` on half a cosine from `from` (k = 0) towards `to`
/// (reached at k = n).
pub fn cosine_rate(from: f64, to: f64, k: usize, n: usize) -> f64 {
    if n == 0 {
        return from;
    }
    let phase = std::f64::consts::PI * k as f64 / n as f64;
    to + (from - to) * (1.0 + phase.cos()) / 2.0
}

/// Σ w (tanh μ_T − â)² and Σ w over some rows: the parts of [`Cloning::error`], which add up
/// over disjoint sets of rows.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorSums {
    pub squared: f64,
    pub weight: f64,
}

impl ErrorSums {
    /// The sums of `learner`'s deterministic policy over every row of `rows`.
    pub fn of(learner: &Learner, rows: LabelledBatch<'_>) -> Result<Self> {
        let n = rows.rows(learner)?;
        let (o, a) = (learner.dims().obs_dim, learner.dims().act_dim);
        let mut sums = Self::default();
        const CHUNK: usize = 4096;
        for start in (0..n).step_by(CHUNK) {
            let m = CHUNK.min(n - start);
            let obs = Tensor::from_slice(
                &rows.obs[start * o..(start + m) * o],
                (m, o),
                learner.device(),
            )?;
            let action = learner
                .policy
                .deterministic(&obs)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            for (k, value) in action.iter().enumerate() {
                let w = f64::from(rows.weights[start * a + k]);
                let gap = f64::from(*value) - f64::from(rows.labels[start * a + k]);
                sums.squared += w * gap * gap;
                sums.weight += w;
            }
        }
        Ok(sums)
    }

    /// The sums of two disjoint sets of rows together.
    pub fn plus(self, other: Self) -> Self {
        Self {
            squared: self.squared + other.squared,
            weight: self.weight + other.weight,
        }
    }

    /// Σ w (tanh μ_T − â)² / Σ w (0 without weight).
    pub fn error(self) -> f64 {
        if self.weight > 0.0 {
            self.squared / self.weight
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Dims, OacConfig};
    use candle_core::Device;

    /// The tests' small problem: 4 observation entries, 2 action entries, 64×64 layers.
    fn small() -> (Dims, OacConfig) {
        let dims = Dims {
            obs_dim: 4,
            act_dim: 2,
        };
        let cfg = OacConfig {
            hidden_sizes: [64, 64],
            ..OacConfig::oac_reference()
        };
        (dims, cfg)
    }

    /// Cloning fits a fixed smooth map of the observation: the error on rows it never saw
    /// falls tenfold, the critics do not move, and entries of weight 0 are not fitted.
    #[test]
    fn cloning_fits_a_smooth_expert_and_leaves_the_critics_alone() {
        let (dims, cfg) = small();
        let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let make = |rng: &mut ChaCha8Rng, n: usize| {
            let obs: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let mut labels = Vec::new();
            let mut weights = Vec::new();
            for r in 0..n {
                let x = &obs[r * 4..(r + 1) * 4];
                labels.push((0.8 * (x[0] - 0.5 * x[1])).tanh());
                // The second entry is noise of weight 0: it must not be learned.
                labels.push(rng.random_range(-1.0f32..1.0));
                weights.extend([1.0, 0.0]);
            }
            (obs, labels, weights)
        };
        let (obs, labels, weights) = make(&mut rng, 2048);
        let (test_obs, test_labels, test_weights) = make(&mut rng, 512);
        let test = LabelledBatch {
            obs: &test_obs,
            labels: &test_labels,
            weights: &test_weights,
        };
        let before = Cloning::error(&learner, test).expect("error");
        let critic_before = learner.to_bytes().expect("blob");
        let mut cloning = Cloning::new(&learner, 1e-3, 128, 0).expect("cloning");
        let train = LabelledBatch {
            obs: &obs,
            labels: &labels,
            weights: &weights,
        };
        cloning.fit(&learner, train, 1500).expect("fit");
        let after = Cloning::error(&learner, test).expect("error");
        assert!(after < before / 10.0, "{before} -> {after}");
        assert_eq!(cloning.updates(), 1500);
        // Only the policy moved.
        let names = crate::weights::learner_tensor_names();
        let old = crate::weights::from_safetensors(&critic_before, &Device::Cpu).expect("old");
        let new =
            crate::weights::from_safetensors(&learner.to_bytes().expect("blob"), &Device::Cpu)
                .expect("new");
        for name in names {
            let same = old[&name]
                .sub(&new[&name])
                .and_then(|d| d.abs())
                .and_then(|d| d.max_all())
                .and_then(|d| d.to_scalar::<f32>())
                .expect("diff")
                == 0.0;
            assert_eq!(same, !name.starts_with("policy."), "{name}");
        }
        // Wrong shapes are an error, not a panic.
        let bad = LabelledBatch {
            obs: &obs[..5],
            labels: &labels,
            weights: &weights,
        };
        assert!(cloning.fit(&learner, bad, 1).is_err());
    }

    /// Rows of a random problem of `dims`: observations in [−1, 1], labels in (−1, 1), and
    /// weights of which a fifth are 0.
    fn random_rows(dims: Dims, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs = (0..n * dims.obs_dim)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let labels = (0..n * dims.act_dim)
            .map(|_| rng.random_range(-0.99f32..0.99))
            .collect();
        let weights = (0..n * dims.act_dim)
            .map(|_| {
                if rng.random_bool(0.2) {
                    0.0
                } else {
                    rng.random_range(0.5f32..2.0)
                }
            })
            .collect();
        (obs, labels, weights)
    }

    /// Labels `label(o)` of every 4-entry row of `obs` for the [`small`] networks, all
    /// weighted 1.
    fn labels_of(obs: &[f32], label: impl Fn(&[f32]) -> [f32; 2]) -> (Vec<f32>, Vec<f32>) {
        let labels: Vec<f32> = obs.chunks_exact(4).flat_map(label).collect();
        let weights = vec![1.0f32; labels.len()];
        (labels, weights)
    }

    /// ‖x‖ of a tensor, in f64.
    fn norm(tensor: &Tensor) -> f64 {
        tensor
            .to_dtype(candle_core::DType::F64)
            .and_then(|t| t.sqr()?.sum_all()?.sqrt()?.to_scalar::<f64>())
            .expect("norm")
    }

    /// The fused step's gradients of every policy tensor equal candle's autograd on the same
    /// parameters and minibatch, to a relative 1e-4 per tensor (both in f32): at the capture
    /// task's sizes (obs 66, act 14, 256×256, batch 256) on one thread and two, and on a
    /// batch of 3 (the few-row products). The loss values agree too.
    #[test]
    fn fused_gradients_equal_candles_tensor_by_tensor() {
        let dims = crate::CAPTURE_DIMS;
        let cfg = OacConfig::oac_reference();
        assert_eq!(cfg.hidden_sizes, [256, 256]);
        let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
        for (rows, threads) in [(256, 1), (256, 2), (3, 1), (3, 2)] {
            let (obs, labels, weights) = random_rows(dims, rows, rows as u64);
            let (o, a) = (dims.obs_dim, dims.act_dim);
            let obs_t = Tensor::from_slice(&obs, (rows, o), &Device::Cpu).expect("obs");
            let labels_t = Tensor::from_slice(&labels, (rows, a), &Device::Cpu).expect("labels");
            let weights_t = Tensor::from_slice(&weights, (rows, a), &Device::Cpu).expect("weights");
            let mean_action = learner
                .policy
                .forward(&obs_t)
                .and_then(|out| Ok(out.mean.tanh()?))
                .expect("forward");
            let loss =
                losses::behaviour_cloning(&mean_action, &labels_t, &weights_t).expect("loss");
            let want_loss = loss.to_scalar::<f32>().expect("scalar");
            let grads = loss.backward().expect("backward");
            let mut fused = FusedCloning::new(&learner, 1e-3, threads).expect("fused");
            let got_loss = fused.gradients_of(&obs, &labels, &weights, rows);
            assert!(
                (got_loss - f64::from(want_loss)).abs() <= 1e-5 * f64::from(want_loss),
                "loss {got_loss} against {want_loss}"
            );
            let got = fused.gradients().expect("gradients");
            let vars = crate::learner::named(
                &crate::learner::parameter_names(&[crate::weights::POLICY]),
                &learner.policy_vars,
            );
            assert_eq!(vars.len(), 6);
            assert_eq!(got.len(), 6);
            for (name, var) in vars {
                let want = grads.get(var.as_tensor()).expect("candle's gradient");
                let (_, actual) = got.iter().find(|(n, _)| *n == name).expect("tensor");
                assert_eq!(want.dims(), actual.dims(), "{name}");
                let gap = norm(&(actual - want).expect("gap"));
                let scale = norm(want);
                assert!(scale > 1e-7, "{name}: candle's gradient vanishes");
                assert!(
                    gap <= 1e-4 * scale,
                    "{name}, {rows} rows, {threads} threads: ‖Δ‖ {gap:e} against ‖g‖ {scale:e}"
                );
            }
        }
    }

    /// Both engines, from the same start and seed, draw the same minibatches and fit alike: the
    /// errors on the training rows after 300 steps agree to 2 %, both far below the start, and
    /// the fused engine wrote its parameters back into the learner (which the error reads).
    /// Bad rows are an error for either engine.
    #[test]
    fn the_fused_engine_fits_as_candle_does() {
        let (dims, cfg) = small();
        let (obs, _, weights) = random_rows(dims, 1024, 9);
        let labels: Vec<f32> = (0..1024)
            .flat_map(|r| {
                let x = &obs[r * 4..(r + 1) * 4];
                [
                    (0.8 * (x[0] - 0.5 * x[1])).tanh(),
                    (0.6 * x[2] * x[3]).tanh(),
                ]
            })
            .collect();
        let rows = LabelledBatch {
            obs: &obs,
            labels: &labels,
            weights: &weights,
        };
        let start = Cloning::error(
            &Learner::new(&cfg, dims, &Device::Cpu).expect("learner"),
            rows,
        )
        .expect("error");
        let fitted = |backend: Backend, threads: usize| {
            let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
            let mut cloning =
                Cloning::on(backend, threads, &learner, 1e-3, 64, 4).expect("cloning");
            let during = cloning
                .fit_annealed(&learner, rows, 300, 1e-4)
                .expect("fit");
            assert_eq!(cloning.updates(), 300);
            let after = Cloning::error(&learner, rows).expect("error");
            let blob = learner.to_bytes().expect("blob");
            let bad = LabelledBatch {
                obs: &obs[..5],
                labels: &labels,
                weights: &weights,
            };
            assert!(cloning.fit(&learner, bad, 1).is_err());
            (during, after, blob)
        };
        let (candle_during, candle_after, _) = fitted(Backend::Candle, 1);
        let (fused_during, fused_after, fused_blob) = fitted(Backend::Fused, 1);
        assert!(candle_after < start / 5.0, "{start} -> {candle_after}");
        for (got, want) in [(fused_during, candle_during), (fused_after, candle_after)] {
            assert!(
                (got - want).abs() <= 0.02 * want,
                "fused {got} against candle {want}"
            );
        }
        // The fused fit cuts every minibatch in the same two halves whatever its threads, so
        // two threads give the same weights, bit for bit.
        let (_, _, two_threads) = fitted(Backend::Fused, 2);
        assert!(fused_blob == two_threads, "the fit depends on the threads");
    }

    #[test]
    fn the_cosine_rate_runs_from_the_start_rate_to_the_end_rate() {
        assert_eq!(cosine_rate(1e-3, 1e-5, 0, 100), 1e-3);
        assert!((cosine_rate(1e-3, 1e-5, 50, 100) - (1e-3 + 1e-5) / 2.0).abs() < 1e-15);
        assert!((cosine_rate(1e-3, 1e-5, 100, 100) - 1e-5).abs() < 1e-15);
        assert!(cosine_rate(1e-3, 1e-5, 90, 100) < cosine_rate(1e-3, 1e-5, 80, 100));
        assert_eq!(cosine_rate(1e-3, 0.0, 0, 0), 1e-3);
    }

    /// From the same start, on the same minibatches, a fit annealed to a small rate ends with
    /// a lower error on its training rows than one at the constant rate; an annealed fit whose
    /// end rate is the start rate is the constant fit, step for step.
    #[test]
    fn annealing_the_rate_lowers_the_fit_error() {
        let (dims, cfg) = small();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 2048;
        let obs: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let (labels, weights) = labels_of(&obs, |x| {
            [
                (0.8 * (x[0] - 0.5 * x[1])).tanh(),
                (0.6 * x[2] * x[3]).tanh(),
            ]
        });
        let rows = LabelledBatch {
            obs: &obs,
            labels: &labels,
            weights: &weights,
        };
        let fitted = |anneal_to: Option<f64>| {
            let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
            // A high rate and small minibatches: the constant fit soon stops improving and
            // jitters at Adam's noise floor, which the annealed fit settles below.
            let mut cloning = Cloning::new(&learner, 1e-2, 16, 0).expect("cloning");
            match anneal_to {
                None => cloning.fit(&learner, rows, 2000),
                Some(lr_end) => cloning.fit_annealed(&learner, rows, 2000, lr_end),
            }
            .expect("fit");
            (
                Cloning::error(&learner, rows).expect("error"),
                learner.to_bytes().expect("blob"),
            )
        };
        let (constant, constant_blob) = fitted(None);
        let (annealed, _) = fitted(Some(1e-5));
        assert!(
            annealed < 0.8 * constant,
            "annealed {annealed} against constant {constant}"
        );
        let (same, same_blob) = fitted(Some(1e-2));
        assert_eq!((same, same_blob), (constant, constant_blob));
        let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
        let mut cloning = Cloning::new(&learner, 1e-2, 16, 0).expect("cloning");
        assert!(cloning.fit_annealed(&learner, rows, 1, f64::NAN).is_err());
    }

    /// Moving the first layer into standardised coordinates leaves the policy the same
    /// function: its action on (o − m) / s then equals the original's on o, and moving back
    /// restores the original weights.
    #[test]
    fn the_first_layer_moves_into_standard_coordinates_and_back() {
        let dims = crate::CAPTURE_DIMS;
        let cfg = OacConfig::oac_reference();
        let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
        let o = dims.obs_dim;
        let (mut obs, _, _) = random_rows(dims, 64, 1);
        for (k, x) in obs.iter_mut().enumerate() {
            // Entries of very different sizes and offsets, as in the capture state.
            *x = *x * [2.0, 0.05, 0.01, 1.0][k % o % 4] + [1.5, -0.3, 0.0, 0.2][k % o % 4];
        }
        let scale = InputScale::of(&obs, o);
        assert!(scale.scale.iter().all(|&s| s >= INPUT_STD_FLOOR));
        let action = |learner: &Learner, obs: &[f32]| {
            let t = Tensor::from_slice(obs, (obs.len() / o, o), &Device::Cpu).expect("obs");
            learner
                .policy
                .deterministic(&t)
                .and_then(|a| Ok(a.flatten_all()?.to_vec1::<f32>()?))
                .expect("action")
        };
        let before = action(&learner, &obs);
        let blob = learner.to_bytes().expect("blob");
        scale
            .move_first_layer(&learner, Direction::IntoStandard)
            .expect("into");
        let mut standard = obs.clone();
        for row in standard.chunks_exact_mut(o) {
            scale.apply(row);
        }
        let largest_gap = |other: &[f32]| {
            before
                .iter()
                .zip(other)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max)
        };
        let gap = largest_gap(&action(&learner, &standard));
        assert!(
            gap < 1e-4,
            "the moved layer computes another function: {gap}"
        );
        assert!(action(&learner, &obs) != before, "the layer did not move");
        scale
            .move_first_layer(&learner, Direction::OutOfStandard)
            .expect("out");
        let gap = largest_gap(&action(&learner, &obs));
        assert!(gap < 1e-4, "moving back changed the policy: {gap}");
        let old = crate::weights::from_safetensors(&blob, &Device::Cpu).expect("old");
        let new =
            crate::weights::from_safetensors(&learner.to_bytes().expect("blob"), &Device::Cpu)
                .expect("new");
        let w = (&old["policy.fc1.weight"] - &new["policy.fc1.weight"]).expect("gap");
        assert!(norm(&w) <= 1e-5 * norm(&old["policy.fc1.weight"]));
        // A scale of another width is an error, not a panic.
        let narrow = InputScale::of(&obs[..4 * 8], 4);
        assert!(
            narrow
                .move_first_layer(&learner, Direction::IntoStandard)
                .is_err()
        );
    }

    /// On observations whose entries differ in scale by 10⁴ (a label that rests on an entry of
    /// centimetres beside entries of tens of metres), a fit on standardised inputs ends with
    /// under a hundredth of the error of the same fit on raw inputs (2.3e-5 against 0.097
    /// here), with either engine; the error is
    /// measured on the raw rows, so the fitted layer was moved back.
    #[test]
    fn standardised_inputs_fit_badly_scaled_entries_better() {
        let (dims, cfg) = small();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 2048;
        let obs: Vec<f32> = (0..n * 4)
            .map(|k| {
                let x = rng.random_range(-1.0f32..1.0);
                [50.0 + 30.0 * x, 0.01 * x, 2.0 + x, 0.003 * x][k % 4]
            })
            .collect();
        let (labels, weights) = labels_of(&obs, |x| {
            [
                (60.0 * x[1]).tanh(),
                (200.0 * x[3] - 0.3 * (x[2] - 2.0)).tanh(),
            ]
        });
        let rows = LabelledBatch {
            obs: &obs,
            labels: &labels,
            weights: &weights,
        };
        for backend in [Backend::Candle, Backend::Fused] {
            let fitted = |standardize: bool| {
                let learner = Learner::new(&cfg, dims, &Device::Cpu).expect("learner");
                let mut cloning = Cloning::on(backend, 1, &learner, 3e-3, 64, 2)
                    .expect("cloning")
                    .standardize_inputs(standardize);
                cloning
                    .fit_annealed(&learner, rows, 2000, 1e-4)
                    .expect("fit");
                assert_eq!(cloning.input_scale().is_some(), standardize);
                Cloning::error(&learner, rows).expect("error")
            };
            let (raw, standard) = (fitted(false), fitted(true));
            assert!(
                standard < 0.01 * raw,
                "{backend:?}: standardised {standard} against raw {raw}"
            );
        }
    }
}
