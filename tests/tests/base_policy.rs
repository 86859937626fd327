//! A policy trained as a residual on a frozen network (`ActorConfig::base_policy`, `capture
//! train --base-policy`): the pair acts clamp(tanh μ_base + k·a, −1, 1), a policy whose output
//! layer starts at zero (`OacConfig::initial_log_std`) acts exactly as its base on real
//! observations and in held-out episodes, an actor on a base streams the policy's own action
//! (the residual) with a label of 0 (the base's action), and a base beside the scripted
//! controller's demonstrations or roll-ins is a config error before anything runs.

use std::path::PathBuf;

use capture_actor::config::LabelRows;
use capture_actor::evaluation::{HeldOut, score_weights};
use capture_actor::policy::{BasePolicy, BasePolicyConfig, DeterministicPolicy};
use capture_actor::{ActorConfig, ActorError, ActorStatus};
use capture_agent::{Dims, Learner, OacConfig};
use capture_planner::PlannerKind;
use capture_sim::AnalyticPlanner;
use capture_sim::task::{ACT_DIM, CaptureEnv, OBS_DIM, TaskConfig, scenario};
use std::sync::Arc;
use tokio::sync::watch;

const DIMS: Dims = Dims {
    obs_dim: OBS_DIM,
    act_dim: ACT_DIM,
};

/// The shipped DART clone: a real base network of the grasp-twist space.
fn clone_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../policies/bc-twist-dart/learner.safetensors")
}

fn base_config(scale: f64) -> BasePolicyConfig {
    BasePolicyConfig {
        weights: clone_path(),
        hidden_sizes: [256, 256],
        scale,
        action_repeat: 1,
    }
}

/// A fresh learner's blob whose policy head is zero (μ_T ≡ 0, so tanh μ_T ≡ 0), or drawn.
fn fresh_blob(zero_head: bool) -> Vec<u8> {
    let cfg = OacConfig {
        initial_log_std: zero_head.then_some(-2.0),
        seed: 3,
        ..OacConfig::oac_reference()
    };
    let learner = Learner::new(&cfg, DIMS, &candle_core::Device::Cpu).expect("learner");
    learner.to_bytes().expect("blob")
}

/// Observations of a few held-out poses of each target type, as the environment gives them.
fn observations(task: &TaskConfig) -> Vec<f32> {
    let mut rows = Vec::new();
    for (k, name) in [
        "random-satellite",
        "random-plate",
        "random-rod",
        "random-irregular",
    ]
    .into_iter()
    .enumerate()
    {
        let spec = scenario::find(name, &[]).expect("scenario");
        let mut env =
            CaptureEnv::with_planner(task.clone(), Arc::new(AnalyticPlanner)).expect("env");
        rows.extend(env.reset(11 + k as u64, &spec).expect("reset"));
    }
    rows
}

fn grasp_twist_task() -> TaskConfig {
    let mut task = TaskConfig::default();
    task.action.arm = capture_sim::task::action::ArmAction::GraspTwist;
    task
}

#[test]
fn a_residual_composes_with_its_base_and_a_zero_one_is_the_base() {
    let task = grasp_twist_task();
    let obs = observations(&task);
    let rows = obs.len() / OBS_DIM;
    let base_alone = DeterministicPolicy::from_bytes(
        std::fs::read(clone_path()).expect("clone"),
        &OacConfig::oac_reference(),
        DIMS,
    )
    .expect("clone policy")
    .act(&obs)
    .expect("base actions");
    assert_eq!(base_alone.len(), rows * ACT_DIM);
    assert!(base_alone.iter().any(|a| a.abs() > 0.05), "{base_alone:?}");

    // μ_T ≡ 0: the pair acts as its base, to the bit.
    let on_base =
        DeterministicPolicy::from_bytes(fresh_blob(true), &OacConfig::oac_reference(), DIMS)
            .expect("policy")
            .on_base(BasePolicy::load(&base_config(0.2)).expect("base"));
    assert_eq!(on_base.act(&obs).expect("actions"), base_alone);

    // A drawn policy moves every action by k·tanh μ_T, clamped to the range.
    let drawn = fresh_blob(false);
    let residual =
        DeterministicPolicy::from_bytes(drawn.clone(), &OacConfig::oac_reference(), DIMS)
            .expect("policy")
            .act(&obs)
            .expect("residual");
    let k = 0.5f32;
    let pair = DeterministicPolicy::from_bytes(drawn, &OacConfig::oac_reference(), DIMS)
        .expect("policy")
        .on_base(BasePolicy::load(&base_config(k as f64)).expect("base"))
        .act(&obs)
        .expect("pair");
    let mut moved = 0;
    for ((pair, base), r) in pair.iter().zip(&base_alone).zip(&residual) {
        let want = (base + k * r).clamp(-1.0, 1.0);
        assert!((pair - want).abs() < 1e-6, "{pair} vs {want}");
        moved += usize::from((pair - base).abs() > 1e-4);
    }
    assert!(moved > rows * ACT_DIM / 2, "only {moved} entries moved");
}

#[test]
fn a_base_that_cannot_be_used_is_a_clear_error() {
    for scale in [0.0, -0.1, 2.5, f64::NAN] {
        let error = BasePolicy::load(&base_config(scale)).expect_err("bad scale");
        assert!(error.to_string().contains("scale"), "{error}");
    }
    let missing = BasePolicyConfig {
        weights: PathBuf::from("/nonexistent/learner.safetensors"),
        ..base_config(0.2)
    };
    let error = BasePolicy::load(&missing).expect_err("missing file");
    assert!(error.to_string().contains("cannot read"), "{error}");
    let wrong_sizes = BasePolicyConfig {
        hidden_sizes: [64, 64],
        ..base_config(0.2)
    };
    let error = BasePolicy::load(&wrong_sizes).expect_err("wrong sizes");
    assert!(
        error.to_string().contains("not a usable base policy"),
        "{error}"
    );
}

/// Held-out episodes of a zero residual on the clone end exactly as the clone's own.
#[test]
fn held_out_episodes_of_a_zero_residual_are_the_bases() {
    let task = grasp_twist_task();
    let held_out = HeldOut::of_set("all", 1, 1).expect("held out");
    let planner: Arc<dyn capture_sim::CapturePlanner> = Arc::new(AnalyticPlanner);
    let oac = OacConfig::oac_reference();
    let base = score_weights(
        std::fs::read(clone_path()).expect("clone"),
        &oac,
        None,
        "clone",
        &task,
        planner.clone(),
        &held_out,
    )
    .expect("clone evaluation");
    let pair = score_weights(
        fresh_blob(true),
        &oac,
        Some(&base_config(0.2)),
        "pair",
        &task,
        planner,
        &held_out,
    )
    .expect("pair evaluation");
    assert_eq!(base.targets.len(), 4);
    for (a, b) in base.targets.iter().zip(&pair.targets) {
        assert_eq!(a.scenario, b.scenario);
        assert_eq!(a.successes, b.successes, "{}", a.scenario);
    }
    assert_eq!(base.episodes.len(), 4);
    assert_eq!(
        serde_json::to_value(&base.episodes).expect("json"),
        serde_json::to_value(&pair.episodes).expect("json")
    );
}

#[tokio::test]
async fn a_base_beside_the_scripted_controller_is_refused() {
    for config in [
        ActorConfig {
            demonstrators: 1,
            ..ActorConfig::default()
        },
        ActorConfig {
            expert_labels: true,
            label_rows: LabelRows::Expert,
            ..ActorConfig::default()
        },
        ActorConfig {
            roll_in_steps: 100,
            ..ActorConfig::default()
        },
    ] {
        let config = ActorConfig {
            base_policy: Some(base_config(0.2)),
            task: grasp_twist_task(),
            ..config
        };
        let (status, _) = watch::channel(ActorStatus::default());
        let error = capture_actor::run(config, status, std::future::pending())
            .await
            .expect_err("refused");
        assert!(
            matches!(&error, ActorError::Config(m) if m.contains("base_policy")),
            "{error}"
        );
    }
}

/// An actor on the clone, with labels, acting randomly (the warm-up: no learner publishes):
/// every row in a real replay server holds the drawn residual (uniform in [−1, 1], not the
/// clamped sum the environment applied) and the label 0 with the arm entries weighed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_on_a_base_streams_residuals_labelled_zero() {
    let replay = capture_tests::test_replay(capture_agent::expert_extras_dim(DIMS));
    let steps = 300u64;
    let config = ActorConfig {
        envs: 2,
        threads: 1,
        expert_labels: true,
        base_policy: Some(base_config(0.2)),
        task: grasp_twist_task(),
        scenario: "random".into(),
        planner: PlannerKind::Analytic,
        max_env_steps: Some(steps),
        ..ActorConfig::default()
    };
    let (cluster, stop, mut client) =
        capture_tests::actors_into_replay(replay.clone(), vec![config]).await;
    assert_eq!(client.info().await.expect("info").size, steps);
    let batch = capture_tests::sample_transitions(&mut client, &replay, 1_000).await;
    let extras = batch.extras_dim;
    let rows = batch.count();
    let base = BasePolicy::load(&base_config(0.2))
        .expect("base")
        .compose(&batch.obs, &vec![0.0; rows * ACT_DIM])
        .expect("base actions");
    // The environment applied clamp(base + 0.2·a), within 0.2 of the base: a stored entry
    // farther from the base's action is the residual a itself.
    let mut beyond_the_base = 0;
    for i in 0..rows {
        let action = &batch.action[i * ACT_DIM..(i + 1) * ACT_DIM];
        let row = &batch.extras[i * extras..(i + 1) * extras];
        assert!(
            action.iter().all(|a| (-1.0..=1.0).contains(a)),
            "{action:?}"
        );
        assert!(row[..ACT_DIM].iter().all(|&l| l == 0.0), "label {row:?}");
        assert!(
            row[ACT_DIM..ACT_DIM + 6].iter().all(|&w| w == 1.0),
            "weights {row:?}"
        );
        beyond_the_base += action
            .iter()
            .zip(&base[i * ACT_DIM..(i + 1) * ACT_DIM])
            .filter(|(a, b)| (*a - *b).abs() > 0.25)
            .count();
    }
    assert!(
        beyond_the_base > rows * ACT_DIM / 4,
        "{beyond_the_base} of {} entries beyond 0.25 of the base",
        rows * ACT_DIM
    );
    stop.fire();
    cluster.join().await.expect("the cluster stops cleanly");
}

/// With an action repeat of 3 the evaluation policy decides its residual at periods 0 and 3
/// of an episode and holds it, while the base acts on every period's observation; a reset
/// starts a decision again.
#[test]
fn an_action_repeat_holds_the_residual_and_not_the_base() {
    use capture_sim::task::evaluate::Controller;
    let task = grasp_twist_task();
    let config = BasePolicyConfig {
        action_repeat: 3,
        ..base_config(0.5)
    };
    let drawn = fresh_blob(false);
    let residual_of = |obs: &[f32]| {
        DeterministicPolicy::from_bytes(drawn.clone(), &OacConfig::oac_reference(), DIMS)
            .expect("policy")
            .act(obs)
            .expect("residual")
    };
    let base = BasePolicy::load(&config).expect("base");
    let mut pair =
        DeterministicPolicy::from_bytes(drawn.clone(), &OacConfig::oac_reference(), DIMS)
            .expect("policy")
            .on_base(BasePolicy::load(&config).expect("base"));
    let spec = scenario::find("random-plate", &[]).expect("scenario");
    let mut env = CaptureEnv::with_planner(task, Arc::new(AnalyticPlanner)).expect("env");
    for episode in 0..2u64 {
        let mut obs = env.reset(5 + episode, &spec).expect("reset");
        pair.reset();
        let mut decided = Vec::new();
        for period in 0..7 {
            if period % 3 == 0 {
                decided = residual_of(&obs);
            }
            let action = Controller::act(&mut pair, &env, &obs).expect("act");
            assert_eq!(
                action,
                base.compose(&obs, &decided).expect("compose"),
                "period {period}"
            );
            if period % 3 != 0 {
                assert_ne!(
                    action,
                    base.compose(&obs, &residual_of(&obs)).expect("compose"),
                    "period {period} decided afresh"
                );
            }
            obs = env.step(&action).expect("step").observation;
        }
    }
}

/// An actor on the clone with an action repeat of 5 stores one transition per decision: two
/// environments for 150 periods each make 60 rows, and each row's next observation is the
/// observation of the same environment's next decision, so the rows chain (all but the last
/// decision of each environment).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_actor_with_an_action_repeat_stores_one_row_per_decision() {
    let replay = capture_tests::test_replay(0);
    let config = ActorConfig {
        envs: 2,
        threads: 1,
        base_policy: Some(BasePolicyConfig {
            action_repeat: 5,
            ..base_config(0.2)
        }),
        task: grasp_twist_task(),
        scenario: "random".into(),
        planner: PlannerKind::Analytic,
        max_env_steps: Some(300),
        ..ActorConfig::default()
    };
    let (cluster, stop, mut client) =
        capture_tests::actors_into_replay(replay.clone(), vec![config]).await;
    assert_eq!(client.info().await.expect("info").size, 60);
    let batch = capture_tests::sample_transitions(&mut client, &replay, 2_000).await;
    let rows: Vec<usize> = (0..batch.count()).collect();
    let obs = |i: usize| &batch.obs[i * OBS_DIM..(i + 1) * OBS_DIM];
    let next = |i: usize| &batch.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM];
    let mut distinct: Vec<usize> = Vec::new();
    for &i in &rows {
        if !distinct.iter().any(|&j| obs(j) == obs(i)) {
            distinct.push(i);
        }
    }
    assert_eq!(distinct.len(), 60, "the draws cover every row");
    let chained = distinct
        .iter()
        .filter(|&&i| distinct.iter().any(|&j| obs(j) == next(i)))
        .count();
    let ended = distinct
        .iter()
        .filter(|&&i| batch.terminated[i] > 0.5 || batch.truncated[i] > 0.5)
        .count();
    assert!(
        chained + ended >= 58,
        "{chained} rows chain, {ended} end an episode"
    );
    stop.fire();
    cluster.join().await.expect("the cluster stops cleanly");
}
