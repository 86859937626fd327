//! The capture task's approach stage (§4.1) as a task of its own: a [`CaptureEnv`] with
//! `approach_only` set, so the episode terminates with success when the hand reaches the
//! capture pose slowly enough to switch to enclosing.
//!
//! **Success bonus.** The approach reward k_t r_t + k_p r_p is positive on every step, so a
//! termination that ends the payments would make reaching the goal cost return. On success this
//! adapter therefore adds, once, the most the remaining steps to the time limit could have paid
//! (k_t r_t + k_p per step, r_p ≤ 1): reaching the capture pose is never worse than hovering
//! near it until the time limit.

use super::{Environment, Transition};
use crate::Result;
use crate::task::{ACT_DIM, CaptureEnv, EndReason, OBS_DIM, ScenarioSpec, TaskConfig};

/// The approach stage of one scenario.
#[derive(Debug)]
pub struct ApproachEnv {
    env: CaptureEnv,
    spec: ScenarioSpec,
    steps: usize,
}

impl ApproachEnv {
    /// `config` with `approach_only` forced on, episodes drawn from `spec`.
    pub fn new(config: TaskConfig, spec: ScenarioSpec) -> Result<Self> {
        spec.validate()?;
        let config = TaskConfig {
            approach_only: true,
            ..config
        };
        Ok(Self {
            env: CaptureEnv::new(config)?,
            spec,
            steps: 0,
        })
    }

    /// The wrapped capture environment.
    pub fn capture_env(&self) -> &CaptureEnv {
        &self.env
    }

    /// The one-off bonus paid on success after `steps` control steps.
    pub fn success_bonus(&self, steps: usize) -> f64 {
        let config = self.env.config();
        let per_step = config.reward.k_t * config.reward.r_t + config.reward.k_p;
        config.max_steps().saturating_sub(steps) as f64 * per_step.max(0.0)
    }
}

impl Environment for ApproachEnv {
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    fn act_dim(&self) -> usize {
        ACT_DIM
    }

    fn max_steps(&self) -> usize {
        self.env.config().max_steps()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        self.steps = 0;
        self.env.reset(seed, &self.spec)
    }

    fn step(&mut self, action: &[f32]) -> Result<Transition> {
        let result = self.env.step(action)?;
        self.steps += 1;
        let success = result.info.end == Some(EndReason::Success);
        let bonus = if success {
            self.success_bonus(self.steps)
        } else {
            0.0
        };
        Ok(Transition {
            observation: result.observation,
            reward: result.reward + bonus,
            terminated: result.terminated,
            truncated: result.truncated,
            success: Some(success),
        })
    }
}
