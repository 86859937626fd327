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

/// A constant twist command moves the grasp centre along the commanded direction at about the
/// commanded speed, and barely turns it.
#[test]
fn a_twist_command_moves_the_grasp_centre_that_way() {
    let config = task(ArmAction::GraspTwist);
    let speed = config.action.max_linear_speed * 0.5;
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let start = env.physics().expect("physics").grasp_center_pose();
    let mut action = [0.0f32; ACT_DIM];
    action[2] = 0.5; // +z at half the largest speed
    let steps = 20;
    for _ in 0..steps {
        let result = env.step(&action).expect("step");
        assert!(result.info.end.is_none(), "ended: {:?}", result.info.end);
    }
    let end = env.physics().expect("physics").grasp_center_pose();
    let moved = end.position - start.position;
    let expected = speed * steps as f64 * 0.05;
    assert!(
        (moved.z - expected).abs() < 0.25 * expected,
        "moved {moved:?}, expected {expected} m along z"
    );
    assert!(
        moved.xy().norm() < 0.15 * expected,
        "sideways drift {moved:?}"
    );
    let turned = end.rotation.angle_to(&start.rotation);
    assert!(turned < 0.05, "turned {turned} rad");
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
