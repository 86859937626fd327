//! Episodes labelled by the scripted controller, for behaviour cloning and DAgger (Ross et al.
//! 2011): whoever acts, the controller computes in every state what it would command there
//! (its own plan from the episode's start and its feedback onto it), and each row keeps the
//! observation, that label â and a weight per action entry.
//!
//! The finger entries weigh 0 during the approach where the task holds the hand open whatever
//! the action says, as in the actor's labels (`ActorConfig::expert_labels`).

use super::env::{CaptureEnv, EndReason, Stage};
use super::evaluate::Controller;
use super::observation::{ACT_DIM, OBS_DIM};
use super::scenario::ScenarioSpec;
use super::scripted::{ScriptedController, ScriptedState};
use crate::Result;
use crate::physics::N_ARM;
use serde::{Deserialize, Serialize};

/// Rows of (observation, label â, weight w), row-major: `OBS_DIM`, `ACT_DIM` and `ACT_DIM`
/// values per row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelledRows {
    pub obs: Vec<f32>,
    pub labels: Vec<f32>,
    pub weights: Vec<f32>,
}

impl LabelledRows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.obs.len() / OBS_DIM
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// Appends every row of `other`.
    pub fn append(&mut self, other: &mut LabelledRows) {
        self.obs.append(&mut other.obs);
        self.labels.append(&mut other.labels);
        self.weights.append(&mut other.weights);
    }

    fn push(&mut self, obs: &[f32], label: &[f32; ACT_DIM], weights: &[f32; ACT_DIM]) {
        self.obs.extend_from_slice(obs);
        self.labels.extend_from_slice(label);
        self.weights.extend_from_slice(weights);
    }
}

/// The weight of each entry of a label in `env`'s present state: 1 for the arm, and for the
/// fingers 1 where they answer to the action, 0 where the task holds the hand open.
pub fn label_weights(env: &CaptureEnv) -> [f32; ACT_DIM] {
    let fingers_free =
        !env.config().stage.hold_fingers_open_in_approach || env.stage() == Some(Stage::Enclose);
    let finger = if fingers_free { 1.0 } else { 0.0 };
    std::array::from_fn(|k| if k < N_ARM { 1.0 } else { finger })
}

/// How a labelled episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelledEnd {
    /// Whether the scripted controller acted (a demonstration) or the policy did.
    pub by_expert: bool,
    pub success: bool,
    pub end: Option<EndReason>,
    /// Decisions taken.
    pub steps: usize,
    /// Distance of the grasp centre from g at the end, m.
    pub end_d_p: f64,
}

/// Runs one episode of `spec` drawn with `seed`, appending a row labelled by `expert` for
/// every decision. `policy` acts when given; otherwise `expert` acts on its own labels.
pub fn run_labelled_episode(
    env: &mut CaptureEnv,
    expert: &ScriptedController,
    mut policy: Option<&mut dyn Controller>,
    spec: &ScenarioSpec,
    seed: u64,
    rows: &mut LabelledRows,
) -> Result<LabelledEnd> {
    let mut state = ScriptedState::default();
    let mut observation = env.reset(seed, spec)?;
    let by_expert = policy.is_none();
    if let Some(policy) = policy.as_deref_mut() {
        policy.reset();
    }
    let mut steps = 0;
    loop {
        let label = expert.command(env, &mut state);
        rows.push(&observation, &label, &label_weights(env));
        let action = match policy.as_deref_mut() {
            Some(policy) => policy.act(env, &observation)?,
            None => label.to_vec(),
        };
        let result = env.step(&action)?;
        steps += 1;
        if result.terminated || result.truncated {
            let info = &result.info;
            return Ok(LabelledEnd {
                by_expert,
                success: info.end == Some(EndReason::Success) || info.captured_at.is_some(),
                end: info.end,
                steps,
                end_d_p: info.d_p,
            });
        }
        observation = result.observation;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{TaskConfig, action::ArmAction, scenario};

    /// The controller's own episode on the paper's Fig. 11 pose captures, and every row holds
    /// the action it took: the rows are its demonstration. The finger entries weigh 0 while
    /// the hand is held open.
    #[test]
    fn a_demonstration_is_labelled_with_the_actions_taken() {
        let mut config = TaskConfig::default();
        config.action.arm = ArmAction::JointVelocity;
        let mut env = CaptureEnv::new(config).expect("env");
        let spec = scenario::find("fig11", &[]).expect("fig11");
        let mut rows = LabelledRows::default();
        let end = run_labelled_episode(
            &mut env,
            &ScriptedController::default(),
            None,
            &spec,
            0,
            &mut rows,
        )
        .expect("episode");
        assert!(end.by_expert && end.success, "{end:?}");
        assert_eq!(rows.len(), end.steps);
        assert_eq!(rows.labels.len(), end.steps * ACT_DIM);
        assert_eq!(rows.weights.len(), end.steps * ACT_DIM);
        let first = &rows.weights[..ACT_DIM];
        assert!(first[..N_ARM].iter().all(|&w| w == 1.0));
        assert!(first[N_ARM..].iter().all(|&w| w == 0.0), "{first:?}");
        let last = &rows.weights[(end.steps - 1) * ACT_DIM..];
        assert!(last.iter().all(|&w| w == 1.0), "enclosing: {last:?}");
        // The arm label of the first row is a real command, not zero.
        assert!(rows.labels[..N_ARM].iter().any(|a| a.abs() > 0.05));
    }
}
