//! A classical controller for the capture task: resolved-rate motion of the grasp centre to a
//! pre-grasp point and then to g along the approach axis, turned into torques by computed-torque
//! control with the exposed dynamic model (τ = M(q)·K_v(q̇_des − q̇) + C(q, q̇)q̇), then closing
//! the fingers at full torque once the environment reports the enclose stage.
//!
//! It proves the task solvable before any learning, gives the RL policy a baseline, and its
//! success rate per target is reported by `capture env rollout`/`capture evaluate`.

use super::action;
use super::env::{CaptureEnv, Stage};
use super::observation::ACT_DIM;
use crate::physics::{N_ARM, NJ};
use crate::robot;
use nalgebra::Vector3;

/// Gains and limits of the controller.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedController {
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
    /// Joint-space waypoints ending at the pre-grasp angles, chosen so that the piecewise
    /// straight path from the start is free of the target; empty when no free path was found.
    waypoints: Vec<[f64; N_ARM]>,
    planned: bool,
}

/// Samples checked along a joint-space path.
const PATH_SAMPLES: usize = 24;

/// Joint-space waypoints from the present angles to arm angles at the pre-grasp pose whose
/// piecewise straight path does not touch the target: directly, or through the arm raised
/// straight up (turning the base there), trying several IK starting points; failing that, the
/// straight path to the first solution.
fn plan_pre_grasp(env: &CaptureEnv, pre_grasp: &crate::pose::Pose) -> Vec<[f64; N_ARM]> {
    let Some(physics) = env.physics() else {
        return Vec::new();
    };
    let Ok(mut planner) = crate::physics::Physics::new(physics.options()) else {
        return Vec::new();
    };
    let target = physics.target_pose();
    let start_full = physics.joint_positions();
    let start: [f64; N_ARM] = std::array::from_fn(|k| start_full[k]);
    let mut seeds = vec![start_full, crate::physics::ready_configuration()];
    for k in 0..6 {
        let mut q = crate::physics::ready_configuration();
        q[0] = -std::f64::consts::PI + k as f64 * std::f64::consts::PI / 3.0;
        seeds.push(q);
    }
    let mut free_segment = |from: &[f64; N_ARM], to: &[f64; N_ARM]| {
        planner.set_target_pose(&target);
        (0..=PATH_SAMPLES).all(|i| {
            let s = i as f64 / PATH_SAMPLES as f64;
            let arm: [f64; N_ARM] = std::array::from_fn(|k| from[k] + s * (to[k] - from[k]));
            planner.reset_robot(&crate::ik::with_open_hand(&arm));
            planner.forward();
            planner.target_contacts().points == 0
        })
    };
    let mut solutions = Vec::new();
    let Ok(mut solver) = crate::physics::Physics::new(physics.options()) else {
        return Vec::new();
    };
    solver.set_target_pose(&crate::pose::Pose::new(
        Vector3::new(50.0, 50.0, 50.0),
        target.rotation,
    ));
    for seed in seeds {
        solver.reset_robot(&seed);
        match crate::ik::solve(
            &mut solver,
            pre_grasp,
            false,
            &crate::ik::IkOptions::default(),
        ) {
            Ok(solution) if solution.converged => solutions.push(solution.arm),
            _ => {}
        }
    }
    tracing::debug!(
        ik_solutions = solutions.len(),
        "pre-grasp inverse kinematics"
    );
    for pre in &solutions {
        if free_segment(&start, pre) {
            return vec![*pre];
        }
    }
    for pre in &solutions {
        let up_here: [f64; N_ARM] = [start[0], 0.0, 0.0, 0.0, 0.0, 0.0];
        let up_there: [f64; N_ARM] = [pre[0], 0.0, 0.0, 0.0, 0.0, 0.0];
        if free_segment(&start, &up_here)
            && free_segment(&up_here, &up_there)
            && free_segment(&up_there, pre)
        {
            return vec![up_here, up_there, *pre];
        }
    }
    // No free path found: go straight and accept the risk of touching the target.
    solutions.first().map(|pre| vec![*pre]).unwrap_or_default()
}

/// A waypoint counts as reached when every arm joint is this close, rad.
const WAYPOINT_TOLERANCE: f64 = 0.02;

impl ScriptedController {
    /// The action for the environment's present state. Where the environment's action space is
    /// a residual on this controller (`ActionConfig::residual_scale`), the environment adds
    /// this controller's command itself, so the action is zero.
    pub fn act(&self, env: &CaptureEnv, state: &mut ScriptedState) -> [f32; ACT_DIM] {
        if env.config().action.residual() {
            return [0.0; ACT_DIM];
        }
        self.command(env, state)
    }

    /// What the controller commands in the environment's action space (the base of a
    /// residual action space).
    pub fn command(&self, env: &CaptureEnv, state: &mut ScriptedState) -> [f32; ACT_DIM] {
        let mut action = [0.0f32; ACT_DIM];
        let (Some(physics), Some(goal), Some(stage)) =
            (env.physics(), env.planned_pose(), env.stage())
        else {
            return action;
        };
        let limits = robot::torque_limits();
        let ee = physics.grasp_center_pose();
        let pre_grasp = crate::targets::GraspRegion::pre_grasp_pose(&goal).position;
        if !state.reached_pre_grasp && (ee.position - pre_grasp).norm() < self.pre_grasp_tolerance {
            state.reached_pre_grasp = true;
        }
        let waypoint = if state.reached_pre_grasp {
            goal.position
        } else {
            pre_grasp
        };
        let enclosing = stage == Stage::Enclose;
        if !state.planned {
            state.planned = true;
            let pre_grasp_pose = crate::pose::Pose::new(pre_grasp, goal.rotation);
            state.waypoints = plan_pre_grasp(env, &pre_grasp_pose);
            tracing::debug!(waypoints = state.waypoints.len(), "scripted pre-grasp plan");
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
        let j = action::arm_jacobian(physics);
        let mut qdot_des = action::resolve_twist(&j, &v, &w, self.damping);
        while state.waypoints.len() > 1
            && (0..N_ARM).all(|k| (state.waypoints[0][k] - q[k]).abs() < WAYPOINT_TOLERANCE)
        {
            state.waypoints.remove(0);
        }
        if let (false, Some(waypoint)) = (state.reached_pre_grasp, state.waypoints.first()) {
            // Phase 1: piecewise straight joint-space motion to the planned pre-grasp angles.
            for k in 0..N_ARM {
                qdot_des[k] = self.k_position * (waypoint[k] - q[k]);
            }
        }
        action::cap_joint_speeds(&mut qdot_des, self.max_joint_speed);

        // Computed torque on the arm, with the fingers held open or closing.
        let finger_qacc = if enclosing {
            [0.0; NJ - N_ARM]
        } else {
            action::open_hand_qacc(physics)
        };
        let tau =
            action::track_joint_speeds(physics, &qdot_des, &finger_qacc, self.k_velocity, &limits);
        for k in 0..ACT_DIM {
            action[k] = (tau[k] / limits[k]) as f32;
        }
        // In a velocity action space the arm part asks for q̇_des itself; the environment
        // tracks it with the same computed-torque law.
        if let Some(arm) = action::action_for_joint_speeds(&env.config().action, &j, &qdot_des) {
            action[..N_ARM].copy_from_slice(&arm);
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
