//! The residual action space (`ActionConfig::residual_scale`): the policy's action is a
//! correction k·a added to the scripted controller's command, in the real MuJoCo model.

use capture_sim::task::action::{ActionConfig, ArmAction, ResidualBound};
use capture_sim::task::env::{EndReason, Stage};
use capture_sim::task::observation::ACT_DIM;
use capture_sim::task::scenario::{self, ScenarioSpec};
use capture_sim::task::scripted::{ScriptedController, ScriptedState};
use capture_sim::task::{CaptureEnv, TaskConfig};

fn spec(name: &str) -> ScenarioSpec {
    scenario::find(name, &[]).expect("built-in scenario")
}

fn task(arm: ArmAction, residual_scale: f64) -> TaskConfig {
    TaskConfig {
        action: ActionConfig {
            arm,
            residual_scale,
            ..ActionConfig::default()
        },
        ..TaskConfig::default()
    }
}

/// A zero residual is the scripted controller: the same observations, step for step, and the
/// same end, in the torque and the twist space, on the Fig. 11 pose and on a random one.
#[test]
fn a_zero_residual_is_the_scripted_controller() {
    for (arm, scenario, seed) in [
        (ArmAction::GraspTwist, "fig11", 0),
        (ArmAction::Torque, "random", 3),
    ] {
        let mut scripted_env = CaptureEnv::new(task(arm, 0.0)).expect("env");
        let mut residual_env = CaptureEnv::new(task(arm, 0.5)).expect("env");
        let first = scripted_env.reset(seed, &spec(scenario)).expect("reset");
        assert_eq!(
            first,
            residual_env.reset(seed, &spec(scenario)).expect("reset")
        );
        let controller = ScriptedController::default();
        let mut state = ScriptedState::default();
        let mut steps = 0;
        let end = loop {
            let action = controller.act(&scripted_env, &mut state);
            assert!(
                action.iter().any(|a| *a != 0.0),
                "the scripted controller acts"
            );
            let expected = scripted_env.step(&action).expect("step");
            let got = residual_env.step(&[0.0; ACT_DIM]).expect("step");
            steps += 1;
            assert_eq!(
                expected.observation, got.observation,
                "{arm:?} {scenario}: observations part at step {steps}"
            );
            assert_eq!(expected.reward, got.reward);
            assert_eq!(expected.info.end, got.info.end);
            if let Some(end) = got.info.end {
                break end;
            }
        };
        if scenario == "fig11" {
            assert_eq!(
                end,
                EndReason::Success,
                "{arm:?} {scenario} after {steps} steps"
            );
        }
    }
}

/// In a residual space the scripted controller, as an agent, sends a zero correction (a
/// demonstrator there is the base alone), and the environment still captures with it.
#[test]
fn the_scripted_controller_sends_zero_in_a_residual_space() {
    let mut env = CaptureEnv::new(task(ArmAction::GraspTwist, 0.3)).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let controller = ScriptedController::default();
    let mut state = ScriptedState::default();
    let end = loop {
        let action = controller.act(&env, &mut state);
        assert_eq!(action, [0.0; ACT_DIM]);
        if let Some(end) = env.step(&action).expect("step").info.end {
            break end;
        }
    };
    assert_eq!(end, EndReason::Success);
}

/// A residual moves the hand off the scripted path by about k·a times the twist's speed: a
/// constant +z correction at k = 0.5 raises the grasp centre by about 0.5 · 0.2 m/s over the
/// steps where the base's own command leaves room below the clamp.
#[test]
fn a_residual_moves_the_hand_off_the_scripted_path() {
    let steps = 10;
    let height = |correction: f32| {
        let mut env = CaptureEnv::new(task(ArmAction::GraspTwist, 0.5)).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        let mut action = [0.0f32; ACT_DIM];
        action[2] = correction;
        for _ in 0..steps {
            let result = env.step(&action).expect("step");
            assert!(result.info.end.is_none(), "ended: {:?}", result.info.end);
        }
        env.physics()
            .expect("physics")
            .grasp_center_pose()
            .position
            .z
    };
    let raised = height(1.0) - height(0.0);
    let most = 0.5 * 0.2 * steps as f64 * 0.05;
    assert!(
        raised > 0.4 * most && raised < 1.2 * most,
        "raised {raised} m, at most about {most} m"
    );
    let lowered = height(-1.0) - height(0.0);
    assert!(lowered < -0.4 * most, "lowered {lowered} m");
}

/// A negative or non-finite residual scale is refused when the environment is made, and an
/// action with NaN is refused in a residual space as in any other.
#[test]
fn bad_residual_scales_and_actions_are_refused() {
    for k in [-0.1, f64::NAN, f64::INFINITY] {
        let error = CaptureEnv::new(task(ArmAction::GraspTwist, k)).expect_err("bad scale");
        assert!(error.to_string().contains("residual_scale"), "{error}");
    }
    let mut env = CaptureEnv::new(task(ArmAction::GraspTwist, 0.5)).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let mut action = [0.0f32; ACT_DIM];
    action[4] = f32::NAN;
    let error = env.step(&action).expect_err("NaN action");
    assert!(
        error.to_string().to_lowercase().contains("action"),
        "{error}"
    );
    // The episode goes on after the refused step.
    assert!(env.step(&[0.0; ACT_DIM]).is_ok());
}

/// The worst correction, every arm entry pushed against the sign of the base's command, in the
/// joint-speed space at k = 0.2: with an absolute bound it cancels the base where the base
/// slows below k near the switch radius, so the hand never starts enclosing; bounded relative
/// to the base's own command it only slows the base, which still brings the hand to the switch.
#[test]
fn a_relative_residual_bound_cannot_stall_the_base() {
    let reaches_enclose = |bound: ResidualBound| {
        let mut config = task(ArmAction::JointVelocity, 0.2);
        config.action.residual_bound = bound;
        let mut env = CaptureEnv::new(config).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        let controller = ScriptedController::default();
        let mut state = ScriptedState::default();
        loop {
            let base = controller.command(&env, &mut state);
            let mut action = [0.0f32; ACT_DIM];
            for (a, b) in action.iter_mut().zip(&base).take(6) {
                *a = -b.signum();
            }
            let result = env.step(&action).expect("step");
            if result.info.stage == Stage::Enclose {
                return (true, result.info.time);
            }
            if result.terminated || result.truncated {
                return (false, result.info.time);
            }
        }
    };
    let (relative, relative_time) = reaches_enclose(ResidualBound::Relative);
    assert!(
        relative,
        "relative bound: no enclosing by {relative_time} s"
    );
    let (absolute, absolute_time) = reaches_enclose(ResidualBound::Absolute);
    assert!(
        !absolute,
        "absolute bound: enclosing began at {absolute_time} s despite the opposing correction"
    );
}
