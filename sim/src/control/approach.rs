//! The capture task's approach stage (§4.1) as a task of its own: a [`CaptureEnv`] with
//! `approach_only` set, so the episode terminates with success when the hand reaches the
//! capture pose slowly enough to switch to enclosing.
//!
//! **Success bonus.** The approach reward k_t r_t + k_p r_p is positive on every step, so a
//! termination that ends the payments would make reaching the goal cost return. On success this
//! adapter therefore adds, once, the most the remaining steps to the time limit could have paid
//! (k_t r_t + k_p per step, r_p ≤ 1): reaching the capture pose is never worse than hovering
//! near it until the time limit.
//!
//! **Action repeat.** [`ApproachEnv::with_action_repeat`] holds each action for n control
//! periods (the frame skip of Mnih et al. 2015 and of most MuJoCo benchmarks): one
//! [`Environment::step`] runs up to n steps of the capture environment, each with its own
//! computed-torque tracking, sums their rewards and stops early when the episode ends. The arm's
//! joint speeds are capped at 0.15 rad/s, so one 50 ms control period moves the hand a few
//! millimetres and the scripted approach takes about 240 of them: with n = 1 a single action
//! changes the return by far less than the critic's error, and its value has to be carried back
//! over hundreds of discounted steps. Repeating the action shortens that chain n-fold without
//! changing the physics, the reward or the time limit.
//!
//! **Progress term.** [`ApproachEnv::with_progress_reward`] adds w·(e(s) − e(s′)) to each
//! decision's reward, where e = d_c + o_p is the approach error that r_p = 1/(1 + e) measures
//! ([`approach_error`], read from the observation). Over an episode the terms telescope to
//! w·(e(s₀) − e(s_T)), the net progress, whatever the path; ending the episode early pays
//! nothing for it (the error is not reset at a termination). Along the scripted approach of
//! `fig11` e falls by about 0.04 per 0.2 s, which raises r_p by about 0.01: the progress term
//! says at once, with w = 20, what the pose term only says through the critic's long
//! bootstrap. It is off (w = 0) by default.
//!
//! **Demonstrations.** [`Environment::demonstration`] is the [`ScriptedController`]'s action
//! for the present state (its plan is made at the episode's first call and dropped at reset),
//! so that a learner can fill part of its replay with approaches that end at the switch.

use super::{Environment, Transition};
use crate::Result;
use crate::task::config::RewardConfig;
use crate::task::observation::{
    EE_POSITION, PLANNED_POSITION, PLANNED_ROTATION, POSITION_ERROR, ROTATION_ERROR,
};
use crate::task::scripted::{ScriptedController, ScriptedState};
use crate::task::{ACT_DIM, CaptureEnv, EndReason, OBS_DIM, ScenarioSpec, TaskConfig};
use nalgebra::Vector3;

/// The approach error e = d_c + o_p of an observation: the corridor distance of the grasp
/// centre (`RewardConfig::corridor_slope` and `corridor_measure` of `reward`) plus the attitude
/// error, as r_p = 1/(1 + e) measures it in the approach stage.
pub fn approach_error(observation: &[f32], reward: &RewardConfig) -> f64 {
    let vector =
        |at: usize| Vector3::from_iterator(observation[at..at + 3].iter().map(|&x| f64::from(x)));
    let x_b = vector(EE_POSITION.start);
    let p = vector(PLANNED_POSITION.start);
    // R's first two columns; its z axis, the approach axis u, is their cross product.
    let u = vector(PLANNED_ROTATION.start)
        .cross(&vector(PLANNED_ROTATION.start + 3))
        .normalize();
    let d_c = crate::task::reward::corridor_distance(&x_b, &p, &u, reward);
    d_c + vector(ROTATION_ERROR.start).norm()
}

/// The approach stage of one scenario.
#[derive(Debug)]
pub struct ApproachEnv {
    env: CaptureEnv,
    spec: ScenarioSpec,
    /// Control steps of the capture environment in this episode.
    steps: usize,
    /// Control periods each action is held for (≥ 1).
    action_repeat: usize,
    /// Weight w of the progress term (0: off).
    progress_weight: f64,
    /// The approach error after the last step (or the reset); kept only with the progress term.
    error: f64,
    /// The scripted expert of [`Environment::demonstration`] and its state in this episode.
    demonstrator: ScriptedController,
    demonstration: ScriptedState,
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
            action_repeat: 1,
            progress_weight: 0.0,
            error: 0.0,
            demonstrator: ScriptedController::default(),
            demonstration: ScriptedState::default(),
        })
    }

    /// Adds the progress term w·(e(s) − e(s′)) to every reward (see the module notes). A
    /// negative or non-finite `w` is an error.
    pub fn with_progress_reward(mut self, w: f64) -> Result<Self> {
        if !(w.is_finite() && w >= 0.0) {
            return Err(crate::SimError::Config(format!(
                "progress reward weight {w} must be finite and non-negative"
            )));
        }
        self.progress_weight = w;
        Ok(self)
    }

    fn error_of(&self, observation: &[f32]) -> f64 {
        approach_error(observation, &self.env.config().reward)
    }

    /// Holds every action for `n` control periods (see the module notes). `n` = 0 is an error.
    pub fn with_action_repeat(mut self, n: usize) -> Result<Self> {
        if n == 0 {
            return Err(crate::SimError::Config(
                "action_repeat must be at least 1".into(),
            ));
        }
        self.action_repeat = n;
        Ok(self)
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
        self.env.config().max_steps().div_ceil(self.action_repeat)
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f32>> {
        self.steps = 0;
        self.demonstration = ScriptedState::default();
        let observation = self.env.reset(seed, &self.spec)?;
        if self.progress_weight > 0.0 {
            self.error = self.error_of(&observation);
        }
        Ok(observation)
    }

    /// (d_p, o_p): the grasp centre's distance from P and the attitude error.
    fn goal_errors(&self, observation: &[f32]) -> Option<(f64, f64)> {
        let norm = |range: std::ops::Range<usize>| {
            observation[range]
                .iter()
                .map(|&x| f64::from(x).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        (observation.len() == OBS_DIM).then(|| (norm(POSITION_ERROR), norm(ROTATION_ERROR)))
    }

    fn demonstration(&mut self) -> Option<Vec<f32>> {
        Some(
            self.demonstrator
                .act(&self.env, &mut self.demonstration)
                .to_vec(),
        )
    }

    fn step(&mut self, action: &[f32]) -> Result<Transition> {
        let mut reward = 0.0;
        let mut repeat = 0;
        loop {
            let result = self.env.step(action)?;
            self.steps += 1;
            repeat += 1;
            reward += result.reward;
            let success = result.info.end == Some(EndReason::Success);
            if success {
                reward += self.success_bonus(self.steps);
            }
            if result.terminated || result.truncated || repeat == self.action_repeat {
                if self.progress_weight > 0.0 {
                    let error = self.error_of(&result.observation);
                    // A diverged step's observation may not be finite: no progress is paid for it.
                    if error.is_finite() {
                        reward += self.progress_weight * (self.error - error);
                        self.error = error;
                    }
                }
                return Ok(Transition {
                    observation: result.observation,
                    reward,
                    terminated: result.terminated,
                    truncated: result.truncated,
                    success: Some(success),
                });
            }
        }
    }
}
