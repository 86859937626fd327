//! Throughput of behaviour cloning ([`crate::cloning::Cloning`]) at the capture task's sizes
//! (obs 66, act 14, hidden 256×256, batch 256): Adam steps per second of candle's autograd and
//! of the fused kernels, timed in alternating rounds in one process, so that both see the same
//! machine state. A timed step includes drawing its minibatch from the rows.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::bench::{BENCH_HIDDEN, cpu_simd};
use crate::cloning::{Cloning, LabelledBatch};
use crate::config::{CAPTURE_DIMS, OacConfig};
use crate::error::{AgentError, Result};
use crate::learner::Learner;

/// Parameters of [`cloning`].
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CloningBenchConfig {
    /// Labelled rows the minibatches are drawn from.
    pub rows: usize,
    /// Rows per step.
    pub batch: usize,
    /// Timed rounds per engine (alternating).
    pub rounds: usize,
    /// Adam steps per round.
    pub steps_per_round: usize,
    /// Threads of the fused engine's products (candle's are set by its environment).
    pub threads: usize,
    pub seed: u64,
}

impl Default for CloningBenchConfig {
    fn default() -> Self {
        Self {
            rows: 65_536,
            batch: 256,
            rounds: 5,
            steps_per_round: 200,
            threads: 1,
            seed: 0,
        }
    }
}

/// One engine's rates over the rounds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CloningBenchRow {
    /// `fused` or `candle`.
    pub engine: String,
    pub median_steps_per_s: f64,
    pub min_steps_per_s: f64,
    pub max_steps_per_s: f64,
}

/// What [`cloning`] measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CloningBenchReport {
    pub config: CloningBenchConfig,
    pub engines: Vec<CloningBenchRow>,
    /// The fused engine's median rate ÷ candle's.
    pub fused_to_candle: f64,
    /// candle's thread count (it reads `RAYON_NUM_THREADS` once).
    pub candle_threads: usize,
    /// The CPU, as `/proc/cpuinfo` names it (`unknown` elsewhere), and its widest vector unit.
    pub cpu_model: String,
    pub cpu_simd: &'static str,
}

/// The CPU's model name from `/proc/cpuinfo`, or `unknown`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|line| line.starts_with("model name"))
                .and_then(|line| line.split_once(':'))
                .map(|(_, name)| name.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".to_owned())
}

/// Times both engines on the same random rows (observations in [−1, 1], labels in (−1, 1),
/// weight 1), each from a fresh policy drawn from `cfg.seed`, on the CPU.
pub fn cloning(cfg: &CloningBenchConfig) -> Result<CloningBenchReport> {
    if cfg.rows == 0 || cfg.batch == 0 || cfg.rounds == 0 || cfg.steps_per_round == 0 {
        return Err(AgentError::Config(
            "rows, batch, rounds and steps_per_round must be positive".into(),
        ));
    }
    let dims = CAPTURE_DIMS;
    let oac = OacConfig {
        hidden_sizes: [BENCH_HIDDEN, BENCH_HIDDEN],
        seed: cfg.seed,
        ..OacConfig::oac_reference()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(1));
    let obs: Vec<f32> = (0..cfg.rows * dims.obs_dim)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect();
    let labels: Vec<f32> = (0..cfg.rows * dims.act_dim)
        .map(|_| rng.random_range(-0.99f32..0.99))
        .collect();
    let weights = vec![1.0f32; cfg.rows * dims.act_dim];
    let rows = LabelledBatch {
        obs: &obs,
        labels: &labels,
        weights: &weights,
    };
    let device = candle_core::Device::Cpu;
    let engines = [Backend::Candle, Backend::Fused];
    let mut sides = Vec::new();
    for backend in engines {
        let learner = Learner::new(&oac, dims, &device)?;
        let cloning = Cloning::on(backend, cfg.threads, &learner, 1e-3, cfg.batch, cfg.seed)?;
        sides.push((learner, cloning, Vec::with_capacity(cfg.rounds)));
    }
    // One untimed step each: thread pools and buffers.
    for (learner, cloning, _) in &mut sides {
        cloning.fit(learner, rows, 1)?;
    }
    for _ in 0..cfg.rounds {
        for (learner, cloning, rates) in &mut sides {
            let start = Instant::now();
            cloning.fit(learner, rows, cfg.steps_per_round)?;
            rates.push(cfg.steps_per_round as f64 / start.elapsed().as_secs_f64());
        }
    }
    let rows: Vec<CloningBenchRow> = engines
        .iter()
        .zip(sides)
        .map(|(backend, (_, _, mut rates))| {
            rates.sort_by(f64::total_cmp);
            CloningBenchRow {
                engine: backend.name().to_owned(),
                median_steps_per_s: rates[rates.len() / 2],
                min_steps_per_s: rates[0],
                max_steps_per_s: rates[rates.len() - 1],
            }
        })
        .collect();
    Ok(CloningBenchReport {
        fused_to_candle: rows[1].median_steps_per_s / rows[0].median_steps_per_s,
        engines: rows,
        config: cfg.clone(),
        candle_threads: candle_core::utils::get_num_threads(),
        cpu_model: cpu_model(),
        cpu_simd: cpu_simd(),
    })
}
