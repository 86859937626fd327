//! The two options a residual policy starts with: a constant policy head
//! (`OacConfig::initial_log_std`) and a critic burn-in (`OacConfig::critic_burn_in_updates`),
//! in the candle learner and the fused one alike.

use candle_core::{Device, Tensor};
use capture_agent::bench::random_batch;
use capture_agent::weights::{self, learner_tensor_names};
use capture_agent::{CAPTURE_DIMS, FusedLearner, Learner, OacConfig};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn config() -> OacConfig {
    OacConfig {
        hidden_sizes: [32, 24],
        initial_log_std: Some(-1.0),
        critic_burn_in_updates: 3,
        ..OacConfig::oac_reference()
    }
}

/// Copies of a learner's tensors (a variable's tensor shares the storage its updates write).
fn snapshot(
    varmap: &candle_nn::VarMap,
) -> Result<Vec<(String, Tensor)>, Box<dyn std::error::Error>> {
    Ok(weights::collect(varmap, &learner_tensor_names())?
        .into_iter()
        .map(|(name, t)| Ok((name, t.copy()?)))
        .collect::<Result<_, candle_core::Error>>()?)
}

/// The tensors whose names start with `prefix`.
fn pick<'a>(all: &'a [(String, Tensor)], prefix: &str) -> Vec<&'a Tensor> {
    all.iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .map(|(_, t)| t)
        .collect()
}

fn max_change(before: &[&Tensor], after: &[&Tensor]) -> Result<f32, candle_core::Error> {
    let mut largest = 0.0f32;
    for (a, b) in before.iter().zip(after) {
        largest = largest.max((*a - *b)?.abs()?.max_all()?.to_scalar::<f32>()?);
    }
    Ok(largest)
}

/// With `initial_log_std` the untrained policy acts exactly 0 in every state, and its
/// log σ_T is the given value there.
#[test]
fn a_constant_head_makes_the_untrained_policy_act_zero() -> TestResult {
    let learner = Learner::new(&config(), CAPTURE_DIMS, &Device::Cpu)?;
    let batch = random_batch(CAPTURE_DIMS, 16, 4)?;
    let actor = learner.actor(0)?;
    let actions = actor.deterministic(&batch.obs)?;
    assert_eq!(actions.len(), 16 * CAPTURE_DIMS.act_dim);
    assert!(actions.iter().all(|a| *a == 0.0), "{actions:?}");
    let obs = Tensor::from_vec(batch.obs.clone(), (16, CAPTURE_DIMS.obs_dim), &Device::Cpu)?;
    let out = learner.policy().forward(&obs)?;
    let log_std = out.log_std.flatten_all()?.to_vec1::<f32>()?;
    assert!(
        log_std.iter().all(|v| (*v + 1.0).abs() < 1e-6),
        "{log_std:?}"
    );
    // Without it the head is drawn like the other layers.
    let drawn = Learner::new(
        &OacConfig {
            initial_log_std: None,
            ..config()
        },
        CAPTURE_DIMS,
        &Device::Cpu,
    )?;
    assert!(
        drawn
            .actor(0)?
            .deterministic(&batch.obs)?
            .iter()
            .any(|a| *a != 0.0)
    );
    Ok(())
}

/// During the burn-in only the critics learn; afterwards the policy and α learn too. The
/// fused learner does the same updates as the candle one throughout.
#[test]
fn the_critic_burn_in_holds_the_policy_and_alpha() -> TestResult {
    let cfg = config();
    let mut reference = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let mut fused = FusedLearner::from_learner(&reference)?;
    let batch = random_batch(CAPTURE_DIMS, 32, 5)?;
    let start = snapshot(reference.varmap())?;
    let alpha = reference.alpha()?;
    for step in 0..cfg.critic_burn_in_updates {
        reference.update(&batch)?;
        let metrics = fused.update(&batch)?;
        assert!(metrics.critic_loss.is_finite(), "step {step}");
    }
    let burnt_in = snapshot(reference.varmap())?;
    assert_eq!(
        max_change(&pick(&start, "policy."), &pick(&burnt_in, "policy."))?,
        0.0
    );
    assert!(max_change(&pick(&start, "q1."), &pick(&burnt_in, "q1."))? > 0.0);
    assert!(max_change(&pick(&start, "q2_target."), &pick(&burnt_in, "q2_target."))? > 0.0);
    assert_eq!(reference.alpha()?, alpha);
    assert_eq!(fused.alpha(), alpha);
    let fused_burnt_in = fused.tensors()?;
    assert!(max_change(&pick(&burnt_in, ""), &pick(&fused_burnt_in, ""))? < 1e-4);

    reference.update(&batch)?;
    fused.update(&batch)?;
    let after = snapshot(reference.varmap())?;
    assert!(max_change(&pick(&burnt_in, "policy."), &pick(&after, "policy."))? > 0.0);
    assert_ne!(reference.alpha()?, alpha);
    assert!(max_change(&pick(&after, ""), &pick(&fused.tensors()?, ""))? < 1e-4);
    Ok(())
}

/// A log σ_T outside the clamp, or not finite, is a config error.
#[test]
fn a_bad_initial_log_std_is_refused() {
    for v in [f64::NAN, 5.0, -25.0] {
        let cfg = OacConfig {
            initial_log_std: Some(v),
            ..config()
        };
        let error = cfg.validate().expect_err("bad initial_log_std");
        assert!(error.to_string().contains("initial_log_std"), "{error}");
        assert!(Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu).is_err());
    }
}

/// The action penalty λ_a mean ‖a‖² is in the policy loss of both learners alike, and it pulls
/// the deterministic action towards 0 (the base of a residual space).
#[test]
fn the_action_penalty_pulls_the_policy_to_zero() -> TestResult {
    let batch = random_batch(CAPTURE_DIMS, 32, 6)?;
    let mean_action = |penalty: f64| -> Result<f64, Box<dyn std::error::Error>> {
        // A fast policy and a negligible entropy term, so that 60 updates show the pull.
        let cfg = OacConfig {
            initial_log_std: None,
            critic_burn_in_updates: 0,
            action_penalty: penalty,
            policy_lr: 3e-3,
            initial_alpha: 1e-6,
            ..config()
        };
        let mut reference = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
        let mut fused = FusedLearner::from_learner(&reference)?;
        for step in 0..60 {
            let want = reference.update(&batch)?;
            let got = fused.update(&batch)?;
            let gap = (want.policy_loss - got.policy_loss).abs();
            assert!(
                gap < 1e-3 * (1.0 + want.policy_loss.abs()),
                "step {step}: {want:?} {got:?}"
            );
        }
        assert!(
            max_change(
                &pick(
                    &weights::collect(reference.varmap(), &learner_tensor_names())?,
                    ""
                ),
                &pick(&fused.tensors()?, "")
            )? < 1e-3
        );
        let actions = reference.actor(0)?.deterministic(&batch.obs)?;
        Ok(actions.iter().map(|a| f64::from(a.abs())).sum::<f64>() / actions.len() as f64)
    };
    let (free, pulled) = (mean_action(0.0)?, mean_action(100.0)?);
    assert!(
        pulled < 0.5 * free,
        "mean |a|: {pulled} with the penalty, {free} without"
    );
    let bad = OacConfig {
        action_penalty: -1.0,
        ..config()
    };
    assert!(bad.validate().is_err());
    Ok(())
}
