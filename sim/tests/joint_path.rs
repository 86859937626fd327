//! The scripted controller's path planner (`task::joint_path`) on the real scene: the
//! clearance checker, RRT-Connect around a target, the shortcuts, and the controller that uses
//! them capturing held-out poses whose straight way in is blocked.

use capture_sim::TargetKind;
use capture_sim::physics::ready_configuration;
use capture_sim::pose::Pose;
use capture_sim::scene::SceneOptions;
use capture_sim::task::action::ArmAction;
use capture_sim::task::env::EndReason;
use capture_sim::task::joint_path::{
    ArmAngles, PathChecker, RrtOptions, duration, rrt_connect, shortcut, smooth,
};
use capture_sim::task::scenario;
use capture_sim::task::scripted::{PATH_CLEARANCE, Route, ScriptedController, ScriptedState};
use capture_sim::task::{CaptureEnv, TaskConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn satellite_checker(clearance: f64) -> PathChecker {
    let target = SceneOptions::default_target_pose(TargetKind::Satellite);
    let options = SceneOptions::new(TargetKind::Satellite, target);
    PathChecker::new(&options, &target, clearance).expect("checker")
}

fn ready_arm() -> ArmAngles {
    std::array::from_fn(|k| ready_configuration()[k])
}

/// Two free configurations whose straight segment is blocked, drawn with a fixed seed.
fn blocked_pair(checker: &mut PathChecker) -> (ArmAngles, ArmAngles) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let draw = |rng: &mut ChaCha8Rng| -> ArmAngles {
        std::array::from_fn(|k| {
            let [lo, hi] = capture_sim::robot::ARM[k].range_deg;
            rng.random_range(lo.to_radians()..hi.to_radians())
        })
    };
    for _ in 0..5000 {
        let a = draw(&mut rng);
        let b = draw(&mut rng);
        if checker.is_free(&a) && checker.is_free(&b) && !checker.segment_free(&a, &b) {
            return (a, b);
        }
    }
    panic!("no blocked pair among 5000 draws");
}

fn assert_free_path(
    checker: &mut PathChecker,
    path: &[ArmAngles],
    start: &ArmAngles,
    goal: &ArmAngles,
) {
    assert_eq!(path.first(), Some(start));
    assert_eq!(path.last(), Some(goal));
    for pair in path.windows(2) {
        assert!(
            checker.segment_free(&pair[0], &pair[1]),
            "blocked segment {pair:?}"
        );
    }
}

/// A checker with the satellite where the ready arm's hand would grasp it.
fn at_the_hand(clearance: f64) -> PathChecker {
    let target = capture_sim::Physics::at_capture_pose(TargetKind::Satellite)
        .expect("scene")
        .target_pose();
    PathChecker::new(
        &SceneOptions::new(TargetKind::Satellite, target),
        &target,
        clearance,
    )
    .expect("checker")
}

#[test]
fn the_checker_sees_the_target_and_its_clearance() {
    let mut exact = satellite_checker(0.0);
    // The ready arm's open hand around the satellite's grasp region is well within 30 cm of it.
    assert!(!at_the_hand(0.3).is_free(&ready_arm()));
    // Far from the target nothing is ever touched.
    let far = Pose::new(nalgebra::Vector3::new(50.0, 50.0, 50.0), Default::default());
    let options = SceneOptions::new(TargetKind::Satellite, far);
    let mut away = PathChecker::new(&options, &far, 0.5).expect("checker");
    assert!(away.is_free(&ready_arm()));
    // A segment is blocked where any configuration along it is.
    let (a, b) = blocked_pair(&mut exact);
    assert!(exact.is_free(&a) && exact.is_free(&b));
    assert!(!exact.segment_free(&a, &b));
    assert!(away.segment_free(&a, &b));
}

#[test]
fn rrt_connect_goes_around_the_target_deterministically_and_smoothing_only_shortens() {
    let mut checker = satellite_checker(PATH_CLEARANCE);
    let (start, goal) = blocked_pair(&mut checker);
    let options = RrtOptions {
        seed: 3,
        ..RrtOptions::default()
    };
    let path = rrt_connect(&mut checker, &start, &goal, &options).expect("a path");
    assert!(
        path.len() >= 3,
        "the straight segment is blocked, so the path has corners"
    );
    assert_free_path(&mut checker, &path, &start, &goal);
    // The path check agrees: the planned path is free, the straight one and any path that
    // ends on the blocked segment are not.
    assert!(checker.path_free(&path));
    assert!(!checker.path_free(&[start, goal]));
    let mut and_back = path.clone();
    and_back.push(start);
    assert!(!checker.path_free(&and_back));
    assert!(checker.path_free(&[start]));
    let again = rrt_connect(&mut checker, &start, &goal, &options).expect("a path");
    assert_eq!(path, again, "the same seed plans the same path");

    let short = shortcut(&mut checker, &path);
    assert_free_path(&mut checker, &short, &start, &goal);
    assert!(short.len() <= path.len());
    let smoothed = smooth(&mut checker, &path, 200, 11);
    assert_free_path(&mut checker, &smoothed, &start, &goal);
    let speed = 0.15;
    assert!(duration(&smoothed, speed) <= duration(&path, speed) + 1e-9);
    assert!(duration(&short, speed) <= duration(&path, speed) + 1e-9);
    eprintln!(
        "rrt: {} waypoints, {:.1} s; shortcut {} ({:.1} s); smoothed {} ({:.1} s)",
        path.len(),
        duration(&path, speed),
        short.len(),
        duration(&short, speed),
        smoothed.len(),
        duration(&smoothed, speed)
    );
}

#[test]
fn blocked_ends_and_free_straight_segments_are_answered_without_searching() {
    let mut checker = at_the_hand(0.3);
    let options = RrtOptions::default();
    // The ready arm is inside the clearance there: no path from it.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let goal: ArmAngles = std::array::from_fn(|_| rng.random_range(-0.1..0.1));
    assert!(rrt_connect(&mut checker, &ready_arm(), &goal, &options).is_none());
    assert!(
        !checker.path_free(&[ready_arm()]),
        "a one-point path is its point"
    );
    // Far from the target the straight segment is the path.
    let far = Pose::new(nalgebra::Vector3::new(50.0, 50.0, 50.0), Default::default());
    let mut away = PathChecker::new(&SceneOptions::new(TargetKind::Satellite, far), &far, 0.03)
        .expect("checker");
    let path = rrt_connect(&mut away, &ready_arm(), &goal, &options).expect("path");
    assert_eq!(path, vec![ready_arm(), goal]);
}

/// Held-out poses (`capture evaluate --seed 1`) on which the controller of session 5, whose
/// only detour was the raised arm, touched the target with a finger on its way (three) or ran
/// out of time (the plate): the direct way in is blocked there, and the planned one is free,
/// with every way of picking the route.
#[test]
fn the_scripted_controller_captures_poses_whose_direct_way_is_blocked() {
    for route in [Route::Quickest, Route::Consistent, Route::Detour] {
        captures_blocked_poses(route, capture_sim::task::scripted::PATH_CLEARANCE);
    }
}

/// The same poses with the routes planned 8 cm clear of the target
/// (`docs/results/evaluations/scripted-twist-clearance`).
#[test]
fn a_wider_clearance_still_finds_routes_round_the_blocked_way() {
    captures_blocked_poses(Route::Quickest, 0.08);
}

fn captures_blocked_poses(route: Route, clearance: f64) {
    let cases = [
        ("random-satellite", 5_608_802_727_735_121_296u64),
        ("random-plate", 11_278_944_974_805_221_786),
        ("random-rod", 5_602_162_995_328_204_540),
        ("random-irregular", 2_398_450_113_087_040_048),
    ];
    let mut config = TaskConfig::default();
    config.action.arm = ArmAction::JointVelocity;
    config.scripted.route = route;
    config.scripted.clearance = clearance;
    let controller = ScriptedController::default();
    for (name, seed) in cases {
        let spec = scenario::find(name, &[]).expect("scenario");
        let mut env = CaptureEnv::new(config.clone()).expect("env");
        env.reset(seed, &spec).expect("reset");
        let mut state = ScriptedState::default();
        let end = loop {
            let action = controller.act(&env, &mut state);
            let result = env.step(&action).expect("step");
            if let Some(end) = result.info.end {
                break (end, result.info.time);
            }
        };
        assert_eq!(
            end.0,
            EndReason::Success,
            "{route:?}, clearance {clearance}: {name} seed {seed} ended {end:?}"
        );
    }
}
