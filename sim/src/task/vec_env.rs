//! N capture environments stepped together on worker threads (for the actors).
//!
//! Each environment is independent and deterministic, so a `VecEnv` gives exactly the
//! results of N separate `CaptureEnv`s given the same seeds and actions. An environment whose
//! episode ended is reset with its next seed; its `StepResult` keeps the true final
//! observation and `reset_observations` holds the first observation of the new episode.

use super::config::TaskConfig;
use super::env::{CaptureEnv, StepResult};
use super::observation::{ACT_DIM, OBS_DIM};
use super::scenario::ScenarioSpec;
use crate::planner::{AnalyticPlanner, CapturePlanner};
use crate::{Result, SimError};
use std::sync::Arc;

/// Vectorised capture environments.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<CaptureEnv>,
    seeds: Vec<u64>,
    spec: ScenarioSpec,
    threads: usize,
    /// Persistent workers (none for one thread: the caller steps every environment).
    pool: Option<rayon::ThreadPool>,
}

/// One step of all environments.
#[derive(Debug, Clone)]
pub struct VecStep {
    pub results: Vec<StepResult>,
    /// For environments that were reset after this step: their new first observation.
    pub reset_observations: Vec<Option<Vec<f32>>>,
}

/// The seed of episode `episode` of environment `index` of a vector seeded with `base`.
pub fn episode_seed(base: u64, index: usize, episode: u64) -> u64 {
    base.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((index as u64) << 40) ^ episode
}

impl VecEnv {
    /// `n` environments on `threads` worker threads (at most `n`), with the analytic planner.
    pub fn new(
        n: usize,
        config: TaskConfig,
        spec: ScenarioSpec,
        base_seed: u64,
        threads: usize,
    ) -> Result<Self> {
        Self::with_planner(
            n,
            config,
            spec,
            base_seed,
            threads,
            Arc::new(AnalyticPlanner),
        )
    }

    /// As [`VecEnv::new`], every environment taking g from `planner`.
    pub fn with_planner(
        n: usize,
        config: TaskConfig,
        spec: ScenarioSpec,
        base_seed: u64,
        threads: usize,
        planner: Arc<dyn CapturePlanner>,
    ) -> Result<Self> {
        if n == 0 {
            return Err(SimError::Config(
                "a vectorised environment needs at least one instance".into(),
            ));
        }
        let envs = (0..n)
            .map(|_| CaptureEnv::with_planner(config.clone(), planner.clone()))
            .collect::<Result<Vec<_>>>()?;
        let seeds = (0..n).map(|i| episode_seed(base_seed, i, 0)).collect();
        let threads = threads.clamp(1, n);
        let pool = if threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|k| format!("env-worker-{k}"))
                .build()
                .map_err(|error| {
                    SimError::Config(format!("cannot start environment workers: {error}"))
                })?;
            Some(pool)
        } else {
            None
        };
        Ok(Self {
            envs,
            seeds,
            spec,
            threads,
            pool,
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn envs(&self) -> &[CaptureEnv] {
        &self.envs
    }

    /// Resets every environment; returns N × OBS_DIM observations, row-major.
    pub fn reset(&mut self) -> Result<Vec<f32>> {
        let spec = self.spec.clone();
        let seeds = self.seeds.clone();
        let observations = self.parallel(|index, env| env.reset(seeds[index], &spec))?;
        Ok(observations.concat())
    }

    /// Steps every environment with its row of `actions` (N × ACT_DIM, row-major).
    pub fn step(&mut self, actions: &[f32]) -> Result<VecStep> {
        let n = self.envs.len();
        if actions.len() != n * ACT_DIM {
            return Err(SimError::Shape {
                what: "batched actions",
                got: actions.len(),
                expected: n * ACT_DIM,
            });
        }
        let spec = self.spec.clone();
        let seeds: Vec<u64> = self.seeds.iter().map(|s| s.wrapping_add(1)).collect();
        let outcomes = self.parallel(|index, env| {
            let result = env.step(&actions[index * ACT_DIM..(index + 1) * ACT_DIM])?;
            let reset = if result.terminated || result.truncated {
                Some(env.reset(seeds[index], &spec)?)
            } else {
                None
            };
            Ok((result, reset))
        })?;
        let mut results = Vec::with_capacity(n);
        let mut reset_observations = Vec::with_capacity(n);
        for (index, (result, reset)) in outcomes.into_iter().enumerate() {
            if reset.is_some() {
                self.seeds[index] = seeds[index];
            }
            debug_assert_eq!(result.observation.len(), OBS_DIM);
            results.push(result);
            reset_observations.push(reset);
        }
        Ok(VecStep {
            results,
            reset_observations,
        })
    }

    /// Runs `work` on every environment, split over the worker threads, in index order.
    fn parallel<T: Send>(
        &mut self,
        work: impl Fn(usize, &mut CaptureEnv) -> Result<T> + Sync,
    ) -> Result<Vec<T>> {
        use rayon::prelude::*;
        let outputs: Vec<Result<T>> = match &self.pool {
            None => self
                .envs
                .iter_mut()
                .enumerate()
                .map(|(index, env)| work(index, env))
                .collect(),
            Some(pool) => {
                let chunk = self.envs.len().div_ceil(self.threads);
                let envs = &mut self.envs;
                pool.install(|| {
                    envs.par_chunks_mut(chunk)
                        .enumerate()
                        .flat_map_iter(|(c, chunk_envs)| {
                            let work = &work;
                            chunk_envs
                                .iter_mut()
                                .enumerate()
                                .map(move |(k, env)| work(c * chunk + k, env))
                                .collect::<Vec<_>>()
                        })
                        .collect()
                })
            }
        };
        outputs.into_iter().collect()
    }
}
