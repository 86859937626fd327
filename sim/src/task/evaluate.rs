//! Scoring a policy on seeded held-out scenarios: success rate with a Wilson 95 % interval,
//! pose error when enclosing starts, maximum arm joint speed, peak contact force and time to
//! capture, per target type.

use super::config::TaskConfig;
use super::distribution::Distribution;
use super::env::{CaptureEnv, EndReason};
use super::scenario::{self, ScenarioSpec};
use super::scripted::{ScriptedController, ScriptedState};
use crate::planner::CapturePlanner;
use crate::targets::TargetKind;
use crate::{Result, SimError};
use serde::{Deserialize, Serialize};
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
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The scenario the episode was drawn from.
    #[serde(default)]
    pub scenario: String,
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
    /// The largest arm joint speed while the episode was in the approach stage, rad/s (the
    /// paper's 0.15 rad/s bound is about the approach; the enclose stage's finger closing and
    /// the grasped target's momentum move the arm faster). Absent in older files.
    #[serde(default)]
    pub max_arm_joint_speed_approach_rad_per_s: Option<f64>,
    pub peak_contact_force_n: f64,
    /// Simulated time to success, s.
    pub time_to_capture_s: Option<f64>,
    /// d_p, the grasp centre's distance from g, when the episode ended, mm: with
    /// `position_error_mm` empty it tells a hand held still outside the switch radius from one
    /// that never came near (absent in files written before it was recorded).
    #[serde(default)]
    pub end_d_p_mm: Option<f64>,
    /// The target's angular speed relative to the palm [`AFTER_CAPTURE_S`] after the capture,
    /// over the last control period, °/s (the suite's measure of a grasp that holds and
    /// detumbles; absent where the episode ended sooner or was not run on).
    #[serde(default)]
    pub relative_spin_after_capture_deg_per_s: Option<f64>,
    /// Whether the episode was still running, the target in the hand, [`AFTER_CAPTURE_S`]
    /// after the capture (the suite's runs only).
    #[serde(default)]
    pub held_after_capture: Option<bool>,
}

/// How long after the capture the suite keeps an episode running to measure the hold, s.
pub const AFTER_CAPTURE_S: f64 = 5.0;

/// The summary of one scenario and target type (units in the field names).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TargetSummary {
    pub scenario: String,
    pub target: TargetKind,
    pub episodes: usize,
    pub successes: usize,
    /// Episodes that reached the enclose stage (those with a pose error).
    pub enclosed: usize,
    pub success_rate: f64,
    pub success_wilson95_low: f64,
    pub success_wilson95_high: f64,
    /// Over the episodes that reached the enclose stage.
    pub position_error_mm: Option<Distribution>,
    pub orientation_error_deg: Option<Distribution>,
    /// Over all episodes, each episode's maximum.
    pub max_arm_joint_speed_rad_per_s: Distribution,
    /// Over all episodes, each episode's maximum during the approach stage (absent in older
    /// files).
    #[serde(default)]
    pub max_arm_joint_speed_approach_rad_per_s: Option<Distribution>,
    /// Over all episodes, each episode's peak normal force.
    pub peak_contact_force_n: Distribution,
    /// Over the successful episodes.
    pub time_to_capture_s: Option<Distribution>,
    pub mean_return: f64,
    /// Over the captures measured [`AFTER_CAPTURE_S`] later (suite runs only).
    #[serde(default)]
    pub relative_spin_after_capture_deg_per_s: Option<Distribution>,
    /// [held, measured]: of the captures whose episode ran on [`AFTER_CAPTURE_S`] or ended
    /// sooner by a termination (the time limit leaves one unmeasured), those still holding the
    /// target then (suite runs only).
    #[serde(default)]
    pub held_after_capture: Option<[usize; 2]>,
}

/// An evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvaluationReport {
    pub policy: String,
    /// The command line that produced this evaluation, where a command did.
    #[serde(default)]
    pub command: Option<String>,
    pub seed: u64,
    /// Episodes drawn from every scenario that is not fixed (a fixed one runs once: policy and
    /// physics are deterministic).
    pub episodes_per_scenario: usize,
    /// The scenarios, in order.
    #[serde(default)]
    pub scenarios: Vec<String>,
    pub targets: Vec<TargetSummary>,
    pub episodes: Vec<EpisodeRecord>,
}

impl EvaluationReport {
    /// Captures and episodes over every target: (successes, episodes).
    pub fn overall(&self) -> (usize, usize) {
        self.targets
            .iter()
            .fold((0, 0), |(s, n), row| (s + row.successes, n + row.episodes))
    }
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
    held_out_seed_in_group(seed, target.index() as u64, episode)
}

fn held_out_seed_in_group(seed: u64, group: u64, episode: usize) -> u64 {
    // Hashed, not offset: (seed ^ salt) + episode made seed s + 1's episode k the same draw as
    // seed s's episode k + 1, so the sets of neighbouring seeds overlapped by all but one pose.
    splitmix64(
        splitmix64(seed ^ 0xC0FF_EE00_0000_0000) ^ (((group & 0xFFFF_FFFF) << 32) | episode as u64),
    )
}

/// The SplitMix64 finaliser (Steele, Lea and Flood 2014): a bijection on u64 that mixes every
/// input bit into every output bit.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The held-out seed of `episode` of `spec`: `random-<target>` keeps the per-target seeds of
/// [`held_out_seed`]; any other scenario is keyed by its name (FNV-1a), so adding scenarios to
/// a set never changes the draws of the others.
pub fn held_out_seed_for(seed: u64, spec: &ScenarioSpec, episode: usize) -> u64 {
    let single = match spec.targets.as_slice() {
        [target] if spec.name == format!("random-{target}") => Some(*target),
        _ => None,
    };
    match single {
        Some(target) => held_out_seed(seed, target, episode),
        None => {
            let hash = spec.name.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
                (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
            });
            held_out_seed_in_group(seed, 4 + (hash >> 32), episode)
        }
    }
}

/// The scenarios of a `--scenarios` set: `all` (held-out random poses of every target type),
/// `all-facing` (the same with the capture face towards the hand: `facing-<target>`), or a
/// comma-separated list of target types (each meaning `random-<target>`) and scenario
/// names (built-in or in `extra`).
pub fn scenario_set(set: &str, extra: &[ScenarioSpec]) -> Result<Vec<ScenarioSpec>> {
    let mut specs = Vec::new();
    for item in set.split(',').map(str::trim) {
        if item.is_empty() {
            return Err(SimError::Config(format!(
                "scenario set `{set}` has an empty entry"
            )));
        }
        if item == "all" || item == "all-facing" {
            let family = if item == "all" { "random" } else { "facing" };
            for target in TargetKind::ALL {
                specs.push(scenario::find(&format!("{family}-{target}"), extra)?);
            }
        } else if let Ok(target) = item.parse::<TargetKind>() {
            specs.push(scenario::find(&format!("random-{target}"), extra)?);
        } else {
            specs.push(scenario::find(item, extra)?);
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    specs.retain(|spec| seen.insert(spec.name.clone()));
    Ok(specs)
}

/// Runs one episode of `spec` with `seed`.
pub fn run_episode(
    env: &mut CaptureEnv,
    controller: &mut dyn Controller,
    spec: &ScenarioSpec,
    seed: u64,
) -> Result<EpisodeRecord> {
    run_episode_on(env, controller, spec, seed, None)
}

/// Runs one episode; with `after_capture` = Some(h) (and an environment that does not end on
/// success) it runs on h seconds past the capture and measures the hold then.
pub fn run_episode_on(
    env: &mut CaptureEnv,
    controller: &mut dyn Controller,
    spec: &ScenarioSpec,
    seed: u64,
    after_capture: Option<f64>,
) -> Result<EpisodeRecord> {
    let mut observation = env.reset(seed, spec)?;
    controller.reset();
    let target = env
        .scenario()
        .map(|s| s.target)
        .unwrap_or(TargetKind::Satellite);
    let mut record = EpisodeRecord {
        scenario: spec.name.clone(),
        target,
        seed,
        success: false,
        end: None,
        steps: 0,
        episode_return: 0.0,
        position_error_mm: None,
        orientation_error_deg: None,
        max_arm_joint_speed_rad_per_s: 0.0,
        max_arm_joint_speed_approach_rad_per_s: None,
        peak_contact_force_n: 0.0,
        time_to_capture_s: None,
        end_d_p_mm: None,
        relative_spin_after_capture_deg_per_s: None,
        held_after_capture: None,
    };
    let mut last_in_hand: Option<crate::pose::Pose> = None;
    // Whether the step about to run starts in the approach stage.
    let mut approaching = true;
    loop {
        let action = controller.act(env, &observation)?;
        let result = env.step(&action)?;
        record.steps += 1;
        record.episode_return += result.reward;
        let info = &result.info;
        let arm_speed = info.joint_velocities[..6]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        record.max_arm_joint_speed_rad_per_s = record.max_arm_joint_speed_rad_per_s.max(arm_speed);
        if approaching {
            let approach = record
                .max_arm_joint_speed_approach_rad_per_s
                .get_or_insert(0.0);
            *approach = approach.max(arm_speed);
        }
        approaching = info.stage == super::env::Stage::Approach;
        record.peak_contact_force_n = record
            .peak_contact_force_n
            .max(info.contacts.max_normal_force);
        if let Some([d, o]) = info.enclose_start_error {
            record.position_error_mm = Some(d * 1e3);
            record.orientation_error_deg = Some(o.to_degrees());
        }
        observation = result.observation;
        let in_hand = match (
            crate::pose::Pose::from_xyz_euler(info.ee_pose),
            crate::pose::Pose::from_xyz_euler(info.target_pose),
        ) {
            (Ok(hand), Ok(target)) => Some(hand.inverse().compose(&target)),
            _ => None,
        };
        let held_long_enough = after_capture
            .zip(info.captured_at)
            .is_some_and(|(h, at)| info.time + 1e-9 >= at + h);
        if held_long_enough {
            if let (Some(now), Some(before)) = (in_hand, last_in_hand) {
                let dt = env.config().control_period_s;
                record.relative_spin_after_capture_deg_per_s =
                    Some(now.rotation.angle_to(&before.rotation).to_degrees() / dt);
            }
            record.held_after_capture = Some(!result.terminated);
        }
        last_in_hand = in_hand;
        if result.terminated || result.truncated || held_long_enough {
            record.end = if held_long_enough && !result.terminated {
                Some(EndReason::Success)
            } else {
                info.end
            };
            record.end_d_p_mm = Some(info.d_p * 1e3);
            record.success = info.end == Some(EndReason::Success) || info.captured_at.is_some();
            if record.success {
                record.time_to_capture_s = info.captured_at.or(Some(info.time));
            }
            // Lost before the measurement: not held. Cut off by the time limit: not measured.
            if after_capture.is_some() && info.captured_at.is_some() && result.terminated {
                record.held_after_capture.get_or_insert(false);
            }
            return Ok(record);
        }
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Summarises episodes per scenario and target type, in order of first appearance.
pub fn summarise(episodes: &[EpisodeRecord]) -> Vec<TargetSummary> {
    let mut groups: Vec<(String, TargetKind)> = Vec::new();
    for e in episodes {
        if !groups
            .iter()
            .any(|(s, t)| *s == e.scenario && *t == e.target)
        {
            groups.push((e.scenario.clone(), e.target));
        }
    }
    groups.sort_by_key(|(scenario, target)| {
        (
            episodes.iter().position(|e| e.scenario == *scenario),
            *target,
        )
    });
    let mut summaries = Vec::new();
    for (scenario, target) in groups {
        let these: Vec<&EpisodeRecord> = episodes
            .iter()
            .filter(|e| e.target == target && e.scenario == scenario)
            .collect();
        let successes = these.iter().filter(|e| e.success).count();
        let (low, high) = wilson95(successes, these.len());
        let empty = Distribution {
            n: 0,
            mean: 0.0,
            median: 0.0,
            p95: 0.0,
            min: 0.0,
            max: 0.0,
        };
        summaries.push(TargetSummary {
            scenario,
            target,
            episodes: these.len(),
            successes,
            enclosed: these
                .iter()
                .filter(|e| e.position_error_mm.is_some())
                .count(),
            success_rate: successes as f64 / these.len() as f64,
            success_wilson95_low: low,
            success_wilson95_high: high,
            position_error_mm: Distribution::of(these.iter().filter_map(|e| e.position_error_mm)),
            orientation_error_deg: Distribution::of(
                these.iter().filter_map(|e| e.orientation_error_deg),
            ),
            max_arm_joint_speed_rad_per_s: Distribution::of(
                these.iter().map(|e| e.max_arm_joint_speed_rad_per_s),
            )
            .unwrap_or(empty),
            max_arm_joint_speed_approach_rad_per_s: Distribution::of(
                these
                    .iter()
                    .filter_map(|e| e.max_arm_joint_speed_approach_rad_per_s),
            ),
            peak_contact_force_n: Distribution::of(these.iter().map(|e| e.peak_contact_force_n))
                .unwrap_or(empty),
            time_to_capture_s: Distribution::of(these.iter().filter_map(|e| e.time_to_capture_s)),
            mean_return: mean(these.iter().map(|e| e.episode_return)).unwrap_or(0.0),
            relative_spin_after_capture_deg_per_s: Distribution::of(
                these
                    .iter()
                    .filter_map(|e| e.relative_spin_after_capture_deg_per_s),
            ),
            held_after_capture: these
                .iter()
                .any(|e| e.held_after_capture.is_some())
                .then(|| {
                    [
                        these
                            .iter()
                            .filter(|e| e.held_after_capture == Some(true))
                            .count(),
                        these
                            .iter()
                            .filter(|e| e.held_after_capture.is_some())
                            .count(),
                    ]
                }),
        });
    }
    summaries
}

/// The held-out episodes of `specs` (`episodes` draws each; a fixed scenario once).
fn run_held_out(
    env: &mut CaptureEnv,
    controller: &mut dyn Controller,
    specs: &[ScenarioSpec],
    episodes: usize,
    seed: u64,
    after_capture: Option<f64>,
) -> Result<Vec<EpisodeRecord>> {
    let mut records = Vec::new();
    for spec in specs {
        let runs = if spec.is_fixed() { 1 } else { episodes };
        for episode in 0..runs {
            let seed = held_out_seed_for(seed, spec, episode);
            records.push(run_episode_on(env, controller, spec, seed, after_capture)?);
        }
    }
    Ok(records)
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
    let specs = targets
        .iter()
        .map(|target| scenario::find(&format!("random-{target}"), &[]))
        .collect::<Result<Vec<_>>>()?;
    evaluate_scenarios(controller, name, config, planner, &specs, episodes, seed)
}

/// Evaluates `controller` on `episodes` held-out draws of each scenario in `specs` (a fixed
/// scenario runs once).
pub fn evaluate_scenarios(
    controller: &mut dyn Controller,
    name: &str,
    config: &TaskConfig,
    planner: Arc<dyn CapturePlanner>,
    specs: &[ScenarioSpec],
    episodes: usize,
    seed: u64,
) -> Result<EvaluationReport> {
    if episodes == 0 {
        return Err(SimError::Config(
            "an evaluation needs at least one episode".into(),
        ));
    }
    let mut env = CaptureEnv::with_planner(config.clone(), planner)?;
    let records = run_held_out(&mut env, controller, specs, episodes, seed, None)?;
    Ok(EvaluationReport::of(name, specs, episodes, seed, records))
}

impl EvaluationReport {
    /// The report of `records`, the held-out episodes of `specs`.
    fn of(
        name: &str,
        specs: &[ScenarioSpec],
        episodes: usize,
        seed: u64,
        records: Vec<EpisodeRecord>,
    ) -> Self {
        Self {
            policy: name.to_string(),
            command: None,
            seed,
            episodes_per_scenario: episodes,
            scenarios: specs.iter().map(|s| s.name.clone()).collect(),
            targets: summarise(&records),
            episodes: records,
        }
    }
}

/// One level of the non-cooperative suite.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SuiteLevel {
    /// The level's name (`task::perturbation::LEVELS`).
    pub level: String,
    pub perturbations: super::perturbation::Perturbations,
    pub report: EvaluationReport,
}

/// `capture evaluate --suite noncooperative`: the same held-out draws at every level.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SuiteReport {
    pub policy: String,
    #[serde(default)]
    pub command: Option<String>,
    pub seed: u64,
    pub episodes_per_scenario: usize,
    pub levels: Vec<SuiteLevel>,
}

/// Evaluates `controller` at each perturbation level of `levels` on the held-out draws of
/// `specs`: each episode runs on [`AFTER_CAPTURE_S`] past its capture to measure the hold.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_suite(
    controller: &mut dyn Controller,
    name: &str,
    config: &TaskConfig,
    planner: Arc<dyn CapturePlanner>,
    specs: &[ScenarioSpec],
    levels: &[String],
    episodes: usize,
    seed: u64,
) -> Result<SuiteReport> {
    if episodes == 0 || levels.is_empty() {
        return Err(SimError::Config(
            "a suite needs at least one level and one episode".into(),
        ));
    }
    let mut out = Vec::new();
    for level in levels {
        let perturbations = super::perturbation::Perturbations::level(level)?;
        let config = TaskConfig {
            perturbations: perturbations.clone(),
            end_on_success: false,
            ..config.clone()
        };
        let mut env = CaptureEnv::with_planner(config, planner.clone())?;
        let records = run_held_out(
            &mut env,
            controller,
            specs,
            episodes,
            seed,
            Some(AFTER_CAPTURE_S),
        )?;
        tracing::info!(
            level = level.as_str(),
            captured = records.iter().filter(|r| r.success).count(),
            episodes = records.len(),
            "suite level done"
        );
        out.push(SuiteLevel {
            level: level.clone(),
            perturbations,
            report: EvaluationReport::of(name, specs, episodes, seed, records),
        });
    }
    Ok(SuiteReport {
        policy: name.to_string(),
        command: None,
        seed,
        episodes_per_scenario: episodes,
        levels: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_sets_expand_targets_and_names() {
        let names = |set: &str| -> Vec<String> {
            scenario_set(set, &[])
                .expect("a valid set")
                .into_iter()
                .map(|s| s.name)
                .collect()
        };
        assert_eq!(
            names("all"),
            [
                "random-satellite",
                "random-plate",
                "random-rod",
                "random-irregular"
            ]
        );
        assert_eq!(names("rod, fig11,random-rod"), ["random-rod", "fig11"]);
        let error = scenario_set("fig11,nonsense", &[]).expect_err("unknown name");
        assert!(error.to_string().contains("unknown scenario `nonsense`"));
        assert!(scenario_set("fig11,,a1", &[]).is_err());
    }

    #[test]
    fn neighbouring_held_out_seeds_draw_disjoint_sets() {
        for target in TargetKind::ALL {
            let of = |seed: u64| -> std::collections::BTreeSet<u64> {
                (0..1000).map(|k| held_out_seed(seed, target, k)).collect()
            };
            let (zero, one) = (of(0), of(1));
            assert_eq!(zero.len(), 1000);
            assert!(
                zero.is_disjoint(&one),
                "{target}: seeds 0 and 1 share draws"
            );
        }
    }

    #[test]
    fn held_out_seeds_keep_the_per_target_draws() {
        let rod = scenario::find("random-rod", &[]).expect("built in");
        assert_eq!(
            held_out_seed_for(3, &rod, 7),
            held_out_seed(3, TargetKind::Rod, 7)
        );
        let fig11 = scenario::find("fig11", &[]).expect("built in");
        let random = scenario::find("random", &[]).expect("built in");
        assert_ne!(
            held_out_seed_for(3, &fig11, 0),
            held_out_seed_for(3, &random, 0)
        );
    }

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
