//! Scoring a policy on seeded held-out scenarios: success rate with a Wilson 95 % interval,
//! pose error when enclosing starts, maximum arm joint speed, peak contact force and time to
//! capture, per target type.

use super::config::TaskConfig;
use super::env::{CaptureEnv, EndReason};
use super::scenario::{self, ScenarioSpec};
use super::scripted::{ScriptedController, ScriptedState};
use crate::Result;
use crate::planner::CapturePlanner;
use crate::targets::TargetKind;
use serde::Serialize;
use std::sync::Arc;

/// Anything that picks actions for a capture environment.
pub trait Controller {
    /// Called at the start of every episode.
    fn reset(&mut self);
    /// The action for the present state; `observation` is the environment's last one.
    fn act(&mut self, env: &CaptureEnv, observation: &[f32]) -> Result<Vec<f32>>;
}

/// The scripted baseline as a [`Controller`].
#[derive(Debug, Default)]
pub struct Scripted {
    controller: ScriptedController,
    state: ScriptedState,
}

impl Controller for Scripted {
    fn reset(&mut self) {
        self.state = ScriptedState::default();
    }
    fn act(&mut self, env: &CaptureEnv, _observation: &[f32]) -> Result<Vec<f32>> {
        Ok(self.controller.act(env, &mut self.state).to_vec())
    }
}

/// One evaluated episode.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRecord {
    pub target: TargetKind,
    pub seed: u64,
    pub success: bool,
    pub end: Option<EndReason>,
    pub steps: usize,
    pub episode_return: f64,
    /// Position error against g when enclosing began, mm.
    pub position_error_mm: Option<f64>,
    /// Orientation error against g when enclosing began, deg.
    pub orientation_error_deg: Option<f64>,
    pub max_arm_joint_speed_rad_per_s: f64,
    pub peak_contact_force_n: f64,
    /// Simulated time to success, s.
    pub time_to_capture_s: Option<f64>,
}

/// The summary for one target type.
#[derive(Debug, Clone, Serialize)]
pub struct TargetSummary {
    pub target: TargetKind,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub success_wilson95_low: f64,
    pub success_wilson95_high: f64,
    pub mean_position_error_mm: Option<f64>,
    pub mean_orientation_error_deg: Option<f64>,
    pub max_arm_joint_speed_rad_per_s: f64,
    pub peak_contact_force_n: f64,
    pub mean_time_to_capture_s: Option<f64>,
    pub mean_return: f64,
}

/// An evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvaluationReport {
    pub policy: String,
    pub seed: u64,
    pub episodes_per_target: usize,
    pub targets: Vec<TargetSummary>,
    pub episodes: Vec<EpisodeRecord>,
}

/// Wilson score interval at 95 % for `successes` out of `n`.
pub fn wilson95(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let denominator = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denominator;
    let half = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / denominator;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Seeds of the held-out set: disjoint from the training seeds, which actors draw from
/// `vec_env::episode_seed` (a different mixing), and chosen by `seed`.
pub fn held_out_seed(seed: u64, target: TargetKind, episode: usize) -> u64 {
    (seed ^ 0xC0FF_EE00_0000_0000).wrapping_add(((target.index() as u64) << 32) | episode as u64)
}

/// Runs one episode of `spec` with `seed`.
pub fn run_episode(
    env: &mut CaptureEnv,
    controller: &mut dyn Controller,
    spec: &ScenarioSpec,
    seed: u64,
) -> Result<EpisodeRecord> {
    let mut observation = env.reset(seed, spec)?;
    controller.reset();
    let target = env
        .scenario()
        .map(|s| s.target)
        .unwrap_or(TargetKind::Satellite);
    let mut record = EpisodeRecord {
        target,
        seed,
        success: false,
        end: None,
        steps: 0,
        episode_return: 0.0,
        position_error_mm: None,
        orientation_error_deg: None,
        max_arm_joint_speed_rad_per_s: 0.0,
        peak_contact_force_n: 0.0,
        time_to_capture_s: None,
    };
    loop {
        let action = controller.act(env, &observation)?;
        let result = env.step(&action)?;
        record.steps += 1;
        record.episode_return += result.reward;
        let info = &result.info;
        record.max_arm_joint_speed_rad_per_s = info.joint_velocities[..6]
            .iter()
            .fold(record.max_arm_joint_speed_rad_per_s, |m, v| m.max(v.abs()));
        record.peak_contact_force_n = record
            .peak_contact_force_n
            .max(info.contacts.max_normal_force);
        if let Some([d, o]) = info.enclose_start_error {
            record.position_error_mm = Some(d * 1e3);
            record.orientation_error_deg = Some(o.to_degrees());
        }
        observation = result.observation;
        if result.terminated || result.truncated {
            record.end = info.end;
            record.success = info.end == Some(EndReason::Success);
            if record.success {
                record.time_to_capture_s = Some(info.time);
            }
            return Ok(record);
        }
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Summarises episodes per target type.
pub fn summarise(episodes: &[EpisodeRecord]) -> Vec<TargetSummary> {
    let mut summaries = Vec::new();
    for target in TargetKind::ALL {
        let these: Vec<&EpisodeRecord> = episodes.iter().filter(|e| e.target == target).collect();
        if these.is_empty() {
            continue;
        }
        let successes = these.iter().filter(|e| e.success).count();
        let (low, high) = wilson95(successes, these.len());
        summaries.push(TargetSummary {
            target,
            episodes: these.len(),
            successes,
            success_rate: successes as f64 / these.len() as f64,
            success_wilson95_low: low,
            success_wilson95_high: high,
            mean_position_error_mm: mean(these.iter().filter_map(|e| e.position_error_mm)),
            mean_orientation_error_deg: mean(these.iter().filter_map(|e| e.orientation_error_deg)),
            max_arm_joint_speed_rad_per_s: these
                .iter()
                .map(|e| e.max_arm_joint_speed_rad_per_s)
                .fold(0.0, f64::max),
            peak_contact_force_n: these
                .iter()
                .map(|e| e.peak_contact_force_n)
                .fold(0.0, f64::max),
            mean_time_to_capture_s: mean(these.iter().filter_map(|e| e.time_to_capture_s)),
            mean_return: mean(these.iter().map(|e| e.episode_return)).unwrap_or(0.0),
        });
    }
    summaries
}

/// Evaluates `controller` on `episodes` held-out draws of `random-<target>` per target type,
/// with g from `planner`.
pub fn evaluate(
    controller: &mut dyn Controller,
    name: &str,
    config: &TaskConfig,
    planner: Arc<dyn CapturePlanner>,
    targets: &[TargetKind],
    episodes: usize,
    seed: u64,
) -> Result<EvaluationReport> {
    let mut env = CaptureEnv::with_planner(config.clone(), planner)?;
    let mut records = Vec::new();
    for &target in targets {
        let spec = scenario::find(&format!("random-{target}"), &[])?;
        for episode in 0..episodes {
            records.push(run_episode(
                &mut env,
                controller,
                &spec,
                held_out_seed(seed, target, episode),
            )?);
        }
    }
    Ok(EvaluationReport {
        policy: name.to_string(),
        seed,
        episodes_per_target: episodes,
        targets: summarise(&records),
        episodes: records,
    })
}

#[cfg(test)]
mod tests {
    use super::wilson95;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 8 of 10: the textbook interval is [0.490, 0.943].
        let (low, high) = wilson95(8, 10);
        assert!(
            (low - 0.4902).abs() < 1e-3 && (high - 0.9433).abs() < 1e-3,
            "{low} {high}"
        );
        let (low, high) = wilson95(0, 20);
        assert_eq!(low, 0.0);
        assert!((high - 0.1611).abs() < 1e-3);
    }
}
