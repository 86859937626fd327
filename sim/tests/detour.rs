//! The smooth detours of `task::detour` on the real scene: the nearness gradient against finite
//! differences, a blocked straight segment bent free, neighbouring poses bent alike, and the
//! scripted controller capturing along a bent route.

use capture_sim::TargetKind;
use capture_sim::pose::Pose;
use capture_sim::scene::SceneOptions;
use capture_sim::task::detour::{ClearanceField, DetourOptions, smooth_detour};
use capture_sim::task::joint_path::{ArmAngles, PathChecker};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn satellite() -> (SceneOptions, Pose) {
    let target = SceneOptions::default_target_pose(TargetKind::Satellite);
    (SceneOptions::new(TargetKind::Satellite, target), target)
}

fn draw(rng: &mut ChaCha8Rng) -> ArmAngles {
    std::array::from_fn(|k| {
        let [lo, hi] = capture_sim::robot::ARM[k].range_deg;
        rng.random_range(lo.to_radians()..hi.to_radians())
    })
}

/// ∂/∂q of Σ (ρ − d)² equals central differences of the penalty, at configurations where
/// the arm is within ρ of the satellite (and at none of them is the penalty zero).
#[test]
fn the_nearness_gradient_matches_finite_differences() {
    let (options, target) = satellite();
    let influence = DetourOptions::default().influence;
    let mut field = ClearanceField::new(&options, &target, influence).expect("field");
    let mut checker = PathChecker::new(&options, &target, 0.0).expect("checker");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut tested = 0;
    for _ in 0..20_000 {
        let q = draw(&mut rng);
        let (cost, gradient) = field.penalty(&q);
        // Near, but not touching: the pairs' distances are smooth there.
        if cost == 0.0 || !checker.is_free(&q) {
            continue;
        }
        let h = 1e-6;
        let (mut numeric, mut kink) = ([0.0; 6], false);
        for k in 0..6 {
            let (mut up, mut down) = (q, q);
            up[k] += h;
            down[k] -= h;
            let (above, below) = (field.penalty(&up).0, field.penalty(&down).0);
            numeric[k] = (above - below) / (2.0 * h);
            // Where MuJoCo's count of points for a pair changes within ±h (a box face meeting
            // a box edge) the sum has a kink; the one-sided slopes tell.
            let (right, left) = ((above - cost) / h, (cost - below) / h);
            kink |= (right - left).abs() > 0.05 * (right.abs() + left.abs()) + 1e-6;
        }
        if kink {
            continue;
        }
        let norm = |v: &[f64; 6]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let gap: [f64; 6] = std::array::from_fn(|k| gradient[k] - numeric[k]);
        assert!(
            norm(&gap) <= 0.02 * norm(&numeric) + 1e-9,
            "at {q:?}: analytic {gradient:?}, numeric {numeric:?}"
        );
        tested += 1;
        if tested == 5 {
            return;
        }
    }
    panic!("only {tested} near configurations among 20,000 draws");
}

/// Straight segments through the satellite (both ends free) are bent until they keep the
/// planner's clearance; the bend is zero where the straight segment keeps ρ; and a target
/// moved by up to 8 mm and 0.4° gives a route within 0.05 rad of the first at every
/// waypoint, one moved by 0.02 mm a route within 0.001 rad.
#[test]
fn blocked_segments_bend_free_and_neighbouring_poses_bend_alike() {
    let (options, target) = satellite();
    let settings = DetourOptions::default();
    let clearance = capture_sim::task::scripted::PATH_CLEARANCE;
    let mut checker = PathChecker::new(&options, &target, clearance).expect("checker");
    let mut field = ClearanceField::new(&options, &target, settings.influence).expect("field");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut blocked, mut bent_free, mut straight_kept) = (0, 0, false);
    let mut solved: Option<(ArmAngles, ArmAngles, Vec<ArmAngles>)> = None;
    for _ in 0..20_000 {
        let (a, b) = (draw(&mut rng), draw(&mut rng));
        if !checker.is_free(&a) || !checker.is_free(&b) {
            continue;
        }
        let detour = smooth_detour(&mut field, &a, &b, &settings);
        if detour.straight_cost == 0.0 {
            // Nothing within ρ: the route is the straight segment itself.
            assert_eq!(detour.bend, 0.0);
            let last = detour.waypoints.last().expect("a waypoint");
            assert!((0..6).all(|k| (last[k] - b[k]).abs() < 1e-12), "{last:?}");
            straight_kept = true;
            continue;
        }
        if checker.segment_free(&a, &b) {
            continue;
        }
        blocked += 1;
        let route: Vec<ArmAngles> = std::iter::once(a)
            .chain(detour.waypoints.iter().copied())
            .collect();
        if checker.path_free(&route) {
            assert!(detour.bend > 0.0 && detour.cost < detour.straight_cost);
            bent_free += 1;
            solved.get_or_insert((a, b, detour.waypoints));
        }
        if blocked == 20 {
            break;
        }
    }
    assert!(straight_kept, "no free straight segment among the draws");
    assert!(
        bent_free >= 5,
        "{bent_free} of {blocked} blocked segments bent free"
    );
    let (a, b, first) = solved.expect("a bent route");
    let gap_after = |scale: f64| {
        let moved = Pose::new(
            target.position + Vector3::new(0.002, -0.001, 0.001) * scale,
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, (0.1 * scale).to_radians()))
                * target.rotation,
        );
        let mut near = ClearanceField::new(&options, &moved, settings.influence).expect("field");
        let second = smooth_detour(&mut near, &a, &b, &settings).waypoints;
        first
            .iter()
            .zip(&second)
            .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
            .fold(0.0f64, f64::max)
    };
    // Near-continuous: the route moves by little for small moves of the target (MuJoCo's
    // point count for a pair of boxes changes in steps, so the change is not proportional),
    // and by almost nothing for a tiny one.
    for scale in [0.25, 0.5, 1.0, 2.0, 4.0] {
        let gap = gap_after(scale);
        assert!(
            gap < 0.05,
            "a move of {} mm changed the route by {gap} rad",
            2.0 * scale
        );
    }
    let tiny = gap_after(0.01);
    assert!(
        tiny < 1e-3,
        "a 0.02 mm move changed the route by {tiny} rad"
    );
}

/// Under `route = "detour"` the scripted controller's command is a function of the state and
/// of its plan alone: a controller that has driven the arm for 150 decisions and one that only
/// made the plan at the start command the same at the state reached (no waypoint passed, no
/// segment start is remembered), after the arm has moved along its route.
#[test]
fn the_detour_route_commands_from_the_state_and_the_plan() {
    use capture_sim::task::scripted::{FinalApproach, Route, ScriptedController, ScriptedState};
    use capture_sim::task::{ACT_DIM, CaptureEnv, TaskConfig, scenario};
    let mut config = TaskConfig::default();
    config.action.arm = capture_sim::task::action::ArmAction::GraspTwist;
    config.action.max_linear_speed = 0.6;
    config.action.max_angular_speed = 1.5;
    config.action.damping = 0.01;
    config.scripted.route = Route::Detour;
    config.scripted.final_approach = FinalApproach::Funnel;
    config.base_range_deg = 270.0;
    let controller = ScriptedController::default();
    let spec = scenario::find("random-satellite", &[]).expect("scenario");
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(5, &spec).expect("reset");
    env.step(&[0.0; ACT_DIM]).expect("step");
    let q_start = env.physics().expect("physics").joint_positions();
    let mut driving = ScriptedState::default();
    let first = controller.act(&env, &mut driving);
    let planned = driving.clone();
    env.step(&first).expect("step");
    for _ in 0..150 {
        let action = controller.act(&env, &mut driving);
        let result = env.step(&action).expect("step");
        assert!(result.info.end.is_none(), "ended: {:?}", result.info.end);
    }
    let driven = controller.act(&env, &mut driving.clone());
    let from_plan = controller.act(&env, &mut planned.clone());
    assert_eq!(driven, from_plan);
    let q = env.physics().expect("physics").joint_positions();
    let moved = (0..6)
        .map(|k| (q[k] - q_start[k]).abs())
        .fold(0.0, f64::max);
    assert!(moved > 0.1, "the arm moved {moved} rad");
}

/// An influence that is not a positive distance of at most 1 m is a clear error when the
/// environment is made; 0.25 m is taken.
#[test]
fn a_detour_influence_outside_its_range_is_refused() {
    use capture_sim::task::{CaptureEnv, TaskConfig};
    for influence in [0.0, -0.1, f64::NAN, 1.5] {
        let mut config = TaskConfig::default();
        config.scripted.detour_influence = influence;
        let error = CaptureEnv::new(config).expect_err("bad influence");
        assert!(
            error.to_string().contains("task.scripted.detour_influence"),
            "{error}"
        );
    }
    let mut config = TaskConfig::default();
    config.scripted.detour_influence = 0.25;
    assert!(CaptureEnv::new(config).is_ok());
}
