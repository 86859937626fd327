//! Throughput of the learner (updates/s) and of the actor (exploration actions/s) at the capture
//! task's sizes: obs 66, act 14, hidden 256×256, f32, CPU unless the `cuda` feature finds a GPU.
//!
//! Thread count: candle reads `RAYON_NUM_THREADS` (matmul) and `CANDLE_NUM_THREADS` (its
//! element-wise pool) once, at first use; set them before the first tensor op (the CLI's
//! `--threads` does). Reports give the count candle uses.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::batch::Batch;
use crate::config::{CAPTURE_DIMS, Dims, OacConfig};
use crate::device::default_device;
use crate::error::{AgentError, Result};
use crate::fused::{FusedActor, FusedLearner, peak_matmul_gflops, update_matmul_flops};
use crate::learner::Learner;
use crate::noise::{standard_normal, uniform_actions};

/// Hidden width used by the benchmarks (both layers).
pub const BENCH_HIDDEN: usize = 256;

/// Which code [`learner`] and [`act`] time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Implementation {
    /// [`crate::FusedLearner`] / [`crate::FusedActor`]: hand-written CPU code over flat buffers.
    Fused,
    /// [`Learner`] / [`crate::Actor`]: straightforward candle with autograd (and
    /// its own Adam, the arithmetic of `candle_nn::AdamW`).
    CandleAutograd,
}

impl Implementation {
    /// Both implementations.
    pub const ALL: [Implementation; 2] = [Implementation::Fused, Implementation::CandleAutograd];

    /// The name used in reports and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Implementation::Fused => "fused",
            Implementation::CandleAutograd => "candle-autograd",
        }
    }
}

impl std::str::FromStr for Implementation {
    type Err = AgentError;

    fn from_str(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|implementation| implementation.name() == name)
            .ok_or_else(|| {
                AgentError::Config(format!(
                    "unknown learner implementation {name:?} (expected \"fused\" or \"candle-autograd\")"
                ))
            })
    }
}

/// Parameters of [`learner`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerBenchConfig {
    /// The learner to time.
    pub implementation: Implementation,
    /// Transitions per update (the torch reference uses 256).
    pub batch: usize,
    /// Untimed updates first.
    pub warmup_updates: usize,
    /// Updates per timed round.
    pub updates_per_round: usize,
    /// Timed rounds; the report gives median, min and max.
    pub rounds: usize,
    /// Seed of the parameters and of the fixed batch.
    pub seed: u64,
}

impl Default for LearnerBenchConfig {
    fn default() -> Self {
        Self {
            implementation: Implementation::Fused,
            batch: 256,
            warmup_updates: 20,
            updates_per_round: 100,
            rounds: 5,
            seed: 0,
        }
    }
}

/// Result of [`learner`].
#[derive(Debug, Clone, Serialize)]
pub struct LearnerBenchReport {
    /// `"fused"` or `"candle-autograd"`.
    pub implementation: &'static str,
    /// The device, e.g. `"cpu"`.
    pub device: String,
    /// Threads candle uses (`candle_core::utils::get_num_threads`).
    pub threads: usize,
    /// Transitions per update.
    pub batch: usize,
    /// Observation size (66).
    pub obs_dim: usize,
    /// Action size (14).
    pub act_dim: usize,
    /// Hidden width (256, both layers).
    pub hidden: usize,
    /// Timed rounds.
    pub rounds: usize,
    /// Updates per round.
    pub updates_per_round: usize,
    /// Median over rounds of updates per second.
    pub updates_per_s: f64,
    /// Slowest round.
    pub min_updates_per_s: f64,
    /// Fastest round.
    pub max_updates_per_s: f64,
    /// Every round, in order.
    pub round_updates_per_s: Vec<f64>,
    /// Critic loss of the last update (a sanity value: finite).
    pub last_critic_loss: f64,
    /// Matmul FLOPs of one update as the fused learner runs it
    /// ([`crate::fused::update_matmul_flops`]), whichever implementation is timed.
    pub matmul_flops_per_update: u64,
    /// `updates_per_s` × `matmul_flops_per_update`, in GFLOP/s.
    pub gflops_per_s: f64,
    /// The learner's matmul on a 1024³ product with the same threads, in GFLOP/s, the best of
    /// runs before and after the timed rounds: the practical peak of this machine's cores for
    /// this code (CPU only; `None` elsewhere). On a noisy machine a quiet stretch during the
    /// rounds can put `fraction_of_peak` above 1.
    pub peak_matmul_gflops_per_s: Option<f64>,
    /// `gflops_per_s` ÷ `peak_matmul_gflops_per_s`.
    pub fraction_of_peak: Option<f64>,
    /// The widest x86 vector extensions this CPU has (`"avx512f"`, `"avx2+fma"`, ...), since
    /// they set the peak: gemm 0.19 on stable Rust uses AVX2 and FMA at most.
    pub cpu_simd: &'static str,
}

/// The widest vector extensions of this CPU, as [`LearnerBenchReport::cpu_simd`] names them.
pub fn cpu_simd() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            "avx512f"
        } else if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            "avx2+fma"
        } else if std::arch::is_x86_feature_detected!("avx") {
            "avx"
        } else {
            "sse2"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// Side of the square product that [`learner`] times as the practical peak.
pub const PEAK_MATMUL_SIZE: usize = 1024;

/// Timed runs of that product, before and after the rounds each (about 0.2 s at 100 GFLOP/s).
const PEAK_MATMUL_REPS: usize = 10;

/// Parameters of [`act`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActBenchConfig {
    /// The actor to time.
    pub implementation: Implementation,
    /// Observations per call (vectorised environments); default 1, 8, 32.
    pub batch_sizes: Vec<usize>,
    /// Untimed calls per batch size first.
    pub warmup_calls: usize,
    /// Calls per timed round.
    pub calls_per_round: usize,
    /// Timed rounds per batch size.
    pub rounds: usize,
    /// Seed of the parameters, observations and noise.
    pub seed: u64,
}

impl Default for ActBenchConfig {
    fn default() -> Self {
        Self {
            implementation: Implementation::Fused,
            batch_sizes: vec![1, 8, 32],
            warmup_calls: 20,
            calls_per_round: 200,
            rounds: 5,
            seed: 0,
        }
    }
}

/// One batch size of [`ActBenchReport`].
#[derive(Debug, Clone, Serialize)]
pub struct ActBenchRow {
    /// Observations per call.
    pub batch: usize,
    /// Median calls per second.
    pub calls_per_s: f64,
    /// Median actions per second (calls/s × batch).
    pub actions_per_s: f64,
    /// Slowest round, actions per second.
    pub min_actions_per_s: f64,
    /// Fastest round, actions per second.
    pub max_actions_per_s: f64,
}

/// Result of [`act`]: optimistic exploration actions (policy forward, both critics forward and
/// backward to the action, shift, tanh) per second.
#[derive(Debug, Clone, Serialize)]
pub struct ActBenchReport {
    /// `"fused"` or `"candle-autograd"`.
    pub implementation: &'static str,
    /// The device, e.g. `"cpu"`.
    pub device: String,
    /// Threads candle uses.
    pub threads: usize,
    /// Observation size (66).
    pub obs_dim: usize,
    /// Action size (14).
    pub act_dim: usize,
    /// Hidden width (256).
    pub hidden: usize,
    /// Timed rounds per batch size.
    pub rounds: usize,
    /// One row per batch size.
    pub rows: Vec<ActBenchRow>,
}

fn bench_config(seed: u64) -> OacConfig {
    OacConfig {
        hidden_sizes: [BENCH_HIDDEN; 2],
        seed,
        ..OacConfig::oac_reference()
    }
}

/// A fixed random batch like the torch reference's: obs, next_obs ~ N(0, 1), actions
/// U(−1, 1), rewards N(0, 1), 5 % terminated.
pub fn random_batch(dims: Dims, rows: usize, seed: u64) -> Result<Batch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cpu = candle_core::Device::Cpu;
    let normal = |rng: &mut ChaCha8Rng, cols: usize| -> Result<Vec<f32>> {
        Ok(standard_normal(rng, rows, cols, &cpu)?
            .flatten_all()?
            .to_vec1::<f32>()?)
    };
    let obs = normal(&mut rng, dims.obs_dim)?;
    let next_obs = normal(&mut rng, dims.obs_dim)?;
    let reward = normal(&mut rng, 1)?;
    let action = uniform_actions(&mut rng, rows, dims.act_dim);
    let terminated = uniform_actions(&mut rng, rows, 1)
        .into_iter()
        .map(|u| if u > 0.9 { 1.0 } else { 0.0 })
        .collect();
    Ok(Batch {
        obs,
        action,
        reward,
        next_obs,
        terminated,
        ..Batch::default()
    })
}

fn summary(mut rates: Vec<f64>) -> (f64, f64, f64) {
    rates.sort_by(f64::total_cmp);
    let median = rates.get(rates.len() / 2).copied().unwrap_or(0.0);
    let min = rates.first().copied().unwrap_or(0.0);
    let max = rates.last().copied().unwrap_or(0.0);
    (median, min, max)
}

fn device_name(device: &candle_core::Device) -> String {
    match device {
        candle_core::Device::Cpu => "cpu".to_owned(),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// Times full learner updates on one fixed batch (sampling from replay is not timed). The fused
/// learner always runs on the CPU; the candle one on [`default_device`].
pub fn learner(cfg: &LearnerBenchConfig) -> Result<LearnerBenchReport> {
    if cfg.rounds == 0 || cfg.updates_per_round == 0 || cfg.batch == 0 {
        return Err(AgentError::Config(
            "rounds, updates_per_round and batch must be positive".into(),
        ));
    }
    let dims = CAPTURE_DIMS;
    let batch = random_batch(dims, cfg.batch, cfg.seed.wrapping_add(1))?;
    let (device, mut step): (_, Box<dyn FnMut() -> Result<f64>>) = match cfg.implementation {
        Implementation::Fused => {
            let mut fused = FusedLearner::new(&bench_config(cfg.seed), dims)?;
            let step = move || Ok(fused.update(&batch)?.critic_loss);
            (candle_core::Device::Cpu, Box::new(step))
        }
        Implementation::CandleAutograd => {
            let device = default_device()?;
            let mut learner = Learner::new(&bench_config(cfg.seed), dims, &device)?;
            let tensors = batch.to_tensors(dims, &device)?;
            let step = move || Ok(learner.update_tensors(&tensors)?.critic_loss);
            (device, Box::new(step))
        }
    };
    let on_cpu = matches!(device, candle_core::Device::Cpu);
    let threads = candle_core::utils::get_num_threads();
    let peak_before =
        on_cpu.then(|| peak_matmul_gflops(PEAK_MATMUL_SIZE, PEAK_MATMUL_REPS, threads));
    let mut last = f64::NAN;
    for _ in 0..cfg.warmup_updates {
        last = step()?;
    }
    let mut rates = Vec::with_capacity(cfg.rounds);
    for _ in 0..cfg.rounds {
        let start = Instant::now();
        for _ in 0..cfg.updates_per_round {
            last = step()?;
        }
        rates.push(cfg.updates_per_round as f64 / start.elapsed().as_secs_f64());
    }
    let (median, min, max) = summary(rates.clone());
    let flops = update_matmul_flops(dims, [BENCH_HIDDEN; 2], cfg.batch);
    let gflops_per_s = median * flops as f64 / 1e9;
    let peak = peak_before.map(|before| {
        before.max(peak_matmul_gflops(
            PEAK_MATMUL_SIZE,
            PEAK_MATMUL_REPS,
            threads,
        ))
    });
    Ok(LearnerBenchReport {
        implementation: cfg.implementation.name(),
        device: device_name(&device),
        threads,
        batch: cfg.batch,
        obs_dim: dims.obs_dim,
        act_dim: dims.act_dim,
        hidden: BENCH_HIDDEN,
        rounds: cfg.rounds,
        updates_per_round: cfg.updates_per_round,
        updates_per_s: median,
        min_updates_per_s: min,
        max_updates_per_s: max,
        round_updates_per_s: rates,
        last_critic_loss: last,
        matmul_flops_per_update: flops,
        gflops_per_s,
        peak_matmul_gflops_per_s: peak,
        fraction_of_peak: peak.map(|p| gflops_per_s / p),
        cpu_simd: cpu_simd(),
    })
}

/// One exploration call: B × obs_dim observations in, B × act_dim actions out.
type ExploreFn = dyn FnMut(&[f32]) -> Result<Vec<f32>>;

/// Times optimistic exploration (β_UB = 4.66, δ = 23.53) for each batch size, with
/// [`crate::FusedActor::explore`] or [`crate::Actor::explore`].
pub fn act(cfg: &ActBenchConfig) -> Result<ActBenchReport> {
    if cfg.rounds == 0 || cfg.calls_per_round == 0 || cfg.batch_sizes.contains(&0) {
        return Err(AgentError::Config(
            "rounds, calls_per_round and batch sizes must be positive".into(),
        ));
    }
    let device = default_device()?;
    let dims = CAPTURE_DIMS;
    let bench_cfg = bench_config(cfg.seed);
    let learner = Learner::new(&bench_cfg, dims, &device)?;
    let seed = cfg.seed.wrapping_add(2);
    let mut explore: Box<ExploreFn> = match cfg.implementation {
        Implementation::Fused => {
            let mut actor =
                FusedActor::from_bytes(&learner.actor_bytes()?, &bench_cfg, dims, seed)?;
            Box::new(move |obs| actor.explore(obs))
        }
        Implementation::CandleAutograd => {
            let mut actor = learner.actor(seed)?;
            Box::new(move |obs| actor.explore(obs))
        }
    };
    let mut rows = Vec::with_capacity(cfg.batch_sizes.len());
    for &batch in &cfg.batch_sizes {
        let obs = random_batch(dims, batch, cfg.seed.wrapping_add(3))?.obs;
        for _ in 0..cfg.warmup_calls {
            explore(&obs)?;
        }
        let mut rates = Vec::with_capacity(cfg.rounds);
        for _ in 0..cfg.rounds {
            let start = Instant::now();
            for _ in 0..cfg.calls_per_round {
                explore(&obs)?;
            }
            rates.push(cfg.calls_per_round as f64 / start.elapsed().as_secs_f64());
        }
        let (median, min, max) = summary(rates);
        rows.push(ActBenchRow {
            batch,
            calls_per_s: median,
            actions_per_s: median * batch as f64,
            min_actions_per_s: min * batch as f64,
            max_actions_per_s: max * batch as f64,
        });
    }
    Ok(ActBenchReport {
        implementation: cfg.implementation.name(),
        device: match cfg.implementation {
            Implementation::Fused => "cpu".to_owned(),
            Implementation::CandleAutograd => device_name(&device),
        },
        threads: candle_core::utils::get_num_threads(),
        obs_dim: dims.obs_dim,
        act_dim: dims.act_dim,
        hidden: BENCH_HIDDEN,
        rounds: cfg.rounds,
        rows,
    })
}

/// The PyTorch reference update (`agent/bench/sac_update_torch.py`, copied from the project's
/// shared benchmark), embedded so that it can be piped to `python3 -` from anywhere. Run with
/// `--threads N`; it prints one JSON line with `median_updates_per_s`.
pub const TORCH_REFERENCE_SCRIPT: &str = include_str!("../bench/sac_update_torch.py");
