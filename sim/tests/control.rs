//! The control tasks: determinism, finite observations, truncation vs termination.

use capture_sim::control::reacher::{REACHER_ACT_DIM, REACHER_OBS_DIM};
use capture_sim::control::{ApproachEnv, Environment, Reacher, ReacherConfig, Transition};
use capture_sim::task::{TaskConfig, scenario};

/// A fixed pseudo-random action sequence in [−1, 1].
fn action(step: usize, dim: usize) -> Vec<f32> {
    (0..dim)
        .map(|k| (((step * 7 + k * 13) % 17) as f32 / 8.0) - 1.0)
        .collect()
}

/// The default task with a 1 s time limit (20 control periods), on `fig11`.
fn one_second_of_fig11() -> (TaskConfig, capture_sim::task::ScenarioSpec) {
    let config = TaskConfig {
        time_limit_s: 1.0,
        ..TaskConfig::default()
    };
    (config, scenario::find("fig11", &[]).expect("fig11"))
}

fn rollout(env: &mut dyn Environment, seed: u64, steps: usize) -> (Vec<f32>, Vec<Transition>) {
    let first = env.reset(seed).expect("reset");
    let mut out = Vec::new();
    for step in 0..steps {
        let t = env.step(&action(step, env.act_dim())).expect("step");
        let done = t.done();
        out.push(t);
        if done {
            break;
        }
    }
    (first, out)
}

#[test]
fn reacher_is_deterministic_for_a_seed() {
    let mut a = Reacher::new(ReacherConfig::default()).expect("reacher");
    let mut b = Reacher::new(ReacherConfig::default()).expect("reacher");
    let (first_a, run_a) = rollout(&mut a, 7, 50);
    let (first_b, run_b) = rollout(&mut b, 7, 50);
    assert_eq!(first_a, first_b);
    assert_eq!(run_a, run_b);
    let (first_c, _) = rollout(&mut b, 8, 1);
    assert_ne!(first_a, first_c, "another seed draws another target");
}

#[test]
fn reacher_observations_are_finite_and_rewards_negative() {
    let mut env = Reacher::new(ReacherConfig::default()).expect("reacher");
    assert_eq!(env.obs_dim(), REACHER_OBS_DIM);
    assert_eq!(env.act_dim(), REACHER_ACT_DIM);
    for seed in 0..5 {
        let (first, run) = rollout(&mut env, seed, 50);
        assert_eq!(first.len(), REACHER_OBS_DIM);
        let target = env.target();
        assert!(target[0].hypot(target[1]) < 0.2);
        for t in &run {
            assert_eq!(t.observation.len(), REACHER_OBS_DIM);
            assert!(t.observation.iter().all(|v| v.is_finite()));
            assert!(t.reward < 0.0 && t.reward > -3.0, "reward {}", t.reward);
        }
    }
}

#[test]
fn reacher_time_limit_truncates_and_never_terminates() {
    let mut env = Reacher::new(ReacherConfig::default()).expect("reacher");
    let (_, run) = rollout(&mut env, 3, 100);
    assert_eq!(run.len(), 50, "50 control steps of 20 ms");
    assert!(run.iter().all(|t| !t.terminated));
    assert!(run[..49].iter().all(|t| !t.truncated));
    assert!(run[49].truncated);
    assert!(
        env.step(&[0.0, 0.0]).is_err(),
        "stepping a finished episode fails"
    );
    env.reset(4).expect("reset after the end");
    assert!(env.step(&[0.0, 0.0]).is_ok());
}

#[test]
fn reacher_rejects_bad_actions() {
    let mut env = Reacher::new(ReacherConfig::default()).expect("reacher");
    env.reset(0).expect("reset");
    assert!(env.step(&[0.0]).is_err());
    assert!(env.step(&[f32::NAN, 0.0]).is_err());
}

#[test]
fn approach_stage_truncates_at_its_time_limit_and_is_deterministic() {
    let (config, spec) = one_second_of_fig11();
    let mut a = ApproachEnv::new(config.clone(), spec.clone()).expect("env");
    let mut b = ApproachEnv::new(config, spec).expect("env");
    assert!(a.capture_env().config().approach_only);
    let zero = |_: usize| vec![0.0f32; 14];
    let run = |env: &mut ApproachEnv| {
        let first = env.reset(1).expect("reset");
        let steps: Vec<Transition> = (0..20).map(|k| env.step(&zero(k)).expect("step")).collect();
        (first, steps)
    };
    let (first_a, run_a) = run(&mut a);
    let (first_b, run_b) = run(&mut b);
    assert_eq!(first_a, first_b);
    assert_eq!(run_a, run_b);
    assert!(
        run_a
            .iter()
            .all(|t| t.observation.iter().all(|v| v.is_finite()))
    );
    assert!(run_a[..19].iter().all(|t| !t.done()));
    let last = &run_a[19];
    assert!(
        last.truncated && !last.terminated,
        "the time limit is not a termination"
    );
    assert_eq!(last.success, Some(false));
    assert_eq!(a.success_bonus(20), 0.0);
    assert!(a.success_bonus(0) > 0.0);
}

/// With `approach_only`, the scripted controller's approach ends in a success termination at
/// the switch to enclosing, with the bonus for the steps it left unused.
#[test]
fn approach_only_terminates_with_success_at_the_switch() {
    use capture_sim::task::scripted::{ScriptedController, ScriptedState};
    let spec = scenario::find("fig11", &[]).expect("fig11");
    let mut env = ApproachEnv::new(TaskConfig::default(), spec).expect("env");
    env.reset(0).expect("reset");
    let controller = ScriptedController::default();
    let mut state = ScriptedState::default();
    let mut steps = 0;
    let last = loop {
        let action = controller.act(env.capture_env(), &mut state);
        let t = env.step(&action).expect("step");
        steps += 1;
        if t.done() {
            break t;
        }
    };
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.success, Some(true));
    let bonus = env.success_bonus(steps);
    assert!(
        last.reward > bonus,
        "reward {} bonus {bonus} steps {steps}",
        last.reward
    );
    eprintln!("fig11 approach reached in {steps} control steps");
}

/// The approach task's demonstration is the scripted controller's action: stepping with it,
/// one decision held for four periods in the joint-speed action space (the setting of the
/// learning experiments), reaches the switch; the next episode plans afresh and gets there
/// again. The reacher has no demonstrator.
#[test]
fn demonstrations_reach_the_switch_with_held_joint_speeds() {
    let spec = scenario::find("fig11", &[]).expect("fig11");
    let mut config = TaskConfig::default();
    config.action.arm = capture_sim::task::action::ArmAction::JointVelocity;
    let mut env = ApproachEnv::new(config, spec)
        .expect("env")
        .with_action_repeat(4)
        .expect("repeat");
    let mut lengths = Vec::new();
    for episode in 0..2 {
        env.reset(episode).expect("reset");
        let mut decisions = 0;
        let last = loop {
            let action = env
                .demonstration()
                .expect("the approach has a demonstrator");
            assert_eq!(action.len(), env.act_dim());
            assert!(action.iter().all(|a| a.is_finite() && a.abs() <= 1.0));
            let t = env.step(&action).expect("step");
            decisions += 1;
            if t.done() {
                break t;
            }
        };
        assert_eq!(last.success, Some(true), "episode {episode}: {last:?}");
        assert!(last.terminated && !last.truncated);
        lengths.push(decisions);
    }
    assert!(lengths[0] < env.max_steps(), "{lengths:?}");
    assert_eq!(lengths[0], lengths[1], "fig11 is one fixed scenario");
    eprintln!("demonstrated approach: {lengths:?} decisions");
    let mut reacher = Reacher::new(ReacherConfig::default()).expect("reacher");
    reacher.reset(0).expect("reset");
    assert_eq!(reacher.demonstration(), None);
}

/// One step with the action held for n control periods is n plain steps: the same final
/// observation, the rewards summed, and the time limit still a truncation, reached after
/// ⌈max/n⌉ decisions.
#[test]
fn action_repeat_is_n_plain_steps_with_their_rewards_summed() {
    let (config, spec) = one_second_of_fig11();
    let mut plain = ApproachEnv::new(config.clone(), spec.clone()).expect("env");
    let mut held = ApproachEnv::new(config, spec.clone())
        .expect("env")
        .with_action_repeat(3)
        .expect("repeat 3");
    assert_eq!(plain.max_steps(), 20);
    assert_eq!(held.max_steps(), 7, "20 periods in decisions of 3");
    plain.reset(5).expect("reset");
    held.reset(5).expect("reset");
    let action = |k: usize| {
        (0..14)
            .map(|i| 0.2 * (((k * 7 + i * 3) % 11) as f32 / 5.0 - 1.0))
            .collect::<Vec<f32>>()
    };
    for k in 0..7 {
        let mut reward = 0.0;
        let mut last = None;
        for _ in 0..3 {
            let t = plain.step(&action(k)).expect("plain step");
            reward += t.reward;
            let done = t.done();
            last = Some(t);
            if done {
                break;
            }
        }
        let last = last.expect("at least one step");
        let t = held.step(&action(k)).expect("held step");
        assert_eq!(t.observation, last.observation, "decision {k}");
        assert!((t.reward - reward).abs() < 1e-9, "decision {k}");
        assert_eq!(
            (t.terminated, t.truncated),
            (last.terminated, last.truncated)
        );
        if k < 6 {
            assert!(!t.done(), "decision {k} ends early");
        } else {
            assert!(
                t.truncated && !t.terminated,
                "the 7th decision hits the limit"
            );
        }
    }
    assert!(
        ApproachEnv::new(TaskConfig::default(), spec)
            .expect("env")
            .with_action_repeat(0)
            .is_err()
    );
}

/// The approach error read from the observation is the d_c + o_p the environment measures,
/// and its goal errors the measured d_p and o_p.
#[test]
fn approach_error_of_the_observation_is_the_measured_one() {
    use capture_sim::control::approach::approach_error;
    use capture_sim::task::CaptureEnv;
    use capture_sim::task::config::CorridorMeasure;
    for measure in [CorridorMeasure::Goal, CorridorMeasure::Path] {
        let mut config = TaskConfig {
            approach_only: true,
            ..TaskConfig::default()
        };
        config.reward.corridor_measure = measure;
        let reward = config.reward.clone();
        let spec = scenario::find("fig11", &[]).expect("fig11");
        let approach = ApproachEnv::new(config.clone(), spec.clone()).expect("approach env");
        let mut env = CaptureEnv::new(config).expect("env");
        env.reset(2, &spec).expect("reset");
        for step in 0..10 {
            let result = env.step(&action(step, 14)).expect("step");
            let measured = result.info.d_c + result.info.o_p;
            let read = approach_error(&result.observation, &reward);
            assert!(
                (read - measured).abs() < 1e-4,
                "{measure:?}, step {step}: read {read}, measured {measured}"
            );
            let (d_p, o_p) = approach
                .goal_errors(&result.observation)
                .expect("the approach has a goal");
            assert!((d_p - result.info.d_p).abs() < 1e-4, "step {step}: d_p");
            assert!((o_p - result.info.o_p).abs() < 1e-4, "step {step}: o_p");
        }
    }
    let mut reacher = Reacher::new(ReacherConfig::default()).expect("reacher");
    let first = reacher.reset(0).expect("reset");
    assert_eq!(reacher.goal_errors(&first), None);
}

/// The progress term adds w·(e(s) − e(s′)) to each reward and telescopes over the episode.
#[test]
fn progress_reward_pays_the_net_progress() {
    use capture_sim::control::approach::approach_error;
    let (config, spec) = one_second_of_fig11();
    let reward = config.reward.clone();
    let w = 20.0;
    let mut plain = ApproachEnv::new(config.clone(), spec.clone())
        .expect("env")
        .with_action_repeat(2)
        .expect("repeat");
    let mut shaped = ApproachEnv::new(config, spec.clone())
        .expect("env")
        .with_action_repeat(2)
        .expect("repeat")
        .with_progress_reward(w)
        .expect("weight");
    let first = plain.reset(8).expect("reset");
    assert_eq!(shaped.reset(8).expect("reset"), first);
    let (e0, mut previous, mut extra) = (
        approach_error(&first, &reward),
        approach_error(&first, &reward),
        0.0,
    );
    let mut last = first;
    for step in 0..10 {
        let a = plain.step(&action(step, 14)).expect("plain");
        let b = shaped.step(&action(step, 14)).expect("shaped");
        assert_eq!(a.observation, b.observation);
        let e = approach_error(&b.observation, &reward);
        assert!(((b.reward - a.reward) - w * (previous - e)).abs() < 1e-9);
        extra += b.reward - a.reward;
        previous = e;
        let done = b.done();
        last = b.observation;
        if done {
            break;
        }
    }
    let net = w * (e0 - approach_error(&last, &reward));
    assert!((extra - net).abs() < 1e-9, "extra {extra}, net {net}");
    assert!(extra.abs() > 1e-6, "the arm moved, so the term is not zero");
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let env = ApproachEnv::new(TaskConfig::default(), spec.clone()).expect("env");
        assert!(env.with_progress_reward(bad).is_err(), "weight {bad}");
    }
}
