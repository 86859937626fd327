//! The capture environment: `reset(seed, scenario)` and `step(action)`.
//!
//! **Control period.** One `step` applies an action a ∈ [−1, 1]¹⁴ for `control_period_s`
//! (default 0.05 s = 25 physics steps of 2 ms, i.e. 20 Hz). a[6..14] are normalised finger
//! torques (scaled by each joint's limit, `robot::torque_limits`); a[0..6] are normalised arm
//! torques, arm joint speeds or a grasp-centre twist, as `TaskConfig::action` says
//! (`task::action`); the torques are computed once per control step and held.
//!
//! **Stages (§4.1).** The episode starts in *approach*. It switches, once and for good, to
//! *enclose* at the first control step where d_p < `switch_distance_m`, o_p <
//! `switch_angle_rad` and the grasp centre moved slower than `switch_speed_m_per_s` on average
//! over the control period. The stage
//! is in the observation (index 58).
//!
//! **Termination** (the bootstrap is masked): success; the arm, base or palm (and, by default,
//! a finger) touching the target during the approach; the target leaving the capture range or moving further than
//! `max_displacement_m` from its start; a physics step that fails (MuJoCo warning, NaN).
//! **Truncation** (the bootstrap stays): the time limit. They are never both true.
//!
//! **Approach only** (`TaskConfig::approach_only`): the switch to enclose is itself the
//! success and terminates the episode.
//!
//! **Perturbations** (`TaskConfig::perturbations`, `task::perturbation`; all off by
//! default). With a perturbed model or sensing, the episode runs on its own *world* (the
//! scaled model) while the controllers and the observation see a *belief*: the nominal model
//! set, every control step, to the measured (noisy, late) joint state and target pose. The
//! computed-torque inner loop and the open-hand hold take M(q) and C(q, q̇) from the belief,
//! g in the observation is planned from the observed target pose, and the scripted controller
//! reads the belief ([`CaptureEnv::belief`]). The task's own rules (stage switch, contacts,
//! hold, reward, end) are judged on the world. Without perturbations the two are one
//! simulation, exactly as before.
//!
//! **Success** (measured): in the enclose stage, all four fingers touch the target and the
//! target's motion relative to the grasp centre stays below `max_relative_speed_m_per_s` and
//! `max_relative_angular_speed_rad_per_s` for `hold_s` without a break; and the pose error when
//! enclosing began was within the switch tolerances (recorded in `StepInfo`).

use super::action;
use super::config::TaskConfig;
use super::observation::{self, ACT_DIM, OBS_DIM, ObservationParts};
use super::perturbation::{self, Draw, Measurement};
use super::reward::{self, RewardInputs, RewardTerms};
use super::scenario::{Scenario, ScenarioSpec, simulation_with};
use super::scripted::{ControllerView, ScriptedController, ScriptedState};
use crate::physics::{N_ARM, NJ, Physics, TargetContacts};
use crate::planner::{AnalyticPlanner, CapturePlanner};
use crate::pose::Pose;
use crate::targets::TargetKind;
use crate::{Result, SimError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

pub use super::stage::Stage;

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Captured (termination).
    Success,
    /// An arm link or the base touched the target before enclosing (termination).
    ArmContact,
    /// The palm touched the target before enclosing (termination).
    PalmContact,
    /// A finger touched the target before enclosing (termination, when
    /// `StageConfig::end_on_finger_contact_in_approach`).
    FingerContact,
    /// The target left the capture range (termination).
    TargetLost,
    /// The physics diverged (termination).
    Diverged,
    /// The time limit (truncation).
    TimeLimit,
}

impl EndReason {
    pub fn is_termination(self) -> bool {
        self != EndReason::TimeLimit
    }
}

/// Everything measured in one step; `reward` can be recomputed from `terms`.
#[derive(Debug, Clone, Serialize)]
pub struct StepInfo {
    pub step: usize,
    /// Simulated time, s.
    pub time: f64,
    pub stage: Stage,
    pub terms: RewardTerms,
    /// Distance from the grasp centre to P, m.
    pub d_p: f64,
    /// Distance from the grasp centre to the approach-corridor goal
    /// (`RewardConfig::corridor_slope`), m.
    pub d_c: f64,
    /// Angle between the end-effector attitude and R, rad.
    pub o_p: f64,
    pub contacts: TargetContacts,
    /// A finger touched the target at some physics step of this control step, during the
    /// approach (the contact penalty r_c is paid).
    pub approach_finger_touch: bool,
    /// All four fingers touched within the contact window (c_t is paid).
    pub four_finger_contact: bool,
    /// Ω_b = (x, y, z, φ, θ, ψ) of the grasp centre, m and rad.
    pub ee_pose: [f64; 6],
    /// Ω_o of the target.
    pub target_pose: [f64; 6],
    /// g = (P, R) as (x, y, z, φ, θ, ψ).
    pub planned_pose: [f64; 6],
    pub joint_positions: [f64; NJ],
    pub joint_velocities: [f64; NJ],
    /// (d_p, o_p) when the enclose stage began.
    pub enclose_start_error: Option<[f64; 2]>,
    /// How long the current hold has lasted, s.
    pub hold_time: f64,
    /// Episode time at which the target was first captured (the hold lasted
    /// `success.hold_s` at a good enclose pose), s; with `end_on_success` the episode ends then.
    pub captured_at: Option<f64>,
    pub end: Option<EndReason>,
}

/// What `step` returns.
#[derive(Debug, Clone)]
pub struct StepResult {
    /// The observation after the step (the true final one when the episode ended).
    pub observation: Vec<f32>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: StepInfo,
}

/// One capture environment.
#[derive(Debug)]
pub struct CaptureEnv {
    config: TaskConfig,
    /// Where g = (P | R) comes from, each control step, for the target where it is then.
    planner: Arc<dyn CapturePlanner>,
    /// One nominal simulation per target type: the world when nothing perturbs the model or
    /// the sensing, the belief otherwise.
    simulations: BTreeMap<TargetKind, Physics>,
    /// The present episode's world when the model or the sensing is perturbed.
    world: Option<Physics>,
    episode: Option<Episode>,
    /// Time spent inside MuJoCo's step over the environment's life (for the wrapper-cost
    /// benchmark: the rest of `step` is the wrapper).
    physics_time: std::time::Duration,
    /// The scripted controller's memory in a residual action space
    /// (`ActionConfig::residual_scale`), reset with each episode.
    base: ScriptedState,
}

#[derive(Debug, Clone)]
struct Episode {
    scenario: Scenario,
    /// Which of the target's equivalent grasps this episode aims at.
    symmetry: usize,
    /// g = (P | R) for the target where it is now (the equivalent grasp `symmetry`).
    planned: Pose,
    stage: Stage,
    steps: usize,
    /// When each finger's present contact began, s.
    touching_since: [Option<f64>; 4],
    hold_time: f64,
    /// When the hold first lasted `success.hold_s`, s.
    captured_at: Option<f64>,
    enclose_start_error: Option<[f64; 2]>,
    last_in_hand: Pose,
    /// Grasp-centre position at the end of the previous control step.
    last_ee_position: nalgebra::Vector3<f64>,
    last_observation: Vec<f32>,
    done: bool,
    /// The episode's drawn perturbations.
    draw: Draw,
    /// g as the robot plans it, from the observed target pose.
    planned_seen: Pose,
    /// Measurements not yet observed (the latency queue), oldest first.
    measurements: VecDeque<Measurement>,
    sensing_rng: ChaCha8Rng,
}

impl CaptureEnv {
    /// An environment whose capture pose g comes from the target's grasp region
    /// ([`AnalyticPlanner`]).
    pub fn new(config: TaskConfig) -> Result<Self> {
        Self::with_planner(config, Arc::new(AnalyticPlanner))
    }

    /// An environment whose capture pose g comes from `planner`.
    pub fn with_planner(config: TaskConfig, planner: Arc<dyn CapturePlanner>) -> Result<Self> {
        if !(config.control_period_s > 0.0 && config.time_limit_s >= config.control_period_s) {
            return Err(SimError::Config(format!(
                "control_period_s ({}) must be positive and no longer than time_limit_s ({})",
                config.control_period_s, config.time_limit_s
            )));
        }
        config.action.validate().map_err(SimError::Config)?;
        config.perturbations.validate()?;
        config.scripted.validate()?;
        if !(config.base_range_deg.is_finite() && (90.0..=360.0).contains(&config.base_range_deg)) {
            return Err(SimError::Config(format!(
                "task.base_range_deg {} is not an angle in [90, 360] degrees",
                config.base_range_deg
            )));
        }
        Ok(Self {
            config,
            planner,
            simulations: BTreeMap::new(),
            world: None,
            episode: None,
            physics_time: std::time::Duration::ZERO,
            base: ScriptedState::default(),
        })
    }

    pub fn config(&self) -> &TaskConfig {
        &self.config
    }

    /// The planner that gives g.
    pub fn planner(&self) -> &Arc<dyn CapturePlanner> {
        &self.planner
    }

    /// The drawn scenario of the current episode.
    pub fn scenario(&self) -> Option<&Scenario> {
        self.episode.as_ref().map(|e| &e.scenario)
    }

    /// The simulation of the current episode: the truth.
    pub fn physics(&self) -> Option<&Physics> {
        if self.world.is_some() {
            return self.world.as_ref();
        }
        let kind = self.episode.as_ref()?.scenario.target;
        self.simulations.get(&kind)
    }

    /// What the robot knows: the nominal model at the measured state (the same simulation as
    /// [`CaptureEnv::physics`] when nothing is perturbed). Controllers read this.
    pub fn belief(&self) -> Option<&Physics> {
        let kind = self.episode.as_ref()?.scenario.target;
        self.simulations.get(&kind)
    }

    /// The present episode's drawn perturbations.
    pub fn perturbation(&self) -> Option<&Draw> {
        self.episode.as_ref().map(|e| &e.draw)
    }

    /// Starts an episode of `spec` drawn with `seed` (the perturbations too); returns the first
    /// observation.
    pub fn reset(&mut self, seed: u64, spec: &ScenarioSpec) -> Result<Vec<f32>> {
        for &kind in &spec.targets {
            simulation_with(&mut self.simulations, kind, self.config.base_range_deg)?;
        }
        let scenario = spec.draw(seed, &mut self.simulations)?;
        let draw = self.config.perturbations.draw(seed);
        self.reset_with(scenario, draw)
    }

    /// Starts an episode of an already drawn scenario, unperturbed.
    pub fn reset_to(&mut self, scenario: Scenario) -> Result<Vec<f32>> {
        self.reset_with(scenario, Draw::default())
    }

    /// Starts an episode of an already drawn scenario with drawn perturbations.
    pub fn reset_with(&mut self, scenario: Scenario, draw: Draw) -> Result<Vec<f32>> {
        let perturbations = &self.config.perturbations;
        let separate = perturbations.perturbs_model() || perturbations.perturbs_sensing();
        self.world = if separate {
            let options = simulation_with(
                &mut self.simulations,
                scenario.target,
                self.config.base_range_deg,
            )?
            .options()
            .clone()
            .with_scales(draw.model);
            Some(Physics::new(&options)?)
        } else {
            None
        };
        let separate = self.world.is_some();
        let physics = match self.world.as_mut() {
            Some(world) => world,
            None => simulation_with(
                &mut self.simulations,
                scenario.target,
                self.config.base_range_deg,
            )?,
        };
        physics.reset_robot(&crate::ik::with_open_hand(&scenario.start_arm));
        physics.set_target_pose(&scenario.target_pose);
        physics.set_target_velocity(draw.drift_m_per_s, draw.spin_rad_per_s);
        physics.reset_time();
        physics.forward();
        let region = scenario.target.grasp_region();
        let hand = physics.grasp_center_pose().rotation;
        let planned = self.planner.plan(scenario.target, &scenario.target_pose)?;
        let candidates = region.equivalents_of(&planned);
        let symmetry = (0..candidates.len())
            .min_by(|&a, &b| {
                candidates[a]
                    .rotation
                    .angle_to(&hand)
                    .total_cmp(&candidates[b].rotation.angle_to(&hand))
            })
            .unwrap_or(0);
        let in_hand = physics
            .grasp_center_pose()
            .inverse()
            .compose(&physics.target_pose());
        let mut sensing_rng = ChaCha8Rng::seed_from_u64(draw.sensing_seed);
        let first = perturbation::measure(perturbations, measurement(physics), &mut sensing_rng);
        let mut episode = Episode {
            scenario,
            symmetry,
            planned: candidates[symmetry],
            planned_seen: candidates[symmetry],
            draw,
            measurements: VecDeque::from([first]),
            sensing_rng,
            stage: Stage::Approach,
            steps: 0,
            touching_since: [None; 4],
            hold_time: 0.0,
            captured_at: None,
            enclose_start_error: None,
            last_in_hand: in_hand,
            last_ee_position: physics.grasp_center_pose().position,
            last_observation: vec![0.0; OBS_DIM],
            done: false,
        };
        let contacts = physics.target_contacts();
        if separate {
            let belief = simulation_with(
                &mut self.simulations,
                episode.scenario.target,
                self.config.base_range_deg,
            )?;
            belief.reset_time();
            sync(belief, &episode.measurements[0]);
            episode.planned_seen = planned_pose(belief, self.planner.as_ref(), episode.symmetry)?;
            episode.last_observation =
                observe(belief, &episode.planned_seen, false, contacts.finger);
        } else {
            episode.last_observation = observe(physics, &episode.planned, false, contacts.finger);
        }
        let observation = episode.last_observation.clone();
        self.episode = Some(episode);
        self.base = ScriptedState::default();
        Ok(observation)
    }

    /// Applies `action` (14 numbers in [−1, 1], `task::action`) for one control period.
    pub fn step(&mut self, action: &[f32]) -> Result<StepResult> {
        if action.len() != ACT_DIM {
            return Err(SimError::Shape {
                what: "action",
                got: action.len(),
                expected: ACT_DIM,
            });
        }
        let residual;
        let action = if self.config.action.residual()
            && self.episode.as_ref().is_some_and(|e| !e.done)
            && action.iter().all(|a| a.is_finite())
        {
            // The controller reads the environment through fields apart from its own memory.
            let view = Sensed {
                config: &self.config,
                simulations: &self.simulations,
                episode: self.episode.as_ref(),
            };
            let base = ScriptedController::default().command(&view, &mut self.base);
            residual = self.config.action.combine(&base, action);
            &residual[..]
        } else {
            action
        };
        let episode = self.episode.as_mut().ok_or(SimError::EpisodeOver)?;
        if episode.done {
            return Err(SimError::EpisodeOver);
        }
        // The controllers' view: the nominal model at the measured state.
        let belief = self
            .simulations
            .get_mut(&episode.scenario.target)
            .ok_or(SimError::EpisodeOver)?;
        if action.iter().any(|a| !a.is_finite()) {
            return Err(SimError::NonFinite {
                what: "action",
                time: belief.time(),
            });
        }
        let limits = crate::robot::torque_limits();
        let mut tau: Vec<f64> = action
            .iter()
            .zip(&limits)
            .map(|(a, limit)| f64::from(a.clamp(-1.0, 1.0)) * limit)
            .collect();
        let hold =
            episode.stage == Stage::Approach && self.config.stage.hold_fingers_open_in_approach;
        match action::desired_joint_speeds(&self.config.action, belief, action) {
            None if hold => open_hand_hold(belief, &limits, &mut tau),
            None => {}
            Some(qdot_des) => {
                let finger_qacc = if hold {
                    action::open_hand_qacc(belief)
                } else {
                    [0.0; NJ - N_ARM]
                };
                let tracked = action::track_joint_speeds(
                    belief,
                    &qdot_des,
                    &finger_qacc,
                    self.config.action.k_velocity,
                    &limits,
                );
                let driven = if hold { NJ } else { N_ARM };
                tau[..driven].copy_from_slice(&tracked[..driven]);
            }
        }
        // The motors' gain errors act on the world only.
        for (t, gain) in tau.iter_mut().zip(&episode.draw.torque_gains) {
            *t *= gain;
        }
        let separate = self.world.is_some();
        let physics = match self.world.as_mut() {
            Some(world) => world,
            None => belief,
        };
        physics.set_torques(&tau)?;

        let config = &self.config;
        let approaching = episode.stage == Stage::Approach;
        let mut arm_hit = false;
        let mut palm_hit = false;
        let mut finger_hit = false;
        let mut diverged = false;
        let physics_start = std::time::Instant::now();
        for _ in 0..config.substeps() {
            if physics.step().is_err() {
                diverged = true;
                break;
            }
            if approaching {
                let touch = physics.approach_contacts();
                arm_hit |= touch.arm;
                palm_hit |= touch.palm;
                finger_hit |= touch.finger;
            }
        }
        self.physics_time += physics_start.elapsed();
        episode.steps += 1;
        let time = physics.time();

        // A diverged step may leave a non-finite target pose: keep the last g then (the episode
        // ends with `Diverged` below).
        let planned = match planned_pose(physics, self.planner.as_ref(), episode.symmetry) {
            Ok(planned) => planned,
            Err(_) if diverged => episode.planned,
            Err(error) => return Err(error),
        };
        episode.planned = planned;
        let ee = physics.grasp_center_pose();
        let target = physics.target_pose();
        let d_p = (ee.position - planned.position).norm();
        let d_c = reward::corridor_distance(
            &ee.position,
            &planned.position,
            &(planned.rotation * nalgebra::Vector3::z()),
            &config.reward,
        );
        let o_p = ee.rotation.angle_to(&planned.rotation);
        let contacts = physics.target_contacts();

        // Relative motion of the target in the hand over this control period.
        let in_hand = ee.inverse().compose(&target);
        let dt = config.control_period_s;
        let relative_speed = (in_hand.position - episode.last_in_hand.position).norm() / dt;
        let relative_angular = in_hand.rotation.angle_to(&episode.last_in_hand.rotation) / dt;
        episode.last_in_hand = in_hand;

        // Stage switch; the hand's speed is its mean over the control period.
        let ee_speed = (ee.position - episode.last_ee_position).norm() / dt;
        episode.last_ee_position = ee.position;
        let mut switched = false;
        if episode.stage == Stage::Approach && !diverged {
            let s = &config.stage;
            if d_p < s.switch_distance_m
                && o_p < s.switch_angle_rad
                && ee_speed < s.switch_speed_m_per_s
            {
                episode.stage = Stage::Enclose;
                episode.enclose_start_error = Some([d_p, o_p]);
                switched = true;
            }
        }

        // Contact window for c_t.
        for (since, &touching) in episode.touching_since.iter_mut().zip(&contacts.finger) {
            *since = match (touching, *since) {
                (true, None) => Some(time),
                (true, started) => started,
                (false, _) => None,
            };
        }
        let four_finger_contact = match episode.touching_since {
            [Some(a), Some(b), Some(c), Some(d)] => {
                let first = a.min(b).min(c).min(d);
                let last = a.max(b).max(c).max(d);
                last - first <= config.reward.contact_window_s
            }
            _ => false,
        };

        // Hold for success.
        // In approach-only mode the enclose stage never runs: the switching step is scored and
        // observed as the approach it ends.
        let enclosing = episode.stage == Stage::Enclose && !config.approach_only;
        let steady = relative_speed < config.success.max_relative_speed_m_per_s
            && relative_angular < config.success.max_relative_angular_speed_rad_per_s;
        if enclosing && contacts.all_fingers() && steady {
            episode.hold_time += dt;
        } else {
            episode.hold_time = 0.0;
        }
        let pose_ok = episode.enclose_start_error.is_some_and(|[d, o]| {
            d <= config.stage.switch_distance_m && o <= config.stage.switch_angle_rad
        });
        let captured = pose_ok && episode.hold_time + 1e-9 >= config.success.hold_s;
        if captured && episode.captured_at.is_none() {
            episode.captured_at = Some(time);
        }

        // Where the target would be now on its own (its drawn drift; no gravity in orbit).
        let start = episode.scenario.target_pose.position + episode.draw.drift_m_per_s * time;
        let range = &config.capture_range;
        let outside =
            (0..3).any(|k| target.position[k] < range.min[k] || target.position[k] > range.max[k]);
        // A captured target moves with the hand; only an uncaptured one can be pushed away.
        let displaced = episode.captured_at.is_none()
            && (target.position - start).norm() > range.max_displacement_m;

        let end = if diverged {
            Some(EndReason::Diverged)
        } else if approaching && arm_hit {
            Some(EndReason::ArmContact)
        } else if approaching && palm_hit {
            Some(EndReason::PalmContact)
        } else if approaching && finger_hit && config.stage.end_on_finger_contact_in_approach {
            Some(EndReason::FingerContact)
        } else if outside || displaced {
            Some(EndReason::TargetLost)
        } else if (switched && config.approach_only) || (captured && config.end_on_success) {
            Some(EndReason::Success)
        } else if episode.steps >= config.max_steps() {
            Some(EndReason::TimeLimit)
        } else {
            None
        };

        let q = physics.joint_positions();
        let finger_q = std::array::from_fn(|i| [q[6 + 2 * i], q[6 + 2 * i + 1]]);
        let terms = reward::compute(
            &config.reward,
            &RewardInputs {
                d_p,
                d_c,
                o_p,
                finger_q,
                four_finger_contact,
                enclosing,
                approach_finger_contact: approaching && finger_hit,
            },
        );
        let joint_velocities = physics.joint_velocities();
        let truth = measurement(physics);
        let observation = if diverged {
            episode.last_observation.clone()
        } else if separate {
            // Measure now; observe what was measured `latency_steps` control periods ago.
            let now = perturbation::measure(&config.perturbations, truth, &mut episode.sensing_rng);
            episode.measurements.push_back(now);
            while episode.measurements.len() > config.perturbations.latency_steps + 1 {
                episode.measurements.pop_front();
            }
            let belief = self
                .simulations
                .get_mut(&episode.scenario.target)
                .ok_or(SimError::EpisodeOver)?;
            sync(belief, &episode.measurements[0]);
            episode.planned_seen = planned_pose(belief, self.planner.as_ref(), episode.symmetry)?;
            observe(belief, &episode.planned_seen, enclosing, contacts.finger)
        } else {
            episode.planned_seen = planned;
            observe(physics, &planned, enclosing, contacts.finger)
        };
        episode.last_observation.clone_from(&observation);
        let terminated = end.is_some_and(EndReason::is_termination);
        let truncated = end == Some(EndReason::TimeLimit);
        episode.done = end.is_some();
        let info = StepInfo {
            step: episode.steps,
            time,
            stage: episode.stage,
            terms,
            d_p,
            d_c,
            o_p,
            contacts,
            approach_finger_touch: approaching && finger_hit,
            four_finger_contact,
            ee_pose: ee.to_xyz_euler(),
            target_pose: target.to_xyz_euler(),
            planned_pose: planned.to_xyz_euler(),
            joint_positions: q,
            joint_velocities,
            enclose_start_error: episode.enclose_start_error,
            hold_time: episode.hold_time,
            captured_at: episode.captured_at,
            end,
        };
        Ok(StepResult {
            observation,
            reward: terms.total,
            terminated,
            truncated,
            info,
        })
    }

    /// Total time spent in the physics substeps (MuJoCo's step and the per-substep contact
    /// check) since the environment was made.
    pub fn physics_time(&self) -> std::time::Duration {
        self.physics_time
    }

    /// The planned capture pose g of the current episode, for the target where it is now.
    pub fn planned_pose(&self) -> Option<Pose> {
        self.episode.as_ref().map(|e| e.planned)
    }

    /// g as the robot plans it: from the observed target pose (the same as
    /// [`CaptureEnv::planned_pose`] without sensing perturbations). Controllers read this.
    pub fn planned_pose_seen(&self) -> Option<Pose> {
        self.episode.as_ref().map(|e| e.planned_seen)
    }

    /// The stage of the current episode.
    pub fn stage(&self) -> Option<Stage> {
        self.episode.as_ref().map(|e| e.stage)
    }
}

/// g = (P, R) for the target where it is now: the planner's grasp turned to the equivalent
/// grasp `symmetry`.
fn planned_pose(physics: &Physics, planner: &dyn CapturePlanner, symmetry: usize) -> Result<Pose> {
    let kind = physics.options().target;
    let planned = planner.plan(kind, &physics.target_pose())?;
    let candidates = kind.grasp_region().equivalents_of(&planned);
    Ok(candidates[symmetry.min(candidates.len() - 1)])
}

/// The true joint state and target pose.
fn measurement(physics: &Physics) -> Measurement {
    Measurement {
        q: physics.joint_positions(),
        qdot: physics.joint_velocities(),
        target: physics.target_pose(),
    }
}

/// Sets the belief to a measurement: robot joints, their speeds and the target's pose (at
/// rest: the nominal model does not know the target's motion).
fn sync(belief: &mut Physics, seen: &Measurement) {
    belief.reset_robot(&seen.q);
    belief.set_joint_velocities(&seen.qdot);
    belief.set_target_pose(&seen.target);
    belief.forward();
}

fn observe(
    physics: &Physics,
    planned: &Pose,
    enclosing: bool,
    finger_contact: [bool; 4],
) -> Vec<f32> {
    let mut out = vec![0.0; OBS_DIM];
    let q = physics.joint_positions();
    let qdot = physics.joint_velocities();
    let ee = physics.grasp_center_pose();
    let target = physics.target_pose();
    observation::write(
        &ObservationParts {
            q: &q,
            qdot: &qdot,
            ee: &ee,
            target: &target,
            planned,
            enclosing,
            finger_contact,
        },
        &mut out,
    );
    out
}

/// Finger torques of a computed-torque hold of the open hand ([`crate::robot::OPEN_FINGER`]),
/// τ_f = [M(q)·q̈_des + C(q, q̇)q̇ − τ_passive]_fingers with the arm's q̈_des = 0, so the
/// arm's motion does not swing the fingers; within the torque limits, written over
/// `tau[6..14]`.
fn open_hand_hold(physics: &crate::physics::Physics, limits: &[f64], tau: &mut [f64]) {
    let mut qacc = nalgebra::DVector::zeros(NJ);
    for (k, value) in action::open_hand_qacc(physics).into_iter().enumerate() {
        qacc[N_ARM + k] = value;
    }
    let hold = physics.mass_matrix() * qacc + physics.bias_forces() - physics.passive_forces();
    for k in N_ARM..tau.len() {
        tau[k] = hold[k].clamp(-limits[k], limits[k]);
    }
}

/// What the scripted controller reads of an environment, borrowed field by field: the residual
/// base is commanded through it while the environment lends the controller its memory.
struct Sensed<'a> {
    config: &'a TaskConfig,
    simulations: &'a BTreeMap<TargetKind, Physics>,
    episode: Option<&'a Episode>,
}

impl ControllerView for Sensed<'_> {
    fn config(&self) -> &TaskConfig {
        self.config
    }
    fn belief(&self) -> Option<&Physics> {
        self.simulations.get(&self.episode?.scenario.target)
    }
    fn planned_pose_seen(&self) -> Option<Pose> {
        self.episode.map(|e| e.planned_seen)
    }
    fn stage(&self) -> Option<Stage> {
        self.episode.map(|e| e.stage)
    }
}

/// What the scripted controller reads of the environment.
impl ControllerView for CaptureEnv {
    fn config(&self) -> &TaskConfig {
        CaptureEnv::config(self)
    }
    fn belief(&self) -> Option<&Physics> {
        CaptureEnv::belief(self)
    }
    fn planned_pose_seen(&self) -> Option<Pose> {
        CaptureEnv::planned_pose_seen(self)
    }
    fn stage(&self) -> Option<Stage> {
        CaptureEnv::stage(self)
    }
}
