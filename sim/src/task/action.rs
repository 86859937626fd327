//! What the policy's 14 numbers mean: the arm part of the action space.
//!
//! The motors are torque motors in every mode (§2.1); the modes differ in what the policy
//! commands and what turns that into the six arm torques each control step:
//!
//! - [`ArmAction::Torque`]: a[0..6] are normalised arm torques (the paper's literal
//!   end-to-end torque control, §4.2);
//! - [`ArmAction::JointVelocity`]: a[0..6] are desired arm joint speeds, a·`max_joint_speed`,
//!   tracked by computed torque with the exposed dynamic model,
//!   τ = M(q)·k_v(q̇_des − q̇) + C(q, q̇)q̇;
//! - [`ArmAction::GraspTwist`]: a[0..3] and a[3..6] are the desired linear and angular
//!   velocity of the grasp centre in the world frame, mapped to joint speeds by the damped
//!   pseudo-inverse of its Jacobian, q̇_des = Jᵀ(JJᵀ + λ²I)⁻¹[v; ω], scaled down as a whole
//!   so that no joint exceeds `max_joint_speed`, then tracked as above. This is the scripted
//!   controller's resolved-rate law with the policy choosing the twist.
//!
//! In both velocity modes `rest_slope` c shapes the map: an entry a asks for
//! s(a) = c·a + (1 − c)·a³ of its largest speed. c = 1 (the default) is linear; a smaller c
//! keeps the full range (s(±1) = ±1) and makes commands near rest 1/c times finer: in the
//! final approach the teacher's commands are a few percent of the largest speed in the wide
//! twist limits. c = 0 is the pure cube, whose inverse has an infinite slope at rest. Cloning
//! the teacher under c = 0 or 0.1 did not capture more than under the linear map: the network
//! fits the stretched labels worse (docs/training/README.md, "Session 21").
//!
//! a[6..14] are always normalised finger torques (replaced by the open-hand hold during the
//! approach when `StageConfig::hold_fingers_open_in_approach`). With zero action the arm
//! holds still in the two velocity modes and drifts at its present speed in torque mode.
//!
//! With `residual_scale` k > 0 the policy's action is a residual on the scripted controller
//! (residual reinforcement learning, Johannink et al. 2019; Silver et al. 2018): the
//! environment applies clamp(a_scripted + k·a, −1, 1), where a_scripted is what
//! [`super::scripted::ScriptedController`] commands in the same mode, so a zero action is the
//! scripted controller and the policy learns corrections to it.
//!
//! [`ResidualBound`] says how large the arm part of that correction may be. `Absolute` is
//! k·a as above. `Relative` scales it by the base's own arm command, k·m·a with
//! m = max(‖a_scripted[0..6]‖∞, [`RELATIVE_FLOOR`]): the correction then bends and slows the
//! base's motion but cannot stop it, since for k < 1/√6 the applied arm command keeps a
//! positive component along the base's, ⟨a, a_scripted⟩ ≥ (1 − k√6)·m·‖a_scripted‖ > 0
//! wherever the base moves faster than the floor. With an absolute bound a correction of
//! k opposite a base command slower than k cancels it: the policy can hold the hand still
//! just outside the 8 cm switch to enclosing, where the base slows down.

use super::observation::ACT_DIM;
use crate::physics::{N_ARM, NJ, Physics};
use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

/// What a[0..6] command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmAction {
    Torque,
    JointVelocity,
    GraspTwist,
}

impl std::str::FromStr for ArmAction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "torque" => Ok(Self::Torque),
            "joint-velocity" | "joint_velocity" => Ok(Self::JointVelocity),
            "grasp-twist" | "grasp_twist" => Ok(Self::GraspTwist),
            other => Err(format!(
                "unknown arm action `{other}`: use torque, joint-velocity or grasp-twist"
            )),
        }
    }
}

/// How large the arm part of a residual correction may be (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualBound {
    /// k·a: at most k, whatever the base commands.
    #[default]
    Absolute,
    /// k·m·a with m the base's largest arm entry (at least [`RELATIVE_FLOOR`]).
    Relative,
}

impl std::str::FromStr for ResidualBound {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "absolute" => Ok(Self::Absolute),
            "relative" => Ok(Self::Relative),
            other => Err(format!(
                "unknown residual bound `{other}`: use absolute or relative"
            )),
        }
    }
}

/// The least m of a relative residual bound: where the base's arm command is smaller (it holds
/// the arm still), the correction may still be k·`RELATIVE_FLOOR`·a.
pub const RELATIVE_FLOOR: f32 = 0.1;

/// The action space and the gains of its velocity modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActionConfig {
    /// What a[0..6] command.
    pub arm: ArmAction,
    /// Largest commanded arm joint speed, rad/s (the paper's captures stay under 0.15 rad/s).
    pub max_joint_speed: f64,
    /// Grasp-centre speed at |a| = 1 in `grasp_twist`, m/s.
    pub max_linear_speed: f64,
    /// Grasp-centre angular speed at |a| = 1 in `grasp_twist`, rad/s.
    pub max_angular_speed: f64,
    /// Joint-velocity gain of the computed-torque tracking, 1/s.
    pub k_velocity: f64,
    /// Damping λ of the Jacobian pseudo-inverse in `grasp_twist`.
    pub damping: f64,
    /// Slope c at rest of the velocity modes' map, in [0, 1]: an entry a asks for
    /// c·a + (1 − c)·a³ of its largest speed (module docs). 1 is linear.
    pub rest_slope: f64,
    /// Weight k of the policy's action as a residual on the scripted controller's,
    /// clamp(a_scripted + k·a, −1, 1); 0 (the default) is no base: the policy acts alone.
    pub residual_scale: f64,
    /// How the arm part of the residual is bounded; the finger part is always k·a.
    pub residual_bound: ResidualBound,
}

impl Default for ActionConfig {
    fn default() -> Self {
        Self {
            arm: ArmAction::Torque,
            max_joint_speed: 0.15,
            max_linear_speed: 0.2,
            max_angular_speed: 0.4,
            k_velocity: 8.0,
            damping: 0.05,
            rest_slope: 1.0,
            residual_scale: 0.0,
            residual_bound: ResidualBound::Absolute,
        }
    }
}

impl ActionConfig {
    /// Whether the policy's action is a residual on the scripted controller.
    pub fn residual(&self) -> bool {
        self.residual_scale > 0.0
    }

    /// The action the environment applies in a residual space: clamp(base + k·policy, −1, 1),
    /// element by element, with the arm entries' k multiplied by m under
    /// [`ResidualBound::Relative`] (`policy` has `ACT_DIM` entries, checked by the caller).
    pub fn combine(&self, base: &[f32; ACT_DIM], policy: &[f32]) -> [f32; ACT_DIM] {
        let k = self.residual_scale as f32;
        let arm_k = match self.residual_bound {
            ResidualBound::Absolute => k,
            ResidualBound::Relative => {
                let m = base[..N_ARM].iter().fold(0.0f32, |m, b| m.max(b.abs()));
                k * m.max(RELATIVE_FLOOR)
            }
        };
        std::array::from_fn(|i| {
            let k = if i < N_ARM { arm_k } else { k };
            (base[i] + k * policy[i].clamp(-1.0, 1.0)).clamp(-1.0, 1.0)
        })
    }

    /// The share of its largest speed that a velocity-mode entry `a` in [−1, 1] asks for,
    /// s(a) = c·a + (1 − c)·a³.
    pub fn shape(&self, a: f64) -> f64 {
        let c = self.rest_slope;
        c * a + (1.0 - c) * a * a * a
    }

    /// The entry that asks for the share `s` in [−1, 1] of its largest speed: the inverse of
    /// [`Self::shape`], the one real root of (1 − c)·a³ + c·a − s = 0 (Cardano's formula; s(a)
    /// rises monotonically for c in [0, 1]).
    pub fn unshape(&self, s: f64) -> f64 {
        let c = self.rest_slope;
        if c >= 1.0 {
            return s;
        }
        // a³ + p·a + q = 0 with p = c/(1 − c) ≥ 0, q = −s/(1 − c).
        let (p, q) = (c / (1.0 - c), -s / (1.0 - c));
        let root = (q * q / 4.0 + p * p * p / 27.0).sqrt();
        (-q / 2.0 + root).cbrt() + (-q / 2.0 - root).cbrt()
    }

    /// Checks the gains: every one positive and finite, the residual scale finite and ≥ 0.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.residual_scale.is_finite() && self.residual_scale >= 0.0) {
            return Err(format!(
                "action.residual_scale must be finite and at least 0, got {}",
                self.residual_scale
            ));
        }
        if !(self.rest_slope.is_finite() && (0.0..=1.0).contains(&self.rest_slope)) {
            return Err(format!(
                "action.rest_slope must be in [0, 1], got {}",
                self.rest_slope
            ));
        }
        let values = [
            ("max_joint_speed", self.max_joint_speed),
            ("max_linear_speed", self.max_linear_speed),
            ("max_angular_speed", self.max_angular_speed),
            ("k_velocity", self.k_velocity),
            ("damping", self.damping),
        ];
        for (name, value) in values {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "action.{name} must be positive and finite, got {value}"
                ));
            }
        }
        Ok(())
    }
}

/// The grasp centre's 6×6 Jacobian over the arm joints: linear rows, then angular rows.
pub fn arm_jacobian(physics: &Physics) -> DMatrix<f64> {
    let (jacp, jacr) = physics.grasp_center_jacobian();
    let mut j = DMatrix::zeros(6, N_ARM);
    j.rows_mut(0, 3).copy_from(&jacp.columns(0, N_ARM));
    j.rows_mut(3, 3).copy_from(&jacr.columns(0, N_ARM));
    j
}

/// Resolved rate: the arm joint speeds q̇ = Jᵀ(JJᵀ + λ²I)⁻¹[v; ω] (damped pseudo-inverse) for
/// the grasp-centre twist (`linear`, `angular`); zero where JJᵀ + λ²I is singular.
pub fn resolve_twist(
    jacobian: &DMatrix<f64>,
    linear: &Vector3<f64>,
    angular: &Vector3<f64>,
    damping: f64,
) -> DVector<f64> {
    let mut twist = DVector::zeros(6);
    twist.rows_mut(0, 3).copy_from(linear);
    twist.rows_mut(3, 3).copy_from(angular);
    let jjt = jacobian * jacobian.transpose() + DMatrix::identity(6, 6) * damping.powi(2);
    match jjt.try_inverse() {
        Some(inverse) => jacobian.transpose() * inverse * twist,
        None => DVector::zeros(N_ARM),
    }
}

/// Scales `qdot` down as a whole so that no joint exceeds `max_joint_speed`.
pub fn cap_joint_speeds(qdot: &mut DVector<f64>, max_joint_speed: f64) {
    let largest = qdot.abs().max();
    if largest > max_joint_speed {
        *qdot *= max_joint_speed / largest;
    }
}

/// Gains of the open-hand hold (desired finger acceleration k(θ_open − θ) − d·θ̇), in 1/s²
/// and 1/s.
const OPEN_HOLD_STIFFNESS: f64 = 20.0;
const OPEN_HOLD_DAMPING: f64 = 8.0;

/// Desired finger accelerations that hold the hand open ([`crate::robot::OPEN_FINGER`]),
/// k(θ_open − θ) − d·θ̇; the environment's hold during the approach and the scripted
/// controller's use it.
pub fn open_hand_qacc(physics: &Physics) -> [f64; NJ - N_ARM] {
    let q = physics.joint_positions();
    let qdot = physics.joint_velocities();
    std::array::from_fn(|i| {
        let k = N_ARM + i;
        let open = crate::robot::OPEN_FINGER[i % 2];
        OPEN_HOLD_STIFFNESS * (open - q[k]) - OPEN_HOLD_DAMPING * qdot[k]
    })
}

/// The six arm torques for arm joint speeds `qdot_des`: computed torque
/// τ = [M(q)·q̈_des + C(q, q̇)q̇ − τ_passive]_arm with q̈_des = k_v(q̇_des − q̇) on the arm and
/// `finger_qacc` on the fingers, within the torque limits.
pub fn track_joint_speeds(
    physics: &Physics,
    qdot_des: &DVector<f64>,
    finger_qacc: &[f64; NJ - N_ARM],
    k_velocity: f64,
    limits: &[f64],
) -> [f64; NJ] {
    let qdot = physics.joint_velocities();
    let mut qacc = DVector::zeros(NJ);
    for k in 0..N_ARM {
        qacc[k] = k_velocity * (qdot_des[k] - qdot[k]);
    }
    for k in N_ARM..NJ {
        qacc[k] = finger_qacc[k - N_ARM];
    }
    let tau = physics.mass_matrix() * qacc + physics.bias_forces() - physics.passive_forces();
    std::array::from_fn(|k| tau[k].clamp(-limits[k], limits[k]))
}

/// Arm joint speeds a velocity mode asks for (`None` in torque mode).
pub fn desired_joint_speeds(
    config: &ActionConfig,
    physics: &Physics,
    action: &[f32],
) -> Option<DVector<f64>> {
    let a = |k: usize| config.shape(f64::from(action[k].clamp(-1.0, 1.0)));
    match config.arm {
        ArmAction::Torque => None,
        ArmAction::JointVelocity => Some(DVector::from_fn(N_ARM, |k, _| {
            a(k) * config.max_joint_speed
        })),
        ArmAction::GraspTwist => {
            let linear = Vector3::new(a(0), a(1), a(2)) * config.max_linear_speed;
            let angular = Vector3::new(a(3), a(4), a(5)) * config.max_angular_speed;
            let mut qdot = resolve_twist(&arm_jacobian(physics), &linear, &angular, config.damping);
            cap_joint_speeds(&mut qdot, config.max_joint_speed);
            Some(qdot)
        }
    }
}

/// The normalised arm action of `config.arm` that asks for the arm joint speeds `qdot_des`
/// (the scripted controller uses it to act in any mode), with `jacobian` from
/// [`arm_jacobian`]; `None` in torque mode.
pub fn action_for_joint_speeds(
    config: &ActionConfig,
    jacobian: &DMatrix<f64>,
    qdot_des: &DVector<f64>,
) -> Option<[f32; N_ARM]> {
    match config.arm {
        ArmAction::Torque => None,
        ArmAction::JointVelocity => Some(std::array::from_fn(|k| {
            config.unshape((qdot_des[k] / config.max_joint_speed).clamp(-1.0, 1.0)) as f32
        })),
        ArmAction::GraspTwist => {
            let twist = jacobian * qdot_des;
            Some(std::array::from_fn(|k| {
                let scale = if k < 3 {
                    config.max_linear_speed
                } else {
                    config.max_angular_speed
                };
                config.unshape((twist[k] / scale).clamp(-1.0, 1.0)) as f32
            }))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(bound: ResidualBound) -> ActionConfig {
        ActionConfig {
            arm: ArmAction::JointVelocity,
            residual_scale: 0.2,
            residual_bound: bound,
            ..ActionConfig::default()
        }
    }

    fn arm_dot(a: &[f32], b: &[f32]) -> f32 {
        a[..N_ARM].iter().zip(&b[..N_ARM]).map(|(x, y)| x * y).sum()
    }

    /// The worst correction for a base command: every arm entry pushed against the base's sign.
    fn against(base: &[f32; ACT_DIM]) -> [f32; ACT_DIM] {
        std::array::from_fn(|i| if i < N_ARM { -base[i].signum() } else { 1.0 })
    }

    #[test]
    fn an_absolute_residual_can_cancel_a_slow_base() {
        let mut base = [0.0f32; ACT_DIM];
        base[..N_ARM].copy_from_slice(&[0.2, -0.2, 0.1, 0.0, 0.05, -0.15]);
        let applied = config(ResidualBound::Absolute).combine(&base, &against(&base));
        assert!(arm_dot(&applied, &base) <= 0.0, "{applied:?}");
        assert!(applied[..2].iter().all(|a| a.abs() < 1e-6), "{applied:?}");
    }

    #[test]
    fn a_relative_residual_keeps_the_base_moving() {
        let k = 0.2f32;
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for case in 0..2000 {
            let speed = [1.0f32, 0.5, 0.1, 0.02][case % 4];
            let base: [f32; ACT_DIM] = std::array::from_fn(|_| speed * uniform());
            let policy: Vec<f32> = if case % 2 == 0 {
                (0..ACT_DIM).map(|_| 3.0 * uniform()).collect()
            } else {
                against(&base).to_vec()
            };
            let applied = config(ResidualBound::Relative).combine(&base, &policy);
            let m = base[..N_ARM].iter().fold(0.0f32, |m, b| m.max(b.abs()));
            let norm = arm_dot(&base, &base).sqrt();
            for i in 0..ACT_DIM {
                let bound = if i < N_ARM {
                    k * m.max(RELATIVE_FLOOR)
                } else {
                    k
                };
                let unclamped = base[i] + bound * policy[i].clamp(-1.0, 1.0);
                assert!(
                    (applied[i] - unclamped.clamp(-1.0, 1.0)).abs() < 1e-6,
                    "case {case}, entry {i}: {applied:?}"
                );
            }
            if m >= RELATIVE_FLOOR {
                let least = (1.0 - k * 6f32.sqrt()) * m * norm;
                assert!(
                    arm_dot(&applied, &base) >= least - 1e-5,
                    "case {case}: {applied:?} against {base:?}"
                );
            }
        }
    }

    #[test]
    fn residual_bounds_parse_and_default_to_absolute() {
        assert_eq!("relative".parse(), Ok(ResidualBound::Relative));
        assert_eq!("absolute".parse(), Ok(ResidualBound::Absolute));
        assert!("sideways".parse::<ResidualBound>().is_err());
        assert_eq!(
            ActionConfig::default().residual_bound,
            ResidualBound::Absolute
        );
        let parsed: ActionConfig =
            serde_json::from_str(r#"{"residual_bound": "relative"}"#).expect("json");
        assert_eq!(parsed.residual_bound, ResidualBound::Relative);
    }
}
