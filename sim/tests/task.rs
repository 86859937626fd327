//! Conformance of the capture environment, in the manner of dm_control's `suite_test.py`.

use capture_sim::SimError;
use capture_sim::task::env::EndReason;
use capture_sim::task::observation::{self, ACT_DIM, OBS_DIM};
use capture_sim::task::reward::{self, RewardInputs};
use capture_sim::task::scenario::{self, ScenarioSpec};
use capture_sim::task::scripted::{ScriptedController, ScriptedState};
use capture_sim::task::{CaptureEnv, Stage, TaskConfig, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn spec(name: &str) -> ScenarioSpec {
    scenario::find(name, &[]).expect("built-in scenario")
}

fn random_action(rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..ACT_DIM)
        .map(|_| rng.random_range(-1.0f32..1.0))
        .collect()
}

#[test]
fn same_seed_same_episode() {
    let run = || {
        let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut trace = env.reset(42, &spec("random")).expect("reset");
        for _ in 0..150 {
            let result = env.step(&random_action(&mut rng)).expect("step");
            trace.extend(&result.observation);
            trace.push(result.reward as f32);
            if result.terminated || result.truncated {
                break;
            }
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn different_seeds_draw_different_scenarios() {
    let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
    let a = env.reset(1, &spec("random")).expect("reset");
    let b = env.reset(2, &spec("random")).expect("reset");
    assert_ne!(a, b);
}

/// Runs a random policy over `steps` control steps with resets, checking every observation.
#[test]
fn random_policy_runs_ten_thousand_steps_inside_the_spec() {
    let bounds = observation::bounds(TaskConfig::default().base_range_deg);
    let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut observation = env.reset(0, &spec("random")).expect("reset");
    let mut episodes = 1;
    let mut diverged = 0;
    for _ in 0..10_000 {
        assert_eq!(observation.len(), OBS_DIM);
        for (k, value) in observation.iter().enumerate() {
            assert!(value.is_finite(), "entry {k} is {value}");
            let [lo, hi] = bounds[k];
            assert!(
                f64::from(*value) >= lo && f64::from(*value) <= hi,
                "entry {k} = {value} outside [{lo}, {hi}]"
            );
        }
        let result = env.step(&random_action(&mut rng)).expect("step");
        observation = result.observation;
        if result.info.end == Some(EndReason::Diverged) {
            diverged += 1;
        }
        if result.terminated || result.truncated {
            observation = env.reset(episodes, &spec("random")).expect("reset");
            episodes += 1;
        }
    }
    assert_eq!(diverged, 0, "the physics diverged under random torques");
    eprintln!("10000 random steps over {episodes} episodes");
}

#[test]
fn reward_is_the_formula_of_its_terms() {
    let config = TaskConfig::default();
    let mut env = CaptureEnv::new(config.clone()).expect("env");
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    env.reset(3, &spec("fig11")).expect("reset");
    for _ in 0..100 {
        let result = env.step(&random_action(&mut rng)).expect("step");
        let info = &result.info;
        let q = info.joint_positions;
        let inputs = RewardInputs {
            d_p: info.d_p,
            d_c: info.d_c,
            o_p: info.o_p,
            finger_q: std::array::from_fn(|i| [q[6 + 2 * i], q[6 + 2 * i + 1]]),
            four_finger_contact: info.four_finger_contact,
            enclosing: info.stage == Stage::Enclose,
            approach_finger_contact: info.approach_finger_touch,
        };
        let terms = reward::compute(&config.reward, &inputs);
        assert_eq!(terms, info.terms);
        let r = config.reward.k_t * terms.r_t
            + config.reward.k_p * terms.r_p
            + config.reward.k_g * terms.r_g
            + terms.r_c;
        assert!((result.reward - r).abs() < 1e-12);
        let d = if info.stage == Stage::Enclose {
            info.d_p
        } else {
            info.d_c
        };
        assert!((terms.r_p - 1.0 / (1.0 + d + info.o_p)).abs() < 1e-12);
        if result.terminated || result.truncated {
            break;
        }
    }
}

/// The scripted controller captures the Fig. 11 satellite, and success fires on exactly the
/// first step at which the measured criteria hold.
#[test]
fn scripted_controller_captures_fig11_and_success_fires_exactly_then() {
    let config = TaskConfig::default();
    let mut env = CaptureEnv::new(config.clone()).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let controller = ScriptedController::default();
    let mut state = ScriptedState::default();
    let mut infos = Vec::new();
    loop {
        let action = controller.act(&env, &mut state);
        let result = env.step(&action).expect("step");
        let done = result.terminated || result.truncated;
        infos.push((result.terminated, result.truncated, result.info));
        if done {
            break;
        }
    }
    let (terminated, truncated, last) = infos.last().cloned().expect("steps");
    assert_eq!(
        last.end,
        Some(EndReason::Success),
        "ended with {:?} at t = {}",
        last.end,
        last.time
    );
    assert!(terminated && !truncated);
    let criteria = |info: &capture_sim::task::StepInfo| {
        info.stage == Stage::Enclose
            && info.contacts.all_fingers()
            && info.hold_time + 1e-9 >= config.success.hold_s
    };
    let first = infos
        .iter()
        .position(|(_, _, info)| criteria(info))
        .expect("criteria met");
    assert_eq!(
        first,
        infos.len() - 1,
        "success must fire the first time the criteria hold"
    );
    let [d, o] = last.enclose_start_error.expect("enclosing began");
    assert!(d <= config.stage.switch_distance_m && o <= config.stage.switch_angle_rad);
    let max_arm_speed = infos
        .iter()
        .flat_map(|(_, _, i)| i.joint_velocities[..6].to_vec())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "fig11 captured at t = {:.2} s, max arm joint speed {max_arm_speed:.3} rad/s",
        last.time
    );
}

/// With `end_on_success` off (how `capture train` trains), the capture is recorded and the
/// episode runs on to its time limit: a truncation, never a termination, while holding on.
#[test]
fn without_end_on_success_a_capture_is_recorded_and_the_episode_runs_to_the_time_limit() {
    let config = TaskConfig {
        end_on_success: false,
        time_limit_s: 30.0,
        ..TaskConfig::default()
    };
    let mut env = CaptureEnv::new(config.clone()).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let controller = ScriptedController::default();
    let mut state = ScriptedState::default();
    let mut captured_at = None;
    let last = loop {
        let action = controller.act(&env, &mut state);
        let result = env.step(&action).expect("step");
        if captured_at.is_none() {
            captured_at = result.info.captured_at;
        } else {
            assert_eq!(
                result.info.captured_at, captured_at,
                "the first capture time stays"
            );
        }
        assert_ne!(result.info.end, Some(EndReason::Success));
        if result.terminated || result.truncated {
            break result;
        }
    };
    let t = captured_at.expect("the scripted controller captures fig11");
    assert!(
        t < last.info.time,
        "captured at {t} s, ended at {} s",
        last.info.time
    );
    assert_eq!(
        last.info.end,
        Some(EndReason::TimeLimit),
        "{:?}",
        last.info.end
    );
    assert!(last.truncated && !last.terminated);
    assert!(
        last.info.contacts.all_fingers(),
        "still holding at the time limit"
    );
}

/// During the approach the hand stays open whatever the finger actions say (§4.1), and with
/// the hold switched off the same actions close it.
#[test]
fn the_hand_stays_open_during_the_approach() {
    let finger_angles = |hold: bool| {
        let mut config = TaskConfig::default();
        config.stage.hold_fingers_open_in_approach = hold;
        // Free fingers swing into the satellite's panels within about a second, which would
        // end the episode; this test is about the hold, so the touch does not end it.
        config.stage.end_on_finger_contact_in_approach = false;
        let mut env = CaptureEnv::new(config).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        let mut action = vec![0.0f32; ACT_DIM];
        for a in &mut action[6..] {
            *a = -1.0;
        }
        let mut last = None;
        for _ in 0..40 {
            let result = env.step(&action).expect("step");
            assert_eq!(result.info.stage, Stage::Approach);
            last = Some(result.info.joint_positions);
        }
        last.expect("steps")
    };
    let held = finger_angles(true);
    let free = finger_angles(false);
    for k in 6..14 {
        let open = capture_sim::robot::OPEN_FINGER[(k - 6) % 2];
        assert!(
            (held[k] - open).abs() < 0.05,
            "joint {k} at {} (open {open})",
            held[k]
        );
        assert!(
            (free[k] - open).abs() > 0.15,
            "joint {k} free at {} (open {open})",
            free[k]
        );
    }
}

#[test]
fn truncation_and_termination_are_distinct() {
    // Time limit: truncated, never terminated.
    let config = TaskConfig {
        time_limit_s: 1.0,
        ..TaskConfig::default()
    };
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let mut steps = 0;
    loop {
        let result = env.step(&[0.0; ACT_DIM]).expect("step");
        steps += 1;
        assert!(!(result.terminated && result.truncated));
        if result.truncated {
            assert!(!result.terminated);
            assert_eq!(result.info.end, Some(EndReason::TimeLimit));
            break;
        }
        assert!(!result.terminated, "zero torque must not end the episode");
    }
    assert_eq!(steps, 20, "1 s at 20 Hz");
    assert!(matches!(
        env.step(&[0.0; ACT_DIM]),
        Err(SimError::EpisodeOver)
    ));

    // A target outside the capture range: terminated, not truncated.
    let mut config = TaskConfig::default();
    config.capture_range.max = [-2.5, 1.5, 2.2];
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(0, &spec("fig11")).expect("reset");
    let result = env.step(&[0.0; ACT_DIM]).expect("step");
    assert!(result.terminated && !result.truncated);
    assert_eq!(result.info.end, Some(EndReason::TargetLost));
}

#[test]
fn vectorised_environments_equal_separate_ones() {
    let n = 3;
    let base_seed = 17;
    let mut vec_env =
        VecEnv::new(n, TaskConfig::default(), spec("random"), base_seed, 2).expect("vec env");
    let mut singles: Vec<CaptureEnv> = (0..n)
        .map(|_| CaptureEnv::new(TaskConfig::default()).expect("env"))
        .collect();
    let batched = vec_env.reset().expect("reset");
    let mut separate = Vec::new();
    for (i, env) in singles.iter_mut().enumerate() {
        separate.extend(
            env.reset(
                capture_sim::task::vec_env::episode_seed(base_seed, i, 0),
                &spec("random"),
            )
            .expect("reset"),
        );
    }
    assert_eq!(batched, separate);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..60 {
        let actions: Vec<f32> = (0..n * ACT_DIM)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect();
        let step = vec_env.step(&actions).expect("step");
        for (i, env) in singles.iter_mut().enumerate() {
            let single = env
                .step(&actions[i * ACT_DIM..(i + 1) * ACT_DIM])
                .expect("step");
            assert_eq!(single.observation, step.results[i].observation);
            assert_eq!(single.reward, step.results[i].reward);
            assert_eq!(single.terminated, step.results[i].terminated);
            assert_eq!(single.truncated, step.results[i].truncated);
            if single.terminated || single.truncated {
                let seed =
                    capture_sim::task::vec_env::episode_seed(base_seed, i, 0).wrapping_add(1);
                let fresh = env.reset(seed, &spec("random")).expect("reset");
                assert_eq!(Some(fresh), step.reset_observations[i].clone());
            }
        }
    }
}

#[test]
fn bad_actions_and_scenarios_get_clear_errors() {
    let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
    assert!(matches!(
        env.step(&[0.0; ACT_DIM]),
        Err(SimError::EpisodeOver)
    ));
    env.reset(0, &spec("fig11")).expect("reset");
    assert!(matches!(env.step(&[0.0; 3]), Err(SimError::Shape { .. })));
    let mut action = [0.0f32; ACT_DIM];
    action[5] = f32::NAN;
    assert!(matches!(env.step(&action), Err(SimError::NonFinite { .. })));
    // The episode goes on after a refused action.
    env.step(&[0.0; ACT_DIM])
        .expect("a good action still works");
    let error = scenario::find("fig99", &[]).expect_err("unknown");
    assert!(
        error.to_string().contains("fig11"),
        "the message lists known scenarios: {error}"
    );
    let mut custom = spec("fig11");
    custom.name = "mine".into();
    custom.position_min = [0.0, 0.0, 5.0];
    assert!(custom.validate().is_err(), "min above max is refused");
    custom.position_max = [0.0, 0.0, 5.0];
    custom.position_min = [0.0, 0.0, 5.0];
    assert_eq!(
        scenario::find("mine", &[custom.clone()])
            .expect("config scenario")
            .name,
        "mine"
    );
    assert!(
        CaptureEnv::new(TaskConfig {
            control_period_s: 0.0,
            ..TaskConfig::default()
        })
        .is_err()
    );
}

/// With the hand placed around the grasp region and the stage switch disabled, closing the
/// fingers touches the target during the approach: the episode ends there with
/// `FingerContact` (a termination), the step pays the contact penalty, and with the switch
/// off in the config the same touch only pays the penalty.
#[test]
fn a_finger_touching_the_target_in_the_approach_ends_the_episode() {
    for end_on_touch in [true, false] {
        let mut config = TaskConfig::default();
        config.stage.switch_distance_m = 0.0;
        config.stage.hold_fingers_open_in_approach = false;
        config.stage.end_on_finger_contact_in_approach = end_on_touch;
        let mut env = CaptureEnv::new(config.clone()).expect("env");
        env.reset(0, &spec("fig11")).expect("reset");
        let mut scenario = env.scenario().expect("scenario").clone();
        let goal = env.planned_pose().expect("g");
        let options = capture_sim::SceneOptions::new(scenario.target, scenario.target_pose);
        let mut physics = capture_sim::Physics::new(&options).expect("scene");
        let reach = capture_sim::ik::solve_with_restarts(
            &mut physics,
            &goal,
            false,
            &capture_sim::ik::IkOptions::default(),
        )
        .expect("ik");
        assert!(reach.converged, "the fig11 capture pose is reachable");
        scenario.start_arm = reach.arm;
        env.reset_to(scenario).expect("reset at the capture pose");
        let mut close = vec![0.0f32; ACT_DIM];
        close[6..].fill(1.0);
        let mut touched = None;
        for _ in 0..200 {
            let result = env.step(&close).expect("step");
            assert_eq!(result.info.stage, Stage::Approach);
            if result.info.approach_finger_touch {
                touched = Some(result);
                break;
            }
            assert!(!result.terminated && !result.truncated);
        }
        let result = touched.expect("closing fingers reach the target within 10 s");
        assert_eq!(
            result.info.terms.r_c,
            -config.reward.approach_contact_penalty
        );
        if end_on_touch {
            assert_eq!(
                result.info.end,
                Some(capture_sim::task::EndReason::FingerContact)
            );
            assert!(result.terminated && !result.truncated);
        } else {
            assert_eq!(result.info.end, None);
            assert!(!result.terminated);
        }
    }
}

/// `random-curriculum` starts about half its draws on the approach axis at the planned
/// attitude, 0–0.3 m back from P, and the rest where `random` starts them.
#[test]
fn the_curriculum_starts_some_episodes_at_the_pre_grasp_pose() {
    let mut env = CaptureEnv::new(TaskConfig::default()).expect("env");
    let curriculum = spec("random-curriculum");
    assert_eq!(curriculum.pre_grasp_start, 0.5);
    let (mut at_pre_grasp, mut elsewhere, mut inside_switch) = (0, 0, 0);
    for seed in 0..24 {
        env.reset(seed, &curriculum).expect("reset");
        let result = env.step(&[0.0; ACT_DIM]).expect("step");
        let (d_p, o_p) = (result.info.d_p, result.info.o_p);
        let pre = capture_sim::targets::PRE_GRASP_DISTANCE;
        if d_p < pre + 0.02 && o_p < 0.05 {
            at_pre_grasp += 1;
            if d_p < 0.08 {
                inside_switch += 1;
            }
        } else {
            assert!(d_p > pre + 0.1, "seed {seed}: d_p {d_p}, o_p {o_p}");
            elsewhere += 1;
        }
    }
    assert!(
        (6..=18).contains(&at_pre_grasp),
        "{at_pre_grasp} of 24 on the approach axis, {elsewhere} elsewhere"
    );
    assert!(
        inside_switch >= 1 && inside_switch < at_pre_grasp,
        "{inside_switch} inside 8 cm"
    );
    let mut bad = spec("random");
    bad.pre_grasp_start = 1.5;
    assert!(bad.validate().is_err());
}

/// Every `facing-<target>` draw opens its grasp towards the hand's start point, within the
/// cone; the `random-<target>` draws of the same seeds do not, in most cases.
#[test]
fn facing_scenarios_turn_the_capture_face_towards_the_hand() {
    let mut simulations = std::collections::BTreeMap::new();
    let hand = nalgebra::Vector3::from(scenario::FIG11_EE_START);
    let mut random_outside = 0;
    for kind in capture_sim::TargetKind::ALL {
        let facing = spec(&format!("facing-{kind}"));
        assert_eq!(facing.facing_cone_deg, Some(scenario::FACING_CONE_DEG));
        let random = spec(&format!("random-{kind}"));
        for seed in 0..6 {
            let drawn = facing.draw(seed, &mut simulations).expect("facing draw");
            assert_eq!(drawn.target, kind);
            let angle = scenario::open_side_angle_deg(kind, &drawn.target_pose, &hand);
            assert!(
                angle <= scenario::FACING_CONE_DEG,
                "{kind} seed {seed}: open side {angle:.1}° from the hand"
            );
            let drawn = random.draw(seed, &mut simulations).expect("random draw");
            let angle = scenario::open_side_angle_deg(kind, &drawn.target_pose, &hand);
            random_outside += usize::from(angle > scenario::FACING_CONE_DEG);
        }
    }
    assert!(
        random_outside >= 8,
        "{random_outside} of 24 random draws outside the cone"
    );
    for cone in [0.0, -5.0, 181.0, f64::NAN] {
        let mut bad = spec("facing");
        bad.facing_cone_deg = Some(cone);
        let error = bad.validate().expect_err("a cone outside (0, 180]");
        assert!(error.to_string().contains("facing_cone_deg"), "{error}");
    }
}

/// Under `route = "cartesian"` the scripted controller's command is a function of the state:
/// a controller that has driven the arm for 120 decisions and a fresh one asked at the same
/// state command the same. Under the default route the fresh one plans anew from there, so
/// that its memory matters.
#[test]
fn the_cartesian_route_commands_from_the_state_alone() {
    use capture_sim::task::scripted::Route;
    let mut config = TaskConfig::default();
    config.action.arm = capture_sim::task::action::ArmAction::GraspTwist;
    config.scripted.route = Route::Cartesian;
    let controller = ScriptedController::default();
    let mut env = CaptureEnv::new(config).expect("env");
    env.reset(3, &spec("facing-plate")).expect("reset");
    let mut driving = ScriptedState::default();
    let start = env.step(&[0.0; ACT_DIM]).expect("step").info.d_p;
    for _ in 0..120 {
        let action = controller.act(&env, &mut driving);
        let result = env.step(&action).expect("step");
        assert!(
            result.info.end.is_none(),
            "ended early: {:?}",
            result.info.end
        );
    }
    let driven = controller.act(&env, &mut driving);
    let fresh = controller.act(&env, &mut ScriptedState::default());
    assert_eq!(driven, fresh);
    let moved = env.step(&driven).expect("step").info.d_p;
    assert!(moved < start - 0.2, "d_p {start:.3} -> {moved:.3}");
}

/// A clearance that is negative, not finite or wider than the arm could keep is a clear
/// error when the environment is made.
#[test]
fn a_clearance_outside_its_range_is_refused() {
    for clearance in [-0.01, f64::NAN, 0.6] {
        let mut config = TaskConfig::default();
        config.scripted.clearance = clearance;
        let error = CaptureEnv::new(config).expect_err("bad clearance");
        assert!(
            error.to_string().contains("task.scripted.clearance"),
            "{error}"
        );
    }
    let mut config = TaskConfig::default();
    config.scripted.clearance = 0.08;
    assert!(CaptureEnv::new(config).is_ok());
}

/// The base joint's range is the task's `base_range_deg`. On this `facing-plate` pose the
/// memoryless Cartesian law turns the base towards the target the short way: with the arm's
/// ±180° it stalls against the stop until the time limit, and with ±270° it goes on past 180°
/// and captures.
#[test]
fn a_wider_base_range_lets_the_arm_turn_past_the_stop() {
    use capture_sim::task::scripted::{FinalApproach, Route};
    let run = |base_range_deg: f64| {
        let mut config = TaskConfig::default();
        config.action.arm = capture_sim::task::action::ArmAction::GraspTwist;
        config.action.max_linear_speed = 0.6;
        config.action.max_angular_speed = 1.5;
        config.action.damping = 0.01;
        config.scripted.route = Route::Cartesian;
        config.scripted.final_approach = FinalApproach::Funnel;
        config.base_range_deg = base_range_deg;
        let mut env = CaptureEnv::new(config).expect("env");
        env.reset(1_563_776_697_997_625_024, &spec("facing-plate"))
            .expect("reset");
        let controller = ScriptedController::default();
        let mut state = ScriptedState::default();
        let mut largest_base = f64::NEG_INFINITY;
        loop {
            let action = controller.act(&env, &mut state);
            let result = env.step(&action).expect("step");
            let base = env.physics().expect("physics").joint_positions()[0];
            largest_base = largest_base.max(base);
            if let Some(end) = result.info.end {
                return (end, largest_base);
            }
        }
    };
    let pi = std::f64::consts::PI;
    let (end, largest) = run(180.0);
    assert_eq!(
        end,
        EndReason::TimeLimit,
        "±180°: largest base angle {largest:.3}"
    );
    assert!(largest > pi - 0.02 && largest < pi + 0.02, "{largest}");
    let (end, largest) = run(270.0);
    assert_eq!(
        end,
        EndReason::Success,
        "±270°: largest base angle {largest:.3}"
    );
    assert!(largest > pi + 0.05, "{largest}");
    let config = TaskConfig {
        base_range_deg: 400.0,
        ..TaskConfig::default()
    };
    let error = CaptureEnv::new(config).expect_err("beyond a full turn");
    assert!(error.to_string().contains("task.base_range_deg"), "{error}");
}
