//! Continuous-control tasks behind one small interface, for experiments that train the same
//! agent on more than the capture task:
//!
//! - [`reacher`]: a two-link planar reacher (as Gymnasium's `Reacher` / dm_control's `reacher`),
//!   the small standard task an off-policy learner must solve;
//! - [`approach`]: the capture task's approach stage as a task of its own.
//!
//! Both implement [`Environment`]: `reset(seed)` and `step(action)` with actions in [−1, 1] and
//! the time limit reported as truncation, never as termination.

pub mod approach;
pub mod reacher;

pub use approach::ApproachEnv;
pub use reacher::{Reacher, ReacherConfig};

use crate::Result;

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// The observation after the step (the true final one when the episode ended).
    pub observation: Vec<f32>,
    /// The reward of this step.
    pub reward: f64,
    /// The episode reached a terminal state: the bootstrap is masked.
    pub terminated: bool,
    /// The episode hit its time limit: the bootstrap stays. Never true with `terminated`.
    pub truncated: bool,
    /// For tasks with a goal, whether this step reached it (`None` for tasks without one).
    pub success: Option<bool>,
}

impl Transition {
    /// Whether the episode is over (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A seeded episodic task with a flat observation and actions in [−1, 1].
pub trait Environment: std::fmt::Debug + Send {
    /// Observation length.
    fn obs_dim(&self) -> usize;
    /// Action length.
    fn act_dim(&self) -> usize;
    /// Control steps per episode before truncation.
    fn max_steps(&self) -> usize;
    /// Starts an episode drawn with `seed`; returns its first observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>>;
    /// Applies `action` for one control period.
    fn step(&mut self, action: &[f32]) -> Result<Transition>;
    /// For tasks with a goal pose, how far `observation` is from it: (position error in m,
    /// attitude error in rad). `None` for tasks without one.
    fn goal_errors(&self, _observation: &[f32]) -> Option<(f64, f64)> {
        None
    }
    /// For tasks with a scripted expert, the action it would take in the present state, in
    /// this task's action space: what a demonstrator environment steps with (learning from
    /// demonstrations). `None` for tasks without one.
    fn demonstration(&mut self) -> Option<Vec<f32>> {
        None
    }
}

/// Checks an action's length and finiteness.
pub(crate) fn check_action(action: &[f32], act_dim: usize) -> Result<()> {
    if action.len() != act_dim {
        return Err(crate::SimError::Shape {
            what: "action",
            got: action.len(),
            expected: act_dim,
        });
    }
    if action.iter().any(|a| !a.is_finite()) {
        return Err(crate::SimError::NonFinite {
            what: "action",
            time: 0.0,
        });
    }
    Ok(())
}
