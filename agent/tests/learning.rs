//! The update: target computation, termination masking, Polyak, batch validation, and a smoke
//! test that the critic loss falls on a fixed batch.

use candle_core::{Device, Tensor, Var};
use capture_agent::bench::random_batch;
use capture_agent::losses::{critic_target, polyak_update};
use capture_agent::weights::{self, learner_tensor_names};
use capture_agent::{AgentError, Batch, CAPTURE_DIMS, Learner, OacConfig, Preset};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn column(values: &[f32]) -> Result<Tensor, candle_core::Error> {
    Tensor::from_slice(values, (values.len(), 1), &Device::Cpu)
}

fn values(t: &Tensor) -> Result<Vec<f32>, candle_core::Error> {
    t.flatten_all()?.to_vec1::<f32>()
}

#[test]
fn terminated_masks_bootstrap_and_truncated_bootstraps() -> TestResult {
    // Row 0 continues, row 1 terminated, row 2 truncated (terminated = 0: it bootstraps).
    let reward = column(&[1.0, 2.0, -0.5])?;
    let terminated = column(&[0.0, 1.0, 0.0])?;
    let next_q_lb = column(&[10.0, 10.0, 4.0])?;
    let next_log_prob = column(&[-1.0, -1.0, 2.0])?;
    let y = values(&critic_target(
        &reward,
        &terminated,
        &next_q_lb,
        &next_log_prob,
        0.5,
        0.9,
    )?)?;
    // y0 = 1 + 0.9 (10 − 0.5·(−1)) = 10.45; y1 = 2; y2 = −0.5 + 0.9 (4 − 0.5·2) = 2.2
    let expected = [10.45f32, 2.0, 2.2];
    for (got, want) in y.iter().zip(expected) {
        assert!((got - want).abs() < 1e-5, "{y:?} vs {expected:?}");
    }
    Ok(())
}

#[test]
fn polyak_mixes_with_tau() -> TestResult {
    let online = Var::from_tensor(&Tensor::new(&[1.0f32, -2.0, 4.0], &Device::Cpu)?)?;
    let target = Var::from_tensor(&Tensor::new(&[0.0f32, 2.0, 4.0], &Device::Cpu)?)?;
    let pairs = [(online, target.clone())];
    polyak_update(&pairs, 0.25)?;
    assert_eq!(values(target.as_tensor())?, vec![0.25, 1.0, 4.0]);
    polyak_update(&pairs, 0.25)?;
    assert_eq!(values(target.as_tensor())?, vec![0.4375, 0.25, 4.0]);
    Ok(())
}

fn small_config() -> OacConfig {
    OacConfig {
        hidden_sizes: [64, 64],
        ..Preset::OacReference.config()
    }
}

#[test]
fn update_moves_targets_by_polyak_of_the_updated_critics() -> TestResult {
    let cfg = small_config();
    let mut learner = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let names = learner_tensor_names();
    let snapshot = |learner: &Learner| -> Result<Vec<Vec<f32>>, Box<dyn std::error::Error>> {
        Ok(weights::collect(learner.varmap(), &names)?
            .iter()
            .map(|(_, t)| values(t))
            .collect::<Result<_, _>>()?)
    };
    let before = snapshot(&learner)?;
    learner.update(&random_batch(CAPTURE_DIMS, 32, 9)?)?;
    let after = snapshot(&learner)?;
    let index = |name: &str| names.iter().position(|n| n == name).ok_or("no such name");
    for layer in ["q1.fc1.weight", "q2.fc3.bias"] {
        let online = &after[index(layer)?];
        let target_name = layer.replacen('.', "_target.", 1);
        let old_target = &before[index(&target_name)?];
        let new_target = &after[index(&target_name)?];
        assert_ne!(online, &before[index(layer)?], "{layer} did not train");
        for ((w, old), new) in online.iter().zip(old_target).zip(new_target) {
            let want = cfg.tau as f32 * w + (1.0 - cfg.tau as f32) * old;
            assert!((new - want).abs() < 1e-6, "{target_name}: {new} vs {want}");
        }
    }
    Ok(())
}

#[test]
fn critic_loss_falls_on_a_fixed_batch_and_all_metrics_stay_finite() -> TestResult {
    let mut learner = Learner::new(&small_config(), CAPTURE_DIMS, &Device::Cpu)?;
    let batch = random_batch(CAPTURE_DIMS, 64, 5)?;
    let mut losses = Vec::new();
    for step in 0..300 {
        let m = learner.update(&batch)?;
        let all = [
            m.critic_loss,
            m.policy_loss,
            m.alpha_loss,
            m.alpha,
            m.mean_q,
            m.entropy,
            m.critic_grad_norm,
            m.policy_grad_norm,
        ];
        assert!(all.iter().all(|v| v.is_finite()), "step {step}: {m:?}");
        losses.push(m.critic_loss);
    }
    let first: f64 = losses[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = losses[290..].iter().sum::<f64>() / 10.0;
    assert!(last < 0.5 * first, "critic loss {first} → {last}");
    assert_eq!(learner.updates(), 300);
    Ok(())
}

#[test]
fn bad_batches_are_errors_not_panics() -> TestResult {
    let mut learner = Learner::new(&small_config(), CAPTURE_DIMS, &Device::Cpu)?;
    let good = random_batch(CAPTURE_DIMS, 8, 1)?;

    let mut short = good.clone();
    short.obs.pop();
    let err = learner.update(&short).err().ok_or("must fail")?;
    assert!(
        matches!(
            err,
            AgentError::Shape {
                column: "obs",
                expected,
                got
            } if expected == 8 * CAPTURE_DIMS.obs_dim && got == expected - 1
        ),
        "{err}"
    );

    let mut nan = good.clone();
    nan.reward[2] = f32::NAN;
    let err = learner.update(&nan).err().ok_or("must fail")?;
    assert!(
        matches!(
            err,
            AgentError::NonFinite {
                column: "reward",
                index: 2,
                ..
            }
        ),
        "{err}"
    );

    let mut flag = good.clone();
    flag.terminated[1] = 0.5;
    let err = learner.update(&flag).err().ok_or("must fail")?;
    assert!(
        matches!(err, AgentError::NotAFlag { index: 1, .. }),
        "{err}"
    );

    let err = learner.update(&Batch::default()).err().ok_or("must fail")?;
    assert!(matches!(err, AgentError::Empty(_)), "{err}");
    assert_eq!(learner.updates(), 0);
    Ok(())
}
