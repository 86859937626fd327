//! One episode as `capture env rollout` runs it: a controller acting from the start, or the
//! scripted controller leading until the grasp centre first comes within a hand-over distance
//! of P and the controller from then on; every step handed to the caller, and a summary.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::evaluate::Controller;
use super::labelled::hands_over;
use super::observation::distance_to_p;
use super::scenario::ScenarioSpec;
use super::{ACT_DIM, CaptureEnv, EndReason, StepResult};
use crate::{Result, SimError};

/// Uniform random actions in [−1, 1), seeded.
#[derive(Debug)]
pub struct UniformRandom {
    rng: ChaCha8Rng,
}

impl UniformRandom {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Controller for UniformRandom {
    /// The draws run on across episodes: the seed picks the whole sequence.
    fn reset(&mut self) {}

    fn act(&mut self, _env: &CaptureEnv, _observation: &[f32]) -> Result<Vec<f32>> {
        Ok((0..ACT_DIM)
            .map(|_| self.rng.random_range(-1.0f32..1.0))
            .collect())
    }
}

/// What one rollout did (units in the field names).
#[derive(Debug, Clone, Serialize)]
pub struct RolloutSummary {
    pub steps: usize,
    /// The step from which the controller acted (0 without a lead).
    pub handed_over_at: Option<usize>,
    pub episode_return: f64,
    pub end: Option<EndReason>,
    pub success: bool,
    /// Seconds of simulated time.
    pub duration_s: f64,
    /// [position, orientation] error against g when enclosing began, m and rad.
    pub enclose_start_error: Option<[f64; 2]>,
    pub max_arm_joint_speed_rad_per_s: f64,
    pub max_contact_force_n: f64,
}

/// Runs one episode of `spec` drawn with `seed`. With `lead`, it acts (and `controller` is
/// not asked) until [`hands_over`] says so for `hand_over_m`; `on_step` sees every step's
/// result, the last one included.
pub fn roll_out<'c>(
    env: &mut CaptureEnv,
    spec: &ScenarioSpec,
    seed: u64,
    controller: &mut dyn Controller,
    mut lead: Option<&mut (dyn Controller + 'c)>,
    hand_over_m: f64,
    mut on_step: impl FnMut(&StepResult) -> Result<()>,
) -> Result<RolloutSummary> {
    if !(hand_over_m.is_finite() && hand_over_m >= 0.0) {
        return Err(SimError::Config(format!(
            "--hand-over must be a distance >= 0, got {hand_over_m}"
        )));
    }
    let mut observation = env.reset(seed, spec)?;
    controller.reset();
    if let Some(lead) = lead.as_deref_mut() {
        lead.reset();
    }
    let mut summary = RolloutSummary {
        steps: 0,
        handed_over_at: None,
        episode_return: 0.0,
        end: None,
        success: false,
        duration_s: 0.0,
        enclose_start_error: None,
        max_arm_joint_speed_rad_per_s: 0.0,
        max_contact_force_n: 0.0,
    };
    loop {
        if summary.handed_over_at.is_none() && hands_over(distance_to_p(&observation), hand_over_m)
        {
            summary.handed_over_at = Some(summary.steps);
            lead = None;
        }
        let action = match lead.as_deref_mut() {
            Some(lead) => lead.act(env, &observation)?,
            None => controller.act(env, &observation)?,
        };
        let result = env.step(&action)?;
        summary.steps += 1;
        summary.episode_return += result.reward;
        let info = &result.info;
        summary.max_arm_joint_speed_rad_per_s = info.joint_velocities[..6]
            .iter()
            .fold(summary.max_arm_joint_speed_rad_per_s, |m, v| m.max(v.abs()));
        summary.max_contact_force_n = summary
            .max_contact_force_n
            .max(info.contacts.max_normal_force);
        on_step(&result)?;
        if result.terminated || result.truncated {
            summary.end = info.end;
            summary.success = info.end == Some(EndReason::Success);
            summary.duration_s = info.time;
            summary.enclose_start_error = info.enclose_start_error;
            return Ok(summary);
        }
        observation = result.observation;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::TaskConfig;
    use crate::task::evaluate::Scripted;

    #[test]
    fn a_lead_hands_over_once_within_the_distance_and_the_summary_counts_every_step() {
        let spec = crate::task::scenario::find("random-plate", &[]).expect("scenario");
        let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
        let mut seen = 0;
        let mut random = UniformRandom::new(3);
        let mut lead = Scripted::default();
        let summary = roll_out(
            &mut env,
            &spec,
            5,
            &mut random,
            Some(&mut lead),
            0.3,
            |_| {
                seen += 1;
                Ok(())
            },
        )
        .expect("rollout");
        assert_eq!(seen, summary.steps);
        let at = summary
            .handed_over_at
            .expect("the scripted lead comes within 0.3 m");
        assert!(at > 0 && at < summary.steps, "{summary:?}");
        assert!(summary.duration_s > 0.0 && summary.max_arm_joint_speed_rad_per_s > 0.0);

        // No lead: the controller acts from step 0.
        let summary =
            roll_out(&mut env, &spec, 5, &mut random, None, 0.0, |_| Ok(())).expect("rollout");
        assert_eq!(summary.handed_over_at, Some(0));
        assert!(roll_out(&mut env, &spec, 5, &mut random, None, f64::NAN, |_| Ok(())).is_err());
    }
}
