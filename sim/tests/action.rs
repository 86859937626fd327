//! The arm action spaces (`task::action`): what a[0..6] command in each mode, measured in the
//! real MuJoCo model.

use capture_sim::task::action::{ActionConfig, ArmAction};
use capture_sim::task::env::EndReason;
use capture_sim::task::observation::ACT_DIM;
use capture_sim::task::scenario::{self, ScenarioSpec};
use capture_sim::task::scripted::{ScriptedController, ScriptedState};
use capture_sim::task::{CaptureEnv, TaskConfig};

fn spec(name: &str) -> ScenarioSpec {
    scenario::find(name, &[]).expect("built-in scenario")
}

fn task(arm: ArmAction) -> TaskConfig {
    TaskConfig {
        action: ActionConfig {
            arm,
            ..ActionConfig::default()
        },
        ..TaskConfig::default()
    }
}

/// Holds a[2] = 0.5 (+z) for 20 control periods from the fig11 start; returns how far the
/// grasp centre moved, how far it should have at `share` of the largest linear speed, and the
/// angle it turned.
fn hold_half_z(config: TaskConfig, share: f64) -> (nalgebra::Vector3<f64>, f64, f64) {
    let speed = config.action.max_linear_speed * share;
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let start = env.physics().expect("physics").grasp_center_pose();
    let mut action = [0.0f32; ACT_DIM];
    action[2] = 0.5;
    let steps = 20;
    for _ in 0..steps {
        let result = env.step(&action).expect("step");
        assert!(result.info.end.is_none(), "ended: {:?}", result.info.end);
    }
    let end = env.physics().expect("physics").grasp_center_pose();
    let moved = end.position - start.position;
    (
        moved,
        speed * steps as f64 * 0.05,
        end.rotation.angle_to(&start.rotation),
    )
}

/// A constant twist command moves the grasp centre along the commanded direction at about the
/// commanded speed, and barely turns it.
#[test]
fn a_twist_command_moves_the_grasp_centre_that_way() {
    let (moved, expected, turned) = hold_half_z(task(ArmAction::GraspTwist), 0.5);
    assert!(
        (moved.z - expected).abs() < 0.25 * expected,
        "moved {moved:?}, expected {expected} m along z"
    );
    assert!(
        moved.xy().norm() < 0.15 * expected,
        "sideways drift {moved:?}"
    );
    assert!(turned < 0.05, "turned {turned} rad");
}

/// With `rest_slope` 0.1 a twist entry of 0.5 asks for 0.1·0.5 + 0.9·0.125 = 0.1625 of the
/// largest speed: the grasp centre moves at that speed. `unshape` inverts the map for every
/// slope, and near rest the map is 1/c times finer.
#[test]
fn a_rest_slope_refines_twist_commands_near_rest() {
    let mut config = task(ArmAction::GraspTwist);
    config.action.rest_slope = 0.1;
    config.action.max_linear_speed = 0.6;
    let (moved, expected, _) = hold_half_z(config.clone(), 0.1625);
    assert!(
        (moved.z - expected).abs() < 0.25 * expected,
        "moved {moved:?}, expected {expected} m along z"
    );
    for c in [0.0, 0.1, 0.5, 1.0] {
        let mut map = config.action.clone();
        map.rest_slope = c;
        for s in [-1.0, -0.3, -0.001, 0.0, 0.02, 0.5, 1.0] {
            let back = map.shape(map.unshape(s));
            assert!(
                (back - s).abs() < 1e-12,
                "c {c}: shape(unshape({s})) = {back}"
            );
        }
    }
    // 0.001 of the largest speed: an entry of 0.01 at c = 0.1, 0.001 when linear.
    assert!((config.action.unshape(0.001) - 0.01).abs() < 1e-4);
}

/// A rest slope outside [0, 1] is refused with its name.
#[test]
fn a_rest_slope_out_of_range_is_refused() {
    for c in [-0.1, 1.5, f64::NAN] {
        let mut config = task(ArmAction::GraspTwist);
        config.action.rest_slope = c;
        let Err(error) = CaptureEnv::new(config) else {
            panic!("rest slope {c} accepted");
        };
        assert!(error.to_string().contains("rest_slope"), "{error}");
    }
}

/// Zero action holds the arm still in the velocity modes: it brakes a moving arm within a
/// second.
#[test]
fn zero_action_brakes_the_arm_in_the_velocity_modes() {
    let residual_speed = |arm: ArmAction| {
        let mut env = CaptureEnv::new(task(arm)).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        // Set the arm moving with a few steps of a[0] = 1 in this mode's own units.
        let mut push = [0.0f32; ACT_DIM];
        push[0] = 1.0;
        for _ in 0..10 {
            env.step(&push).expect("step");
        }
        let moving = env.physics().expect("physics").joint_velocities()[0].abs();
        assert!(
            moving > 0.02,
            "{arm:?}: joint 1 did not move ({moving} rad/s)"
        );
        for _ in 0..20 {
            env.step(&[0.0; ACT_DIM]).expect("step");
        }
        let left = env.physics().expect("physics").joint_velocities()[..6]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        (moving, left)
    };
    for arm in [ArmAction::JointVelocity, ArmAction::GraspTwist] {
        let (moving, left) = residual_speed(arm);
        assert!(
            left < 0.05 * moving.max(0.1),
            "{arm:?}: {left} rad/s left of {moving}"
        );
    }
}

/// The joint-speed command is obeyed and never exceeded.
#[test]
fn joint_velocity_commands_are_tracked_within_the_limit() {
    let config = task(ArmAction::JointVelocity);
    let limit = config.action.max_joint_speed;
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let mut action = [0.0f32; ACT_DIM];
    action[0] = 0.6;
    action[3] = -1.0;
    for _ in 0..20 {
        env.step(&action).expect("step");
    }
    let qdot = env.physics().expect("physics").joint_velocities();
    assert!((qdot[0] - 0.6 * limit).abs() < 0.1 * limit, "{qdot:?}");
    assert!((qdot[3] + limit).abs() < 0.1 * limit, "{qdot:?}");
    assert!(qdot[1].abs() < 0.1 * limit && qdot[2].abs() < 0.1 * limit);
}

/// The scripted controller acts in every action space (it hands the environment its q̇_des)
/// and captures the Fig. 11 satellite in each.
#[test]
fn the_scripted_controller_captures_fig11_in_every_action_space() {
    for arm in [
        ArmAction::Torque,
        ArmAction::JointVelocity,
        ArmAction::GraspTwist,
    ] {
        let mut env = CaptureEnv::new(task(arm)).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        let controller = ScriptedController::default();
        let mut state = ScriptedState::default();
        let end = loop {
            let action = controller.act(&env, &mut state);
            let result = env.step(&action).expect("step");
            if let Some(end) = result.info.end {
                break end;
            }
        };
        assert_eq!(end, EndReason::Success, "{arm:?}");
    }
}

/// Bad gains are refused when the environment is made.
#[test]
fn bad_action_gains_are_refused() {
    let mut config = task(ArmAction::GraspTwist);
    config.action.max_linear_speed = f64::NAN;
    let error = CaptureEnv::new(config).expect_err("NaN gain");
    assert!(error.to_string().contains("max_linear_speed"), "{error}");
    assert!("grasp-twist".parse::<ArmAction>().is_ok());
    assert!("velocity".parse::<ArmAction>().is_err());
}
