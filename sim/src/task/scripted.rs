//! A classical controller for the capture task: resolved-rate motion of the grasp centre to a
//! pre-grasp point and then to g along the approach axis, turned into torques by computed-torque
//! control with the exposed dynamic model (τ = M(q)·K_v(q̇_des − q̇) + C(q, q̇)q̇), then closing
//! the fingers at full torque once the environment reports the enclose stage.
//!
//! It proves the task solvable before any learning, gives the RL policy a baseline, and its
//! success rate per target is reported by `capture env rollout`/`capture evaluate`.

use super::env::{CaptureEnv, Stage};
use super::observation::ACT_DIM;
use crate::physics::N_ARM;
use crate::robot;
use nalgebra::{DMatrix, DVector, Vector3};

/// Gains and limits of the controller.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedController {
    /// Stand-off of the pre-grasp point behind P along the approach axis, m.
    pub pre_grasp_distance: f64,
    /// Position gain of the resolved-rate law, 1/s.
    pub k_position: f64,
    /// Orientation gain, 1/s.
    pub k_orientation: f64,
    /// Largest grasp-centre speed, m/s.
    pub max_speed: f64,
    /// Largest arm joint speed, rad/s (the paper stays under 0.15 rad/s).
    pub max_joint_speed: f64,
    /// Joint velocity gain of the computed-torque law, 1/s.
    pub k_velocity: f64,
    /// Damping of the pseudo-inverse.
    pub damping: f64,
    /// Pre-grasp reached when closer than this, m.
    pub pre_grasp_tolerance: f64,
}

impl Default for ScriptedController {
    fn default() -> Self {
        Self {
            pre_grasp_distance: 0.5,
            k_position: 0.8,
            k_orientation: 0.8,
            max_speed: 0.25,
            max_joint_speed: 0.15,
            k_velocity: 8.0,
            damping: 0.05,
            pre_grasp_tolerance: 0.05,
        }
    }
}

/// The controller's memory across steps.
#[derive(Debug, Clone, Default)]
pub struct ScriptedState {
    reached_pre_grasp: bool,
    /// Arm angles at the pre-grasp pose, chosen so that the joint-space path from the start
    /// is free of the target; `None` until planned (or when no free path was found).
    pre_grasp_arm: Option<[f64; N_ARM]>,
    planned: bool,
}

/// Samples checked along a joint-space path.
const PATH_SAMPLES: usize = 24;

/// Finds arm angles at the pre-grasp pose whose straight joint-space path from the present
/// angles does not touch the target, trying several IK starting points.
fn plan_pre_grasp(env: &CaptureEnv, pre_grasp: &crate::pose::Pose) -> Option<[f64; N_ARM]> {
    let physics = env.physics()?;
    let mut planner = crate::physics::Physics::new(physics.options()).ok()?;
    let target = physics.target_pose();
    let start = physics.joint_positions();
    let mut seeds = vec![start, crate::physics::ready_configuration()];
    for k in 0..6 {
        let mut q = crate::physics::ready_configuration();
        q[0] = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 3.0;
        seeds.push(q);
    }
    for seed in seeds {
        planner.set_target_pose(&crate::pose::Pose::new(Vector3::new(50.0, 50.0, 50.0), target.rotation));
        planner.reset_robot(&seed);
        let solution = crate::ik::solve(&mut planner, pre_grasp, false, &crate::ik::IkOptions::default()).ok()?;
        if !solution.converged {
            continue;
        }
        planner.set_target_pose(&target);
        let free = (0..=PATH_SAMPLES).all(|i| {
            let s = i as f64 / PATH_SAMPLES as f64;
            let mut q = start;
            for k in 0..N_ARM {
                q[k] = start[k] + s * (solution.arm[k] - start[k]);
            }
            planner.reset_robot(&q);
            planner.forward();
            planner.target_contacts().points == 0
        });
        if free {
            return Some(solution.arm);
        }
    }
    None
}

impl ScriptedController {
    /// The action for the environment's present state.
    pub fn act(&self, env: &CaptureEnv, state: &mut ScriptedState) -> [f32; ACT_DIM] {
        let mut action = [0.0f32; ACT_DIM];
        let (Some(physics), Some(goal), Some(stage)) = (env.physics(), env.planned_pose(), env.stage()) else {
            return action;
        };
        let limits = robot::torque_limits();
        let ee = physics.grasp_center_pose();
        let approach_axis = goal.rotation * Vector3::z();
        let pre_grasp = goal.position - approach_axis * self.pre_grasp_distance;
        if !state.reached_pre_grasp && (ee.position - pre_grasp).norm() < self.pre_grasp_tolerance {
            state.reached_pre_grasp = true;
        }
        let waypoint = if state.reached_pre_grasp { goal.position } else { pre_grasp };
        let enclosing = stage == Stage::Enclose;
        if !state.planned {
            state.planned = true;
            let pre_grasp_pose = crate::pose::Pose::new(pre_grasp, goal.rotation);
            state.pre_grasp_arm = plan_pre_grasp(env, &pre_grasp_pose);
        }
        let q = physics.joint_positions();

        // Desired grasp-centre twist.
        let mut v = (waypoint - ee.position) * self.k_position;
        if enclosing {
            v = (goal.position - ee.position) * self.k_position;
        }
        if v.norm() > self.max_speed {
            v *= self.max_speed / v.norm();
        }
        let w = (goal.rotation * ee.rotation.inverse()).scaled_axis() * self.k_orientation;
        let (jacp, jacr) = physics.grasp_center_jacobian();
        let mut j = DMatrix::zeros(6, N_ARM);
        j.rows_mut(0, 3).copy_from(&jacp.columns(0, N_ARM));
        j.rows_mut(3, 3).copy_from(&jacr.columns(0, N_ARM));
        let mut twist = DVector::zeros(6);
        twist.rows_mut(0, 3).copy_from(&v);
        twist.rows_mut(3, 3).copy_from(&w);
        let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * self.damping.powi(2);
        let mut qdot_des = match jjt.try_inverse() {
            Some(inverse) => j.transpose() * inverse * twist,
            None => DVector::zeros(N_ARM),
        };
        if let (false, Some(target_arm)) = (state.reached_pre_grasp, state.pre_grasp_arm) {
            // Phase 1: straight joint-space motion to the planned pre-grasp angles.
            for k in 0..N_ARM {
                qdot_des[k] = self.k_position * (target_arm[k] - q[k]);
            }
        }
        let largest = qdot_des.abs().max();
        if largest > self.max_joint_speed {
            qdot_des *= self.max_joint_speed / largest;
        }

        // Computed torque on the arm, with the fingers held open or closing.
        let qdot = DVector::from_column_slice(&physics.joint_velocities());
        let m = physics.mass_matrix();
        let bias = physics.bias_forces();
        let passive = physics.passive_forces();
        let mut qacc = DVector::zeros(crate::physics::NJ);
        for k in 0..N_ARM {
            qacc[k] = self.k_velocity * (qdot_des[k] - qdot[k]);
        }
        for i in 0..4 {
            let (a, b) = (N_ARM + 2 * i, N_ARM + 2 * i + 1);
            if !enclosing {
                // Hold the hand open.
                qacc[a] = 20.0 * (robot::OPEN_FINGER[0] - q[a]) - 8.0 * qdot[a];
                qacc[b] = 20.0 * (robot::OPEN_FINGER[1] - q[b]) - 8.0 * qdot[b];
            }
        }
        let tau = m * qacc + bias - passive;
        for k in 0..ACT_DIM {
            action[k] = (tau[k] / limits[k]).clamp(-1.0, 1.0) as f32;
        }
        if enclosing {
            for i in 0..4 {
                action[N_ARM + 2 * i] = -1.0;
                action[N_ARM + 2 * i + 1] = 1.0;
            }
        }
        action
    }
}
