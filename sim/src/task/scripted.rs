//! A classical controller for the capture task: resolved-rate motion of the grasp centre to a
//! pre-grasp point and then to g along the approach axis, turned into torques by computed-torque
//! control with the exposed dynamic model (τ = M(q)·K_v(q̇_des − q̇) + C(q, q̇)q̇), then closing
//! the fingers at full torque once the environment reports the enclose stage.
//!
//! It proves the task solvable before any learning, gives the RL policy a baseline, and its
//! success rate per target is reported by `capture env rollout`/`capture evaluate`.

use super::action;
use super::config::TaskConfig;
use super::detour::{ClearanceField, Curve, Detour, DetourOptions, smooth_detour};
use super::joint_path::{PathChecker, RrtOptions, duration, rrt_connect, smooth};
use super::observation::ACT_DIM;
pub use super::scripted_config::{
    DETOUR_BRANCHES, DetourOrder, FinalApproach, PATH_CLEARANCE, Route, ScriptedConfig,
};
use super::stage::Stage;
use crate::physics::{N_ARM, NJ, Physics};
use crate::pose::Pose;
use crate::robot;
use crate::targets::{GraspRegion, PRE_GRASP_DISTANCE};
use nalgebra::{DVector, Vector3};

/// What the controller reads of an environment: the task, the physics as it is sensed (the
/// belief, which a perturbed model or noisy sensing makes differ from the simulation), g as
/// last seen and the stage. [`CaptureEnv`](super::env::CaptureEnv) is one; the controller
/// reads nothing else of it.
pub trait ControllerView {
    /// The task's settings.
    fn config(&self) -> &TaskConfig;
    /// The physics as sensed (`None` before the first reset).
    fn belief(&self) -> Option<&Physics>;
    /// g as last seen (`None` before the first reset).
    fn planned_pose_seen(&self) -> Option<Pose>;
    /// The stage (`None` before the first reset).
    fn stage(&self) -> Option<Stage>;
}

/// Distance from P within which [`FinalApproach::Funnel`] replaces the route, m.
pub const FUNNEL_RADIUS: f64 = 0.45;
/// Slope c of the funnel, G = P − u·min(c·l, stand-off).
pub const FUNNEL_SLOPE: f64 = 3.0;

/// The funnel's goal for the grasp centre at `x`: the point on the approach axis of `goal`
/// (R's z axis, into the target) at min(c·l, `standoff`) before P, l the distance of `x` from
/// the axis.
pub fn funnel_goal(goal: &Pose, x: &Vector3<f64>, standoff: f64) -> Vector3<f64> {
    let u = goal.rotation * Vector3::z();
    super::reward::corridor_goal(x, &goal.position, &u, FUNNEL_SLOPE, standoff).0
}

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
    /// Gain back onto the planned joint-space segment, 1/s (0: head for the next waypoint
    /// from wherever the arm is).
    pub line_gain: f64,
    /// Whether a waypoint that is not the last also counts as reached once the arm has passed
    /// it along its segment, not only when every joint is within 0.02 rad of it.
    pub pass_waypoints: bool,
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
            line_gain: LINE_GAIN,
            pass_waypoints: false,
        }
    }
}

impl ScriptedController {
    /// The controller as a teacher of a policy that acts on its own (DAgger's labels): from
    /// a state off its planned segment it heads for the next waypoint from where the arm is,
    /// instead of back onto the segment at 4 /s, and a waypoint passed counts as reached. Its
    /// command is then a function of the state and of the plan alone: the segment's start and
    /// whether the arm came within 0.02 rad of a waypoint, which the state does not show, no
    /// longer matter, and a small error in the policy's guess of the plan changes the command
    /// by a small amount instead of saturating it.
    pub fn teacher() -> Self {
        Self {
            line_gain: 0.0,
            pass_waypoints: true,
            ..Self::default()
        }
    }
}

/// The controller's memory across steps.
#[derive(Debug, Clone, Default)]
pub struct ScriptedState {
    reached_pre_grasp: bool,
    /// Joint-space waypoints ending at the pre-grasp angles, chosen so that the piecewise
    /// straight path from the start keeps its clearance from the target (the straight path
    /// to the first IK solution when none was found; empty when the pre-grasp is out of reach).
    waypoints: Vec<[f64; N_ARM]>,
    planned: bool,
    /// Distance of the pre-grasp point behind P along the approach axis, m.
    standoff: f64,
    /// Where the present segment of the path began (the arm's angles when it was planned,
    /// then each waypoint as it is reached).
    segment_start: Option<[f64; N_ARM]>,
    /// [`Route::Detour`]'s bent route, tracked by pure pursuit.
    curve: Option<Curve>,
    /// g when the path was planned: a target that has since moved (spin, drift) is planned
    /// for again.
    planned_for: Option<Pose>,
}

/// How far g may move from where the path was planned for before the path is planned again,
/// m and rad (well above the observation noise of `task::perturbation`'s sensing level).
const REPLAN_DISTANCE: f64 = 0.05;
const REPLAN_ANGLE: f64 = 0.05;

/// Random shortcuts tried on each path the sampler finds.
const SMOOTHING_ATTEMPTS: usize = 200;

/// Stand-offs of the pre-grasp pose tried in turn, m: the first at which the arm reaches it.
const PRE_GRASP_FALLBACKS: [f64; 4] = [PRE_GRASP_DISTANCE, 0.2, 0.12, 0.06];

/// Joint-space waypoints from the present angles to arm angles at the pre-grasp pose whose
/// piecewise straight path keeps `ScriptedConfig::clearance` from the target, trying several IK
/// starting points: directly, through the arm raised straight up (turning the base there), or
/// along a shortcut RRT-Connect path; failing all three, the straight path to the first
/// solution.
fn plan_pre_grasp<E: ControllerView + ?Sized>(env: &E, goal: &Pose) -> Plan {
    let Some(physics) = env.belief() else {
        return Plan::default();
    };
    let target = physics.target_pose();
    let start_full = physics.joint_positions();
    let start: [f64; N_ARM] = std::array::from_fn(|k| start_full[k]);
    // A start already inside the clearance (the hand begins near the target) is checked
    // against the target itself, or no path would ever leave it.
    let clearance = env.config().scripted.clearance;
    let Ok(mut checker) = PathChecker::new(physics.options(), &target, clearance) else {
        return Plan::default();
    };
    if !checker.is_free(&start) {
        match PathChecker::new(physics.options(), &target, 0.0) {
            Ok(exact) => checker = exact,
            Err(_) => return Plan::default(),
        }
    }
    let Ok(mut solver) = crate::physics::Physics::new(physics.options()) else {
        return Plan::default();
    };
    solver.set_target_pose(&crate::pose::Pose::new(
        Vector3::new(50.0, 50.0, 50.0),
        target.rotation,
    ));
    if env.config().scripted.route == Route::Consistent
        && let Some(plan) = plan_consistent(&mut checker, &mut solver, &start, goal)
    {
        return plan;
    }
    let mut seeds = vec![start_full, crate::physics::ready_configuration()];
    for k in 0..IK_BASE_TURNS {
        for elbow in [1.0, -1.0] {
            let mut q = crate::physics::ready_configuration();
            q[0] = -std::f64::consts::PI + k as f64 * std::f64::consts::TAU / IK_BASE_TURNS as f64;
            q[1] *= elbow;
            q[2] *= elbow;
            seeds.push(q);
        }
    }
    // The stand-off shrinks where the full one is out of reach (the capture pose is in reach:
    // the scenario sampler checks that).
    let mut standoff = PRE_GRASP_DISTANCE;
    let mut solutions = Vec::new();
    for distance in PRE_GRASP_FALLBACKS {
        standoff = distance;
        let pre_grasp = GraspRegion::backed_off(goal, distance);
        for seed in &seeds {
            if let Some(arm) = solve_from(&mut solver, seed, &pre_grasp)
                && approach_line_reachable(&mut solver, &arm, goal, distance)
            {
                solutions.push(arm);
            }
        }
        if !solutions.is_empty() {
            break;
        }
    }
    tracing::debug!(
        ik_solutions = solutions.len(),
        standoff,
        "pre-grasp inverse kinematics"
    );
    let speed = ScriptedController::default().max_joint_speed;
    if env.config().scripted.route == Route::Detour
        && let Some(detour) = plan_detour(
            physics.options(),
            &target,
            &mut checker,
            &start,
            &solutions,
            &env.config().scripted,
        )
    {
        return Plan {
            standoff,
            waypoints: detour.waypoints,
            curve: Some(detour.curve),
        };
    }
    // The quickest free straight path, if there is one.
    let direct = solutions
        .iter()
        .filter(|pre| checker.segment_free(&start, pre))
        .map(|pre| (duration(&[start, *pre], speed), *pre))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    if let Some((time, pre)) = direct {
        tracing::debug!(
            path = "direct",
            duration_s = time,
            checks = checker.checks,
            "pre-grasp path"
        );
        return Plan {
            standoff,
            waypoints: vec![pre],
            curve: None,
        };
    }
    // Of the paths found, the quickest to run: through the raised arm, or along a shortcut
    // RRT-Connect path (the sampler's seed comes from the start, so a replayed episode plans
    // the same path).
    let mut best: Option<(f64, &'static str, Vec<[f64; N_ARM]>)> = None;
    let mut keep = |time: f64, kind: &'static str, path: Vec<[f64; N_ARM]>| {
        if best.as_ref().is_none_or(|(t, _, _)| time < *t) {
            best = Some((time, kind, path));
        }
    };
    for pre in &solutions {
        if let Some(path) = raised_route(&mut checker, &start, pre) {
            keep(duration(&path, speed), "raised", path);
        }
    }
    let seed = rrt_seed(&start);
    for (k, pre) in solutions.iter().enumerate() {
        let options = RrtOptions {
            seed: seed ^ k as u64,
            ..RrtOptions::default()
        };
        if let Some(path) = rrt_connect(&mut checker, &start, pre, &options) {
            let path = smooth(&mut checker, &path, SMOOTHING_ATTEMPTS, options.seed);
            keep(duration(&path, speed), "rrt", path);
        }
    }
    if let Some((time, kind, path)) = best {
        tracing::debug!(
            path = kind,
            waypoints = path.len() - 1,
            duration_s = time,
            checks = checker.checks,
            "pre-grasp path"
        );
        return Plan {
            standoff,
            waypoints: path[1..].to_vec(),
            curve: None,
        };
    }
    // No free path found: go straight and accept the risk of touching the target.
    tracing::debug!(path = "blocked", checks = checker.checks, "pre-grasp path");
    Plan {
        standoff,
        waypoints: solutions.first().map(|pre| vec![*pre]).unwrap_or_default(),
        curve: None,
    }
}

/// [`Route::Detour`]'s route: the first bent route that keeps the checker's clearance, to one
/// of the first [`DETOUR_BRANCHES`] distinct branches of `solutions` in `detour_order`.
fn plan_detour(
    options: &crate::scene::SceneOptions,
    target: &Pose,
    checker: &mut PathChecker,
    start: &[f64; N_ARM],
    solutions: &[[f64; N_ARM]],
    config: &ScriptedConfig,
) -> Option<Detour> {
    let order = config.detour_order;
    let settings = DetourOptions {
        influence: config.detour_influence,
        ..DetourOptions::default()
    };
    let mut field = ClearanceField::new(options, target, settings.influence).ok()?;
    let speed = ScriptedController::default().max_joint_speed;
    let mut ordered: Vec<&[f64; N_ARM]> = solutions.iter().collect();
    if order == DetourOrder::Nearest {
        ordered.sort_by(|a, b| {
            duration(&[*start, **a], speed).total_cmp(&duration(&[*start, **b], speed))
        });
    }
    // Seeds that converge on one branch give near-equal solutions: each branch once.
    let mut branches: Vec<&[f64; N_ARM]> = Vec::new();
    for pre in ordered {
        if branches
            .iter()
            .all(|b| (0..N_ARM).any(|k| (b[k] - pre[k]).abs() > 0.05))
        {
            branches.push(pre);
        }
    }
    for (branch, pre) in branches.into_iter().take(DETOUR_BRANCHES).enumerate() {
        let detour = smooth_detour(&mut field, start, pre, &settings);
        let mut path = vec![*start];
        path.extend_from_slice(&detour.waypoints);
        if checker.path_free(&path) {
            tracing::debug!(
                path = "detour",
                branch,
                bend_rad = detour.bend,
                straight_cost = detour.straight_cost,
                cost = detour.cost,
                duration_s = duration(&path, speed),
                evaluations = field.evaluations,
                checks = checker.checks,
                "pre-grasp path"
            );
            return Some(detour);
        }
        tracing::debug!(
            branch,
            bend_rad = detour.bend,
            cost = detour.cost,
            "detour not free"
        );
    }
    None
}

/// The route through the arm raised straight up, turning the base there, if every segment
/// of it is free.
fn raised_route(
    checker: &mut PathChecker,
    start: &[f64; N_ARM],
    pre: &[f64; N_ARM],
) -> Option<Vec<[f64; N_ARM]>> {
    let up_here: [f64; N_ARM] = [start[0], 0.0, 0.0, 0.0, 0.0, 0.0];
    let up_there: [f64; N_ARM] = [pre[0], 0.0, 0.0, 0.0, 0.0, 0.0];
    let path = vec![*start, up_here, up_there, *pre];
    checker.path_free(&path).then_some(path)
}

/// The RRT-Connect sampler's seed for a plan from `start`, so that a replayed episode plans
/// the same path.
fn rrt_seed(start: &[f64; N_ARM]) -> u64 {
    start
        .iter()
        .fold(0xCAFE_u64, |h, q| h.rotate_left(17) ^ q.to_bits())
}

/// Stand-offs of the via point of [`Route::Consistent`] out on the approach axis, m.
const VIA_STANDOFFS: [f64; 2] = [0.8, 0.55];

/// The ready configuration with its base turned so that the grasp centre points at `p`'s
/// azimuth about the base axis (world z through the origin).
fn ready_turned_towards(solver: &mut crate::physics::Physics, p: &Vector3<f64>) -> [f64; NJ] {
    let mut q = crate::physics::ready_configuration();
    solver.reset_robot(&q);
    let hand = solver.grasp_center_pose().position;
    let turn = p.y.atan2(p.x) - hand.y.atan2(hand.x);
    q[0] = (q[0] + turn + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    q
}

/// Arm angles at `pose`, solved from `seed`, if the solver converges.
fn solve_from(
    solver: &mut crate::physics::Physics,
    seed: &[f64; NJ],
    pose: &Pose,
) -> Option<[f64; N_ARM]> {
    solver.reset_robot(seed);
    match crate::ik::solve(solver, pose, false, &crate::ik::IkOptions::default()) {
        Ok(solution) if solution.converged => Some(solution.arm),
        _ => None,
    }
}

/// [`Route::Consistent`]'s plan: `None` where the one branch is out of reach or no route to
/// it is free.
fn plan_consistent(
    checker: &mut PathChecker,
    solver: &mut crate::physics::Physics,
    start: &[f64; N_ARM],
    goal: &Pose,
) -> Option<Plan> {
    // The branch: the first of these seeds, in this order, from which the pre-grasp pose (at
    // the first stand-off in reach) is solved and the approach line followed.
    let turned = ready_turned_towards(solver, &goal.position);
    let mut elbow_down = turned;
    elbow_down[1] *= -1.0;
    elbow_down[2] *= -1.0;
    let seeds = [turned, elbow_down];
    let Some((seed, standoff, pre)) = PRE_GRASP_FALLBACKS.iter().find_map(|&distance| {
        seeds.iter().find_map(|seed| {
            let pre = solve_from(solver, seed, &GraspRegion::backed_off(goal, distance))?;
            approach_line_reachable(solver, &pre, goal, distance).then_some((*seed, distance, pre))
        })
    }) else {
        tracing::debug!(
            "consistent route: no pre-grasp solution from the turned ready configuration"
        );
        return None;
    };
    let speed = ScriptedController::default().max_joint_speed;
    let chosen = |kind: &'static str, path: Vec<[f64; N_ARM]>, checks: usize| {
        tracing::debug!(
            path = kind,
            route = "consistent",
            waypoints = path.len() - 1,
            duration_s = duration(&path, speed),
            checks,
            "pre-grasp path"
        );
        Plan {
            standoff,
            waypoints: path[1..].to_vec(),
            curve: None,
        }
    };
    if checker.segment_free(start, &pre) {
        return Some(chosen("direct", vec![*start, pre], checker.checks));
    }
    if let Some(path) = raised_route(checker, start, &pre) {
        return Some(chosen("raised", path, checker.checks));
    }
    for distance in VIA_STANDOFFS {
        let Some(via) = solve_from(solver, &seed, &GraspRegion::backed_off(goal, distance)) else {
            continue;
        };
        let path = vec![*start, via, pre];
        if checker.path_free(&path) {
            return Some(chosen("via", path, checker.checks));
        }
    }
    let options = RrtOptions {
        seed: rrt_seed(start),
        ..RrtOptions::default()
    };
    let Some(path) = rrt_connect(checker, start, &pre, &options) else {
        tracing::debug!("consistent route: no free route to its branch");
        return None;
    };
    let path = smooth(checker, &path, SMOOTHING_ATTEMPTS, options.seed);
    Some(chosen("rrt", path, checker.checks))
}

/// What [`plan_pre_grasp`] found.
#[derive(Debug, Clone)]
struct Plan {
    /// Distance of the pre-grasp point behind P, m.
    standoff: f64,
    /// Arm angles to pass through on the way to the pre-grasp angles (the last).
    waypoints: Vec<[f64; N_ARM]>,
    /// [`Route::Detour`]'s bent route, followed by pure pursuit instead of the waypoints.
    curve: Option<Curve>,
}

impl Default for Plan {
    fn default() -> Self {
        Self {
            standoff: PRE_GRASP_DISTANCE,
            waypoints: Vec::new(),
            curve: None,
        }
    }
}

/// Base angles of the extra IK starting points (each with the elbow up and down).
const IK_BASE_TURNS: usize = 6;

/// Points on the approach line solved for, per metre of stand-off.
const APPROACH_POINTS_PER_M: f64 = 20.0;

/// Largest joint change between neighbouring points of the approach line, rad: more means the
/// solver jumped to another branch of the arm's inverse kinematics.
const APPROACH_MAX_JUMP: f64 = 0.3;

/// Whether the arm can follow the approach axis from the pre-grasp angles `pre` to g within
/// its joint ranges: points along the axis are solved for in turn, each from the one before,
/// as the resolved-rate law of the final approach moves. Where this fails (a joint limit or
/// another branch of the inverse kinematics in the way), that law would stall short of g.
fn approach_line_reachable(
    solver: &mut crate::physics::Physics,
    pre: &[f64; N_ARM],
    goal: &Pose,
    standoff: f64,
) -> bool {
    let n = (standoff * APPROACH_POINTS_PER_M).ceil().max(1.0) as usize;
    let mut previous = *pre;
    for i in 1..=n {
        let back = standoff * (1.0 - i as f64 / n as f64);
        let point = GraspRegion::backed_off(goal, back);
        solver.reset_robot(&crate::ik::with_open_hand(&previous));
        let Ok(solution) =
            crate::ik::solve(solver, &point, false, &crate::ik::IkOptions::default())
        else {
            return false;
        };
        let jump = (0..N_ARM)
            .map(|k| (solution.arm[k] - previous[k]).abs())
            .fold(0.0, f64::max);
        if !solution.converged || jump > APPROACH_MAX_JUMP {
            return false;
        }
        previous = solution.arm;
    }
    true
}

/// A waypoint counts as reached when every arm joint is this close, rad.
const WAYPOINT_TOLERANCE: f64 = 0.02;

/// Gain towards a waypoint that is not the last, 1/s: the arm keeps its capped speed until
/// close, instead of slowing down at every corner of the path as it does at the pre-grasp.
const VIA_GAIN: f64 = 4.0;

/// Gain back onto the planned joint-space segment, 1/s.
const LINE_GAIN: f64 = 4.0;

/// How far ahead along [`Route::Detour`]'s curve the arm heads, rad.
const LOOKAHEAD: f64 = 0.15;
/// Width of the band beyond [`FUNNEL_RADIUS`] over which the pursuit of the curve hands over
/// to the funnel, m.
const BLEND_WIDTH: f64 = 0.1;

/// Joint speeds of pure pursuit along `curve`: towards the point [`LOOKAHEAD`] ahead of the
/// nearest, at [`VIA_GAIN`], capped at `max_joint_speed` (and so slowing to rest at the end).
fn pursue(curve: &Curve, q: &[f64; NJ], max_joint_speed: f64) -> DVector<f64> {
    let arm: [f64; N_ARM] = std::array::from_fn(|k| q[k]);
    let carrot = curve.carrot(&arm, LOOKAHEAD);
    let mut qdot = DVector::from_fn(N_ARM, |k, _| VIA_GAIN * (carrot[k] - arm[k]));
    action::cap_joint_speeds(&mut qdot, max_joint_speed);
    qdot
}

/// Joint speeds along the piecewise straight path `path` (its reached waypoints are
/// removed): towards the next waypoint at `gain_last` for the last one and [`VIA_GAIN`]
/// otherwise, and back onto the segment from `segment_start`, since the checked path is the
/// straight one and tracking errors would otherwise add up along it.
fn follow(
    path: &mut Vec<[f64; N_ARM]>,
    segment_start: &mut Option<[f64; N_ARM]>,
    q: &[f64; NJ],
    gain_last: f64,
    line_gain: f64,
    pass_waypoints: bool,
) -> DVector<f64> {
    // Where the arm is along the segment from `from` to `to`: 0 at its start, 1 at its end.
    let along = |from: &[f64; N_ARM], to: &[f64; N_ARM]| {
        let dot: f64 = (0..N_ARM)
            .map(|k| (q[k] - from[k]) * (to[k] - from[k]))
            .sum();
        let length2: f64 = (0..N_ARM).map(|k| (to[k] - from[k]).powi(2)).sum();
        if length2 > 0.0 { dot / length2 } else { 1.0 }
    };
    let start = *segment_start.get_or_insert(std::array::from_fn(|k| q[k]));
    let mut from = start;
    while path.len() > 1
        && ((0..N_ARM).all(|k| (path[0][k] - q[k]).abs() < WAYPOINT_TOLERANCE)
            || (pass_waypoints && along(&from, &path[0]) >= 1.0))
    {
        from = path.remove(0);
        *segment_start = Some(from);
    }
    let waypoint = path[0];
    let gain = if path.len() > 1 { VIA_GAIN } else { gain_last };
    let s = along(&from, &waypoint).clamp(0.0, 1.0);
    DVector::from_fn(N_ARM, |k, _| {
        let on_line = from[k] + s * (waypoint[k] - from[k]);
        gain * (waypoint[k] - q[k]) + line_gain * (on_line - q[k])
    })
}

impl ScriptedController {
    /// The action for the environment's present state. Where the environment's action space is
    /// a residual on this controller (`ActionConfig::residual_scale`), the environment adds
    /// this controller's command itself, so the action is zero.
    pub fn act<E: ControllerView + ?Sized>(
        &self,
        env: &E,
        state: &mut ScriptedState,
    ) -> [f32; ACT_DIM] {
        if env.config().action.residual() {
            return [0.0; ACT_DIM];
        }
        self.command(env, state)
    }

    /// What the controller commands in the environment's action space (the base of a
    /// residual action space).
    pub fn command<E: ControllerView + ?Sized>(
        &self,
        env: &E,
        state: &mut ScriptedState,
    ) -> [f32; ACT_DIM] {
        let mut action = [0.0f32; ACT_DIM];
        let (Some(physics), Some(goal), Some(stage)) =
            (env.belief(), env.planned_pose_seen(), env.stage())
        else {
            return action;
        };
        let limits = robot::torque_limits();
        let ee = physics.grasp_center_pose();
        let moved = state.planned_for.is_some_and(|then| {
            (then.position - goal.position).norm() > REPLAN_DISTANCE
                || then.rotation.angle_to(&goal.rotation) > REPLAN_ANGLE
        });
        if moved && !state.reached_pre_grasp && stage == Stage::Approach {
            tracing::debug!("g moved since the plan: planning again");
            state.planned = false;
            state.segment_start = None;
        }
        let cartesian = env.config().scripted.route == Route::Cartesian;
        if !state.planned && cartesian {
            state.planned = true;
            state.planned_for = Some(goal);
            state.standoff = PRE_GRASP_DISTANCE;
            state.waypoints.clear();
            state.curve = None;
        }
        if !state.planned {
            state.planned = true;
            state.planned_for = Some(goal);
            let plan = plan_pre_grasp(env, &goal);
            state.standoff = plan.standoff;
            state.waypoints = plan.waypoints;
            state.curve = plan.curve;
            tracing::debug!(
                waypoints = state.waypoints.len(),
                standoff = state.standoff,
                "scripted pre-grasp plan"
            );
        }
        let pre_grasp = GraspRegion::backed_off(&goal, state.standoff).position;
        if !state.reached_pre_grasp && (ee.position - pre_grasp).norm() < self.pre_grasp_tolerance {
            state.reached_pre_grasp = true;
        }
        let funnel = cartesian
            || (env.config().scripted.final_approach == FinalApproach::Funnel
                && (ee.position - goal.position).norm() <= FUNNEL_RADIUS);
        let waypoint = if funnel {
            funnel_goal(&goal, &ee.position, state.standoff)
        } else if state.reached_pre_grasp {
            goal.position
        } else {
            pre_grasp
        };
        let enclosing = stage == Stage::Enclose;
        let q = physics.joint_positions();

        // The resolved-rate law: joint speeds that move the grasp centre towards `towards` (at
        // most `max_speed`) while turning it to g's attitude.
        let w = (goal.rotation * ee.rotation.inverse()).scaled_axis() * self.k_orientation;
        let j = action::arm_jacobian(physics);
        let resolved_rate = |towards: Vector3<f64>| {
            let mut v = (towards - ee.position) * self.k_position;
            if v.norm() > self.max_speed {
                v *= self.max_speed / v.norm();
            }
            action::resolve_twist(&j, &v, &w, self.damping)
        };
        let mut qdot_des = resolved_rate(if enclosing { goal.position } else { waypoint });
        // Phase 1: piecewise straight joint-space motion to the planned pre-grasp angles (then
        // the resolved-rate law above along the approach axis).
        let funnel_mode = env.config().scripted.final_approach == FinalApproach::Funnel;
        if let Some(curve) = state
            .curve
            .as_ref()
            .filter(|_| !funnel && !state.reached_pre_grasp && !enclosing)
        {
            // Pure pursuit of the bent route; with the funnel, blended into the funnel's
            // command over the last BLEND_WIDTH before the funnel takes over. A continuous
            // function of the state and the plan, with no waypoint to pass.
            let route = pursue(curve, &q, self.max_joint_speed);
            let d_p = (ee.position - goal.position).norm();
            let blend = if funnel_mode {
                ((FUNNEL_RADIUS + BLEND_WIDTH - d_p) / BLEND_WIDTH).clamp(0.0, 1.0)
            } else {
                0.0
            };
            // Both commands are capped before they are blended, so that the blend's direction
            // mixes the two as they would act, not a route command many times the cap.
            qdot_des = if blend > 0.0 {
                let mut funnel_qdot =
                    resolved_rate(funnel_goal(&goal, &ee.position, state.standoff));
                action::cap_joint_speeds(&mut funnel_qdot, self.max_joint_speed);
                route * (1.0 - blend) + funnel_qdot * blend
            } else {
                route
            };
        } else if !funnel && !state.reached_pre_grasp && !state.waypoints.is_empty() {
            qdot_des = follow(
                &mut state.waypoints,
                &mut state.segment_start,
                &q,
                self.k_position,
                self.line_gain,
                self.pass_waypoints,
            );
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

#[cfg(test)]
mod tests {
    use super::*;

    fn arm(values: [f64; N_ARM]) -> [f64; NJ] {
        let mut q = [0.0; NJ];
        q[..N_ARM].copy_from_slice(&values);
        q
    }

    /// Off its segment, the controller pulls back onto it while the teacher heads straight for
    /// the waypoint from where the arm is; both agree on the segment.
    #[test]
    fn the_funnel_goal_slides_from_the_pre_grasp_point_to_p_as_the_hand_nears_the_axis() {
        use nalgebra::UnitQuaternion;
        let goal = Pose::new(
            Vector3::new(-2.0, 0.5, 1.0),
            UnitQuaternion::from_euler_angles(0.3, -0.7, 1.1),
        );
        let u = goal.rotation * Vector3::z();
        let side = u.cross(&Vector3::x()).normalize();
        let standoff = 0.3;
        // On the axis, 0.2 m before P: the goal is P.
        let on_axis = goal.position - u * 0.2;
        assert!((funnel_goal(&goal, &on_axis, standoff) - goal.position).norm() < 1e-12);
        // 5 cm off the axis: 0.15 m before P; 20 cm off: the stand-off.
        for (l, back) in [(0.05, 0.15), (0.2, standoff)] {
            let x = on_axis + side * l;
            let g = funnel_goal(&goal, &x, standoff);
            assert!(
                (g - (goal.position - u * back)).norm() < 1e-12,
                "l {l}: {g:?}"
            );
        }
        // Continuous: a millimetre off the axis moves the goal by 3 mm.
        let near = funnel_goal(&goal, &(on_axis + side * 0.001), standoff);
        assert!(((near - goal.position).norm() - 0.003).abs() < 1e-12);
    }

    #[test]
    fn the_teacher_heads_for_the_waypoint_from_where_the_arm_is() {
        let start = [0.0; N_ARM];
        let waypoint = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let off = arm([0.5, 0.2, 0.0, 0.0, 0.0, 0.0]);
        let run = |line_gain: f64, q: &[f64; NJ]| {
            let mut path = vec![waypoint];
            let mut segment_start = Some(start);
            follow(&mut path, &mut segment_start, q, 0.8, line_gain, true)
        };
        let teacher = run(0.0, &off);
        for k in 0..N_ARM {
            assert!((teacher[k] - 0.8 * (waypoint[k] - off[k])).abs() < 1e-12);
        }
        let controller = run(LINE_GAIN, &off);
        assert!(
            controller[1] < teacher[1] - 0.5,
            "pulled back onto the line: {controller}"
        );
        let on = arm([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((run(0.0, &on) - run(LINE_GAIN, &on)).norm() < 1e-12);
    }

    /// A waypoint the arm has passed along its segment counts as reached for the teacher
    /// even when a joint is still more than 0.02 rad from it; the controller waits for every
    /// joint to come within 0.02 rad.
    #[test]
    fn a_passed_waypoint_counts_as_reached_for_the_teacher() {
        let via = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let last = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        let q = arm([1.05, 0.1, 0.0, 0.0, 0.0, 0.0]);
        let run = |pass: bool| {
            let mut path = vec![via, last];
            let mut segment_start = Some([0.0; N_ARM]);
            let command = follow(&mut path, &mut segment_start, &q, 0.8, 0.0, pass);
            (path.len(), command)
        };
        let (left, command) = run(true);
        assert_eq!(left, 1);
        assert!(command[1] > 0.0 && command[0] < 0.0, "{command}");
        let (left, command) = run(false);
        assert_eq!(left, 2);
        assert!(
            command[0] < 0.0 && command[1] < 0.0,
            "back to the via point: {command}"
        );
    }
}
