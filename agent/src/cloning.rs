//! [`Cloning`]: behaviour cloning of the policy's deterministic action tanh(μ_T) on rows
//! labelled by an expert, with no RL term: the pre-training of "BC, then RL", and the fit of
//! each DAgger round (Ross et al. 2011).
//!
//! The loss is [`losses::behaviour_cloning`], Σ w (tanh μ_T − â)² / B, minimised by its own
//! Adam over the policy's parameters of a [`Learner`]. Those parameters are the learner's, so
//! the learner's blob (`Learner::to_bytes`, `Learner::save`) holds the cloned policy, with
//! the critics and α as they were: a checkpoint that `capture evaluate` scores and that RL
//! goes on from. log σ_T is not trained.

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{AgentError, Result};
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

/// The optimiser and sampler of behaviour cloning.
pub struct Cloning {
    optimizer: crate::adam::Adam,
    rng: ChaCha8Rng,
    /// The learning rate it was made with.
    lr: f64,
    batch_size: usize,
    updates: u64,
}

impl std::fmt::Debug for Cloning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cloning")
            .field("batch_size", &self.batch_size)
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

impl Cloning {
    /// Adam at learning rate `lr` over `learner`'s policy parameters; minibatches of
    /// `batch_size` rows drawn with replacement, seeded by `seed`.
    pub fn new(learner: &Learner, lr: f64, batch_size: usize, seed: u64) -> Result<Self> {
        if !(lr > 0.0 && lr.is_finite()) || batch_size == 0 {
            return Err(AgentError::Config(format!(
                "behaviour cloning needs lr > 0 and batch_size > 0, not {lr} and {batch_size}"
            )));
        }
        Ok(Self {
            optimizer: crate::adam::Adam::new(
                crate::learner::named(
                    &crate::learner::parameter_names(&[crate::weights::POLICY]),
                    &learner.policy_vars,
                ),
                lr,
            )?,
            rng: ChaCha8Rng::seed_from_u64(seed),
            lr,
            batch_size,
            updates: 0,
        })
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
        self.optimizer.set_lr(lr);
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
        let (mut obs, mut labels, mut weights) = (
            Vec::with_capacity(b * o),
            Vec::with_capacity(b * a),
            Vec::with_capacity(b * a),
        );
        let mut total = 0.0;
        for k in 0..updates {
            self.optimizer.set_lr(rate(k));
            obs.clear();
            labels.clear();
            weights.clear();
            for _ in 0..b {
                let r = self.rng.random_range(0..n);
                obs.extend_from_slice(&rows.obs[r * o..(r + 1) * o]);
                labels.extend_from_slice(&rows.labels[r * a..(r + 1) * a]);
                weights.extend_from_slice(&rows.weights[r * a..(r + 1) * a]);
            }
            let device = learner.device();
            let obs_t = Tensor::from_slice(&obs, (b, o), device)?;
            let labels_t = Tensor::from_slice(&labels, (b, a), device)?;
            let weights_t = Tensor::from_slice(&weights, (b, a), device)?;
            let mean_action = learner.policy.forward(&obs_t)?.mean.tanh()?;
            let loss = losses::behaviour_cloning(&mean_action, &labels_t, &weights_t)?;
            let weight_sum: f64 = weights.iter().map(|&w| f64::from(w)).sum();
            let value = loss.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?;
            total += crate::update::bc_error(value, b, weight_sum);
            self.optimizer.backward_step(&loss)?;
            self.updates += 1;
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
        let labels: Vec<f32> = (0..n)
            .flat_map(|r| {
                let x = &obs[r * 4..(r + 1) * 4];
                [
                    (0.8 * (x[0] - 0.5 * x[1])).tanh(),
                    (0.6 * x[2] * x[3]).tanh(),
                ]
            })
            .collect();
        let weights = vec![1.0f32; n * 2];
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
}
