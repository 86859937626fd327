//! Inverse kinematics of the `grasp_center` site by damped least squares on MuJoCo's site
//! Jacobian. Used to place the arm for named scenarios and to check that grasps are reachable.

use crate::Result;
use crate::physics::{N_ARM, NJ, Physics};
use crate::pose::Pose;
use nalgebra::{DMatrix, DVector, Vector3};

/// Settings of the solver.
#[derive(Debug, Clone, Copy)]
pub struct IkOptions {
    pub max_iterations: usize,
    /// Damping λ of (J Jᵀ + λ² I)⁻¹.
    pub damping: f64,
    /// Converged when the position error is below this, m …
    pub position_tolerance: f64,
    /// … and the orientation error below this, rad (ignored for position-only solves).
    pub orientation_tolerance: f64,
    /// Largest joint change per iteration, rad.
    pub max_step: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            damping: 0.05,
            position_tolerance: 1e-3,
            orientation_tolerance: 1e-2,
            max_step: 0.2,
        }
    }
}

/// The outcome of a solve.
#[derive(Debug, Clone)]
pub struct IkSolution {
    /// Arm joint angles, rad.
    pub arm: [f64; N_ARM],
    pub position_error: f64,
    pub orientation_error: f64,
    pub converged: bool,
    pub iterations: usize,
}

/// Solves for arm angles that bring `grasp_center` to `goal` (orientation too unless
/// `position_only`), starting from the physics' current arm angles, within joint ranges.
/// Leaves the physics at the solution (fingers untouched).
pub fn solve(
    physics: &mut Physics,
    goal: &Pose,
    position_only: bool,
    options: &IkOptions,
) -> Result<IkSolution> {
    let ranges = physics.options().arm_ranges();
    let mut q = physics.joint_positions();
    let mut solution = IkSolution {
        arm: [0.0; N_ARM],
        position_error: f64::INFINITY,
        orientation_error: f64::INFINITY,
        converged: false,
        iterations: 0,
    };
    // Stuck in a local minimum (or at a joint limit) when the error has not improved by
    // STALL_IMPROVEMENT over STALL_WINDOW iterations: stop early, the restarts do the rest.
    const STALL_WINDOW: usize = 40;
    const STALL_IMPROVEMENT: f64 = 1e-3;
    let mut best_error = f64::INFINITY;
    let mut best_at = 0;
    for iteration in 0..options.max_iterations {
        physics.reset_robot(&q);
        physics.forward();
        let current = physics.grasp_center_pose();
        let e_pos = goal.position - current.position;
        let e_rot = (goal.rotation * current.rotation.inverse()).scaled_axis();
        solution.position_error = e_pos.norm();
        solution.orientation_error = e_rot.norm();
        solution.iterations = iteration;
        let done = solution.position_error < options.position_tolerance
            && (position_only || solution.orientation_error < options.orientation_tolerance);
        if done {
            solution.converged = true;
            break;
        }
        let error = solution.position_error
            + if position_only {
                0.0
            } else {
                0.5 * solution.orientation_error
            };
        if error < best_error - STALL_IMPROVEMENT {
            best_error = error;
            best_at = iteration;
        } else if iteration - best_at > STALL_WINDOW {
            break;
        }
        let (jacp, jacr) = physics.grasp_center_jacobian();
        let arm_cols = |m: &DMatrix<f64>| m.columns(0, N_ARM).into_owned();
        let (j, e) = if position_only {
            (
                arm_cols(&jacp),
                DVector::from_column_slice(e_pos.as_slice()),
            )
        } else {
            let mut j = DMatrix::zeros(6, N_ARM);
            j.rows_mut(0, 3).copy_from(&arm_cols(&jacp));
            j.rows_mut(3, 3).copy_from(&arm_cols(&jacr));
            let mut e = DVector::zeros(6);
            e.rows_mut(0, 3).copy_from(&e_pos);
            e.rows_mut(3, 3).copy_from(&e_rot);
            (j, e)
        };
        let jjt =
            &j * j.transpose() + DMatrix::identity(j.nrows(), j.nrows()) * options.damping.powi(2);
        let Some(inverse) = jjt.try_inverse() else {
            break;
        };
        let mut dq = j.transpose() * inverse * e;
        let largest = dq.abs().max();
        if largest > options.max_step {
            dq *= options.max_step / largest;
        }
        for k in 0..N_ARM {
            q[k] = (q[k] + dq[k]).clamp(ranges[k][0], ranges[k][1]);
        }
    }
    physics.reset_robot(&q);
    physics.forward();
    solution.arm.copy_from_slice(&q[..N_ARM]);
    Ok(solution)
}

/// Like [`solve`], from several starting configurations: the present one, then the ready
/// configuration with the base joint turned towards the goal and in steps of 60° around it.
/// Returns the first converged solution, else the best one found.
pub fn solve_with_restarts(
    physics: &mut Physics,
    goal: &Pose,
    position_only: bool,
    options: &IkOptions,
) -> Result<IkSolution> {
    let present = physics.joint_positions();
    let toward = goal.position.y.atan2(goal.position.x);
    let mut seeds = vec![present];
    for k in 0..6 {
        let mut q = crate::physics::ready_configuration();
        let angle = toward + k as f64 * std::f64::consts::FRAC_PI_3;
        q[0] =
            (angle + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        seeds.push(q);
    }
    let mut best: Option<IkSolution> = None;
    for seed in seeds {
        physics.reset_robot(&seed);
        let solution = solve(physics, goal, position_only, options)?;
        if solution.converged {
            return Ok(solution);
        }
        let score = |s: &IkSolution| s.position_error + 0.5 * s.orientation_error;
        if best.as_ref().is_none_or(|b| score(&solution) < score(b)) {
            best = Some(solution);
        }
    }
    let best = best.ok_or_else(|| crate::SimError::Config("no IK seeds".into()))?;
    physics.reset_robot(&with_open_hand(&best.arm));
    physics.forward();
    Ok(best)
}

/// A full joint vector: the given arm angles and the open hand.
pub fn with_open_hand(arm: &[f64; N_ARM]) -> [f64; NJ] {
    let mut q = crate::physics::ready_configuration();
    q[..N_ARM].copy_from_slice(arm);
    q
}

/// Position error of the grasp centre against a point, m.
pub fn distance_to(physics: &Physics, point: &Vector3<f64>) -> f64 {
    (physics.grasp_center_pose().position - point).norm()
}
