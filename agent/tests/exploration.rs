//! Optimistic exploration: KL budget, first-order improvement of Q_UB, SAC equivalence at
//! β_UB = δ = 0, and the zero-gradient guard.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use capture_agent::critic::Critic;
use capture_agent::exploration::{
    GRAD_NORM_EPS, kl_same_covariance, optimistic_action, shifted_mean, upper_bound,
};
use capture_agent::noise::standard_normal;
use capture_agent::policy::Policy;
use capture_agent::weights::{self, POLICY, Q1, Q2};
use capture_agent::{Actor, CAPTURE_DIMS, Learner, OacConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

type TestResult = Result<(), Box<dyn std::error::Error>>;

const ROWS: usize = 16;
const OBS: usize = capture_agent::CAPTURE_DIMS.obs_dim;
const ACT: usize = 14;

fn random_f64(
    rows: usize,
    cols: usize,
    seed: u64,
    scale: f64,
) -> Result<Tensor, Box<dyn std::error::Error>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok((standard_normal(&mut rng, rows, cols, &Device::Cpu)?.to_dtype(DType::F64)? * scale)?)
}

/// f64 networks (policy, q1, q2) with seeded PyTorch-style initialisation.
fn f64_networks(seed: u64) -> Result<(Policy, Critic, Critic), Box<dyn std::error::Error>> {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F64, &Device::Cpu);
    let policy = Policy::new(OBS, ACT, [64, 64], (-20.0, 2.0), vb.pp(POLICY))?;
    let q1 = Critic::new(OBS, ACT, [64, 64], vb.pp(Q1))?;
    let q2 = Critic::new(OBS, ACT, [64, 64], vb.pp(Q2))?;
    weights::init_linear_uniform(&varmap, &mut ChaCha8Rng::seed_from_u64(seed))?;
    Ok((policy, q1, q2))
}

fn rows_f64(t: &Tensor) -> Result<Vec<f64>, Box<dyn std::error::Error>> {
    Ok(t.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?)
}

#[test]
fn kl_of_shift_equals_delta() -> TestResult {
    let mean = random_f64(ROWS, ACT, 1, 1.0)?;
    let std = random_f64(ROWS, ACT, 2, 1.0)?.exp()?;
    let grad = random_f64(ROWS, ACT, 3, 0.1)?;
    for delta in [23.53, 1.0, 1e-3] {
        let shifted = shifted_mean(&mean, &std, &grad, delta)?;
        for kl in rows_f64(&kl_same_covariance(&shifted, &mean, &std)?)? {
            assert!((kl - delta).abs() <= 1e-9 * delta, "KL {kl} != δ {delta}");
        }
    }
    Ok(())
}

#[test]
fn kl_of_shift_through_networks_equals_delta() -> TestResult {
    let (policy, q1, q2) = f64_networks(7)?;
    let obs = random_f64(ROWS, OBS, 4, 1.0)?;
    let out = policy.forward_frozen(&obs)?;
    let std = out.log_std.exp()?;
    let bound = upper_bound(&q1, &q2, &obs, &out.mean, 4.66)?;
    let shifted = shifted_mean(&out.mean, &std, &bound.grad, 23.53)?;
    for kl in rows_f64(&kl_same_covariance(&shifted, &out.mean, &std)?)? {
        assert!((kl - 23.53).abs() <= 1e-9 * 23.53, "KL {kl}");
    }
    Ok(())
}

#[test]
fn shift_raises_q_ub_to_first_order() -> TestResult {
    let (policy, q1, q2) = f64_networks(11)?;
    let obs = random_f64(ROWS, OBS, 5, 1.0)?;
    let out = policy.forward_frozen(&obs)?;
    let std = out.log_std.exp()?;
    for beta_ub in [0.0, 4.66] {
        let at_mean = upper_bound(&q1, &q2, &obs, &out.mean, beta_ub)?;
        let shifted = shifted_mean(&out.mean, &std, &at_mean.grad, 23.53)?;
        let direction = (&shifted - &out.mean)?;
        let step = 1e-5;
        let probe = (&out.mean + (&direction * step)?)?;
        let at_probe = upper_bound(&q1, &q2, &obs, &probe, beta_ub)?;
        let gain = rows_f64(&(&at_probe.q_ub - &at_mean.q_ub)?)?;
        let predicted = rows_f64(&((&at_mean.grad * &direction)?.sum_keepdim(1)? * step)?)?;
        for (gain, predicted) in gain.iter().zip(&predicted) {
            assert!(*predicted > 0.0, "gᵀΔ must be positive, got {predicted}");
            assert!(*gain > 0.0, "Q_UB fell: {gain} (β_UB {beta_ub})");
            assert!(
                (gain - predicted).abs() <= 0.05 * predicted,
                "gain {gain} vs first order {predicted}"
            );
        }
    }
    Ok(())
}

#[test]
fn upper_bound_gradient_matches_finite_differences() -> TestResult {
    let (policy, q1, q2) = f64_networks(13)?;
    let obs = random_f64(2, OBS, 6, 1.0)?;
    let mean = policy.forward_frozen(&obs)?.mean;
    let bound = upper_bound(&q1, &q2, &obs, &mean, 4.66)?;
    let grad = rows_f64(&bound.grad)?;
    let base = rows_f64(&mean)?;
    let h = 1e-6;
    for index in [0, 5, ACT + 3, 2 * ACT - 1] {
        let mut plus = base.clone();
        let mut minus = base.clone();
        plus[index] += h;
        minus[index] -= h;
        let eval = |values: Vec<f64>| -> Result<Vec<f64>, Box<dyn std::error::Error>> {
            let mean = Tensor::from_vec(values, (2, ACT), &Device::Cpu)?;
            rows_f64(&upper_bound(&q1, &q2, &obs, &mean, 4.66)?.q_ub)
        };
        let row = index / ACT;
        let numeric = (eval(plus)?[row] - eval(minus)?[row]) / (2.0 * h);
        assert!(
            (numeric - grad[index]).abs() <= 1e-5 * (1.0 + numeric.abs()),
            "∂Q_UB/∂μ[{index}]: autograd {} vs finite difference {numeric}",
            grad[index]
        );
    }
    Ok(())
}

#[test]
fn zero_gradient_gives_no_nan_and_no_shift() -> TestResult {
    let mean = random_f64(ROWS, ACT, 8, 1.0)?;
    let std = random_f64(ROWS, ACT, 9, 1.0)?.exp()?;
    let zero = mean.zeros_like()?;
    let tiny = (zero.ones_like()? * (GRAD_NORM_EPS * 1e-3))?;
    for grad in [zero, tiny] {
        let shifted = rows_f64(&shifted_mean(&mean, &std, &grad, 23.53)?)?;
        assert!(shifted.iter().all(|v| v.is_finite()));
        assert_eq!(shifted, rows_f64(&mean)?);
    }
    Ok(())
}

fn actor_config(beta_ub: f64, delta: f64) -> OacConfig {
    OacConfig {
        hidden_sizes: [64, 64],
        beta_ub,
        delta,
        ..OacConfig::oac_reference()
    }
}

fn sac_actions(
    actor: &Actor,
    obs: &[f32],
    seed: u64,
) -> Result<Vec<f32>, Box<dyn std::error::Error>> {
    let rows = obs.len() / OBS;
    let obs = Tensor::from_slice(obs, (rows, OBS), &Device::Cpu)?;
    let out = actor.policy().forward(&obs)?;
    let eps = standard_normal(
        &mut ChaCha8Rng::seed_from_u64(seed),
        rows,
        ACT,
        &Device::Cpu,
    )?;
    let action = (&out.mean + (out.log_std.exp()? * eps)?)?.tanh()?;
    Ok(action.flatten_all()?.to_vec1::<f32>()?)
}

#[test]
fn zero_beta_and_delta_reproduce_sac_exactly() -> TestResult {
    let obs: Vec<f32> = rows_f64(&random_f64(8, OBS, 10, 1.0)?)?
        .into_iter()
        .map(|v| v as f32)
        .collect();
    let seed = 42;
    let learner = Learner::new(&actor_config(0.0, 0.0), CAPTURE_DIMS, &Device::Cpu)?;
    let mut plain = learner.actor(seed)?;
    let expected = sac_actions(&plain, &obs, seed)?;
    assert_eq!(plain.explore(&obs)?, expected);

    let optimistic_learner = Learner::new(&actor_config(4.66, 23.53), CAPTURE_DIMS, &Device::Cpu)?;
    let mut optimistic = optimistic_learner.actor(seed)?;
    assert_ne!(
        optimistic.explore(&obs)?,
        sac_actions(&optimistic, &obs, seed)?
    );
    Ok(())
}

#[test]
fn zero_critics_give_finite_sac_actions() -> TestResult {
    let cfg = actor_config(4.66, 23.53);
    let learner = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let tensors = weights::collect(learner.varmap(), &weights::actor_tensor_names())?;
    let zeroed: Vec<(String, Tensor)> = tensors
        .into_iter()
        .map(|(name, t)| {
            let t = if name.starts_with("q") {
                t.zeros_like()
            } else {
                Ok(t)
            };
            t.map(|t| (name, t))
        })
        .collect::<Result<_, _>>()?;
    let blob = weights::to_safetensors(&zeroed)?;
    let obs = vec![0.25f32; 4 * OBS];
    let mut actor = Actor::from_bytes(blob, &cfg, CAPTURE_DIMS, &Device::Cpu, 3)?;
    let actions = actor.explore(&obs)?;
    assert!(actions.iter().all(|a| a.is_finite()));
    assert_eq!(actions, sac_actions(&actor, &obs, 3)?);
    Ok(())
}

#[test]
fn deterministic_action_is_tanh_of_mean() -> TestResult {
    let learner = Learner::new(&actor_config(4.66, 23.53), CAPTURE_DIMS, &Device::Cpu)?;
    let actor = learner.actor(0)?;
    let obs = vec![0.1f32; 3 * OBS];
    let expected = actor
        .policy()
        .forward(&Tensor::from_slice(&obs, (3, OBS), &Device::Cpu)?)?
        .mean
        .tanh()?
        .flatten_all()?
        .to_vec1::<f32>()?;
    assert_eq!(actor.deterministic(&obs)?, expected);
    Ok(())
}

#[test]
fn optimistic_action_is_finite_for_a_batch_of_32() -> TestResult {
    let (policy, q1, q2) = f64_networks(17)?;
    let obs = random_f64(32, OBS, 12, 1.0)?;
    let eps = random_f64(32, ACT, 13, 1.0)?;
    let action = rows_f64(&optimistic_action(
        &policy, &q1, &q2, &obs, &eps, 4.66, 23.53,
    )?)?;
    assert_eq!(action.len(), 32 * ACT);
    assert!(action.iter().all(|a| a.is_finite() && a.abs() <= 1.0));
    Ok(())
}

#[test]
fn bad_observations_are_errors() -> TestResult {
    let learner = Learner::new(&actor_config(4.66, 23.53), CAPTURE_DIMS, &Device::Cpu)?;
    let mut actor = learner.actor(0)?;
    assert!(actor.explore(&[0.0; OBS + 1]).is_err());
    assert!(actor.explore(&[]).is_err());
    let mut nan = vec![0.0; OBS];
    nan[3] = f32::NAN;
    assert!(matches!(
        actor.explore(&nan),
        Err(capture_agent::AgentError::NonFinite {
            column: "obs",
            index: 3,
            ..
        })
    ));
    Ok(())
}
