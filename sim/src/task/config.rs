//! The task's configuration: one typed struct, every value documented, serde with
//! `deny_unknown_fields` so a misspelt key is an error rather than a silent default.

use serde::{Deserialize, Serialize};

/// Reward coefficients of §3.6: r = k_t r_t + k_p r_p + k_g r_g.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Weight of the time-step term (paper: 1).
    pub k_t: f64,
    /// Weight of the pose term r_p = 1/(1 + d_p + o_p) (paper: 0.5).
    pub k_p: f64,
    /// Weight of the grasp term r_g = Σ_i(θ_i2 − θ_i1) + c_t (paper: 0.5).
    pub k_g: f64,
    /// The time-step term r_t, paid every control step. The paper leaves its value open
    /// ("keeps the total reward in range"). −0.05 keeps k_p r_p + k_t r_t positive across the
    /// capture range, so ending an episode early by a failure never pays.
    pub r_t: f64,
    /// c_t, paid on each control step of the enclose stage at which all four fingers touch the
    /// target and the first of them touched no earlier than `contact_window_s` ago.
    pub c_t: f64,
    /// The "certain time window" of §3.6 within which all four fingers must make contact, s.
    pub contact_window_s: f64,
    /// Whether the finger term Σ(θ_i2 − θ_i1) is paid during the approach too. The paper's
    /// two stages close the fingers only once the hand is in place, so by default the grasp
    /// term r_g counts in the enclose stage only.
    pub grasp_term_in_approach: bool,
    /// Whether Σ_i(θ_i2 − θ_i1) is counted from the open hand, Σ_i[(θ_i2 − θ_i1) − (θ_2,open −
    /// θ_1,open)], so that r_g is 0 at the switch and grows as the fingers close. The open hand
    /// (θ_1 = 0.9, θ_2 = 0 rad) has Σ = −3.6, so counted from zero (the paper's literal form,
    /// `false`) every enclose step pays k_g·(−3.6) = −1.8 until the fingers have closed
    /// halfway, and reaching the enclose stage looks worse than staying in the approach.
    pub grasp_term_from_open_hand: bool,
    /// Slope c of the approach corridor, the one reward shaping this project adds to §3.6
    /// (0 turns it off and gives the paper's r_p exactly). During the approach, r_p measures
    /// the distance d_c to a corridor goal G = P − u·min(c·l, `PRE_GRASP_DISTANCE`) instead of
    /// d_p, where u is the planned approach axis (R's z axis, pointing into the target) and l
    /// is the grasp centre's distance from that axis: far from the axis the goal is the
    /// pre-grasp point 0.3 m back, on the axis it is P, in between a cone of half-angle
    /// atan(1/c) around the axis. The paper's stage 1 "avoids collisions with the target
    /// during the approach"; d_p alone pulls the open hand straight at P from whatever side
    /// it starts on, and both OAC and SAC learnt to shove the target that way (0/80 captures
    /// after 340k steps, docs/training). In the enclose stage r_p uses d_p.
    pub corridor_slope: f64,
    /// What d_c measures: the distance to the corridor goal G (`goal`, the default, which the
    /// shipped runs used) or the length of the path still to go through G to P (`path`).
    pub corridor_measure: CorridorMeasure,
    /// Paid (subtracted) on an approach-stage control step in which a finger touched the
    /// target (the last step when `end_on_finger_contact_in_approach` ends the episode
    /// there): the open fingers brushing it are what pushes an uncaptured target away.
    pub approach_contact_penalty: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            k_t: 1.0,
            k_p: 0.5,
            k_g: 0.5,
            r_t: -0.05,
            c_t: 5.0,
            contact_window_s: 1.0,
            grasp_term_in_approach: false,
            grasp_term_from_open_hand: true,
            corridor_slope: 3.0,
            corridor_measure: CorridorMeasure::Goal,
            approach_contact_penalty: 1.0,
        }
    }
}

/// What the approach-stage distance d_c of `RewardConfig::corridor_slope` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CorridorMeasure {
    /// d_c = |x_b − G|. On the axis G is P, beside it G is the pre-grasp point 0.3 m back, so
    /// as the hand comes onto the axis at the pre-grasp point its goal jumps forward to P and
    /// d_c rises from about 0.1 to 0.3 m: a ridge in r_p just before the final, straight entry.
    #[default]
    Goal,
    /// d_c = |x_b − G| + |G − P|, the length of the path still to go through G to P. It is
    /// continuous and falls all the way along the corridor to P: at the pre-grasp point on the
    /// axis it is 0.3 m, and entering along the axis takes it to 0.
    Path,
}

impl std::str::FromStr for CorridorMeasure {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "goal" => Ok(Self::Goal),
            "path" => Ok(Self::Path),
            other => Err(format!(
                "unknown corridor measure `{other}`: use goal or path"
            )),
        }
    }
}

/// When the approach stage hands over to the enclose stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageConfig {
    /// d_p below which the hand counts as at the capture point, m.
    pub switch_distance_m: f64,
    /// o_p below which the hand counts as at the planned attitude, rad.
    pub switch_angle_rad: f64,
    /// Grasp-centre speed below which the approach counts as finished ("slowly"), m/s.
    pub switch_speed_m_per_s: f64,
    /// Whether the hand stays open during the approach (§4.1: the arm approaches, then the
    /// fingers enclose): the finger actions are then replaced by a joint-space hold of the
    /// open pose, τ = k(θ_open − θ) − d·θ̇, and only the arm answers to the policy. The
    /// fingers answer to the policy in the enclose stage. Off, a free finger flails into the
    /// target and pushes it away long before the hand arrives.
    pub hold_fingers_open_in_approach: bool,
    /// Whether a finger touching the target during the approach ends the episode
    /// (`EndReason::FingerContact`, a termination), as the arm and palm always do. §4.1's first
    /// stage "avoids collisions with the target during the approach"; a brush of the open
    /// fingers is what pushes a free-floating target away, and ending the episode there makes
    /// that cost immediate instead of a `TargetLost` seconds later (by then the push is
    /// dozens of discounted steps back). The scripted controller never touches during its
    /// approach on the named scenarios.
    pub end_on_finger_contact_in_approach: bool,
}

impl Default for StageConfig {
    fn default() -> Self {
        Self {
            switch_distance_m: 0.08,
            switch_angle_rad: 0.15,
            switch_speed_m_per_s: 0.1,
            hold_fingers_open_in_approach: true,
            end_on_finger_contact_in_approach: true,
        }
    }
}

/// What counts as a capture (measured, not assumed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessConfig {
    /// The hold must last this long with all four fingers touching, s.
    pub hold_s: f64,
    /// Largest linear speed of the target relative to the palm during the hold, m/s.
    pub max_relative_speed_m_per_s: f64,
    /// Largest angular speed of the target relative to the palm during the hold, rad/s.
    pub max_relative_angular_speed_rad_per_s: f64,
}

impl Default for SuccessConfig {
    fn default() -> Self {
        Self {
            hold_s: 0.5,
            max_relative_speed_m_per_s: 0.03,
            max_relative_angular_speed_rad_per_s: 0.05,
        }
    }
}

/// The region the target must stay in: outside it the target is lost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureRange {
    /// Lower corner of the box, m (world frame; the arm stands at the origin).
    pub min: [f64; 3],
    /// Upper corner of the box, m.
    pub max: [f64; 3],
    /// An uncaptured target further than this from where it started has been pushed away, m.
    pub max_displacement_m: f64,
}

impl Default for CaptureRange {
    fn default() -> Self {
        Self {
            min: [-3.0, -2.0, 0.3],
            max: [-1.0, 1.5, 2.2],
            max_displacement_m: 0.5,
        }
    }
}

/// Everything about the task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Control period: one `step` holds the torques for this long, s (25 physics steps of 2 ms).
    pub control_period_s: f64,
    /// Time limit of an episode, s. Reaching it truncates; it never terminates.
    pub time_limit_s: f64,
    pub reward: RewardConfig,
    pub stage: StageConfig,
    pub success: SuccessConfig,
    pub capture_range: CaptureRange,
    /// What the arm part of the action commands (torques, joint speeds or a grasp-centre
    /// twist; `task::action`).
    pub action: super::action::ActionConfig,
    /// Makes the approach stage a task of its own: the episode terminates with
    /// `EndReason::Success` at the control step where the env would switch to the enclose
    /// stage (the switch tolerances of `stage` define success). Off by default (the full
    /// two-stage task).
    pub approach_only: bool,
    /// Whether a capture (the hold of `success`) ends the episode with `EndReason::Success`.
    ///
    /// On by default, for evaluation. Training turns it off: the paper's grasp term pays up
    /// to ≈ 7.4 per step (k_g times Σ_i(θ_i2 − θ_i1) counted from the open hand) while the fingers stay closed, so a terminal
    /// capture would stop the best payments and teach the policy to avoid capturing. With it
    /// off the episode runs on to the time limit (a truncation), the capture is recorded in
    /// `StepInfo::captured_at`, and holding the target is what pays most.
    pub end_on_success: bool,
    /// Spin, drift, unknown masses, a wrong model, noisy and late sensing
    /// (`task::perturbation`); all off by default.
    pub perturbations: super::perturbation::Perturbations,
    /// How the scripted controller (the baseline, the residual base and the imitation
    /// teacher) picks its route to the pre-grasp pose.
    pub scripted: super::scripted_config::ScriptedConfig,
    /// Range of the robot's base joint, ±degrees (default 180, the arm as built; see
    /// `SceneOptions::base_range_deg`). Every simulation of the task, the controllers' model
    /// and the scenario draws' reach checks have it.
    pub base_range_deg: f64,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            control_period_s: 0.05,
            time_limit_s: 40.0,
            reward: RewardConfig::default(),
            stage: StageConfig::default(),
            success: SuccessConfig::default(),
            capture_range: CaptureRange::default(),
            action: super::action::ActionConfig::default(),
            approach_only: false,
            end_on_success: true,
            perturbations: Default::default(),
            scripted: Default::default(),
            base_range_deg: crate::robot::BASE_RANGE_DEG,
        }
    }
}

impl TaskConfig {
    /// Physics steps per control step.
    pub fn substeps(&self) -> usize {
        (self.control_period_s / crate::scene::TIMESTEP)
            .round()
            .max(1.0) as usize
    }

    /// Control steps per episode before truncation.
    pub fn max_steps(&self) -> usize {
        (self.time_limit_s / self.control_period_s).round() as usize
    }
}
