//! The fused CPU learner computes the same update as the candle-autograd learner.

use candle_core::Device;
use capture_agent::bench::random_batch;
use capture_agent::weights::{self, learner_tensor_names};
use capture_agent::{CAPTURE_DIMS, FusedLearner, Learner, OacConfig, UpdateMetrics};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * (1.0 + a.abs().max(b.abs()))
}

fn metrics_close(a: &UpdateMetrics, b: &UpdateMetrics) -> bool {
    let pairs = [
        (a.critic_loss, b.critic_loss),
        (a.policy_loss, b.policy_loss),
        (a.alpha_loss, b.alpha_loss),
        (a.alpha, b.alpha),
        (a.mean_q, b.mean_q),
        (a.entropy, b.entropy),
        (a.critic_grad_norm, b.critic_grad_norm),
        (a.policy_grad_norm, b.policy_grad_norm),
    ];
    pairs.iter().all(|(x, y)| close(*x, *y, 1e-4))
}

#[test]
fn fused_update_matches_candle_update() -> TestResult {
    let cfg = OacConfig {
        hidden_sizes: [64, 48],
        ..OacConfig::oac_reference()
    };
    let mut reference = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let mut fused = FusedLearner::from_learner(&reference)?;
    assert_eq!(fused.to_bytes()?, reference.to_bytes()?);
    let batch = random_batch(CAPTURE_DIMS, 48, 3)?;
    for step in 0..5 {
        let want = reference.update(&batch)?;
        let got = fused.update(&batch)?;
        assert!(
            metrics_close(&want, &got),
            "step {step}:\n{want:?}\n{got:?}"
        );
    }
    let want = weights::collect(reference.varmap(), &learner_tensor_names())?;
    let got = fused.tensors()?;
    for ((name, a), (other, b)) in want.iter().zip(&got) {
        assert_eq!(name, other);
        let diff = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(diff < 1e-4, "{name}: max |Δ| {diff}");
    }
    Ok(())
}

#[test]
fn fused_blob_round_trips_through_the_candle_learner() -> TestResult {
    let cfg = OacConfig {
        hidden_sizes: [16, 24],
        ..OacConfig::paper()
    };
    let mut fused = FusedLearner::new(&cfg, CAPTURE_DIMS)?;
    fused.update(&random_batch(CAPTURE_DIMS, 8, 2)?)?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("fused.safetensors");
    fused.save(&path)?;
    let mut learner = Learner::new(
        &OacConfig {
            seed: 9,
            ..cfg.clone()
        },
        CAPTURE_DIMS,
        &Device::Cpu,
    )?;
    learner.load(&path)?;
    assert_eq!(learner.to_bytes()?, fused.to_bytes()?);
    assert_eq!(learner.actor_bytes()?, fused.actor_bytes()?);
    let mut other = FusedLearner::new(&OacConfig { seed: 10, ..cfg }, CAPTURE_DIMS)?;
    other.load_bytes(&learner.to_bytes()?)?;
    assert_eq!(other.to_bytes()?, fused.to_bytes()?);
    assert!(other.load_bytes(&learner.actor_bytes()?).is_err());
    Ok(())
}

#[test]
fn fused_learner_rejects_bad_batches() -> TestResult {
    let cfg = OacConfig {
        hidden_sizes: [16, 16],
        ..OacConfig::paper()
    };
    let mut fused = FusedLearner::new(&cfg, CAPTURE_DIMS)?;
    let mut batch = random_batch(CAPTURE_DIMS, 4, 1)?;
    batch.next_obs[7] = f32::INFINITY;
    assert!(fused.update(&batch).is_err());
    assert_eq!(fused.updates(), 0);
    Ok(())
}

#[test]
fn fused_actor_matches_candle_actor() -> TestResult {
    use capture_agent::{Actor, FusedActor};
    let cfg = OacConfig {
        hidden_sizes: [64, 48],
        ..OacConfig::oac_reference()
    };
    let learner = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let blob = learner.actor_bytes()?;
    let mut reference = Actor::from_bytes(blob.clone(), &cfg, CAPTURE_DIMS, &Device::Cpu, 5)?;
    let mut fused = FusedActor::from_bytes(&blob, &cfg, CAPTURE_DIMS, 5)?;
    for rows in [1, 8, 32] {
        let obs = random_batch(CAPTURE_DIMS, rows, rows as u64)?.obs;
        let want = reference.explore(&obs)?;
        let got = fused.explore(&obs)?;
        assert_eq!(want.len(), got.len());
        for (w, g) in want.iter().zip(&got) {
            assert!((w - g).abs() < 1e-4, "rows {rows}: {w} vs {g}");
        }
    }
    let no_shift = OacConfig {
        beta_ub: 0.0,
        delta: 0.0,
        ..cfg.clone()
    };
    let mut plain = Actor::from_bytes(blob.clone(), &no_shift, CAPTURE_DIMS, &Device::Cpu, 6)?;
    let mut fused_plain = FusedActor::from_bytes(&blob, &no_shift, CAPTURE_DIMS, 6)?;
    let obs = random_batch(CAPTURE_DIMS, 4, 1)?.obs;
    let (want, got) = (plain.explore(&obs)?, fused_plain.explore(&obs)?);
    assert!(want.iter().zip(&got).all(|(w, g)| (w - g).abs() < 1e-5));
    assert!(fused.explore(&[0.0; 61]).is_err());
    Ok(())
}

/// `random_batch` with expert labels: â uniform in (−0.9, 0.9), with some entries unweighted.
fn labelled_batch(
    rows: usize,
    seed: u64,
) -> Result<capture_agent::Batch, Box<dyn std::error::Error>> {
    use rand::{Rng, SeedableRng};
    let mut batch = random_batch(CAPTURE_DIMS, rows, seed)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xBC);
    batch.expert_action = (0..rows * CAPTURE_DIMS.act_dim)
        .map(|_| rng.random_range(-0.9f32..0.9))
        .collect();
    // Every third row unlabelled, and the finger entries of every second row.
    let act = CAPTURE_DIMS.act_dim;
    batch.expert_weight = (0..rows * act)
        .map(|k| {
            let (r, j) = (k / act, k % act);
            if r % 3 == 2 || (r % 2 == 1 && j >= 6) {
                0.0
            } else {
                1.0
            }
        })
        .collect();
    Ok(batch)
}

#[test]
fn behaviour_cloning_term_matches_candle_and_pulls_towards_the_expert() -> TestResult {
    // Table 2's learning rates (3e-3), so that 40 steps move the policy measurably.
    let cfg = OacConfig {
        hidden_sizes: [64, 48],
        bc_weight: 0.4,
        ..OacConfig::paper()
    };
    let mut reference = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let mut fused = FusedLearner::from_learner(&reference)?;
    let batch = labelled_batch(48, 5)?;
    let mut first = None;
    let mut last = None;
    for step in 0..40 {
        let want = reference.update(&batch)?;
        let got = fused.update(&batch)?;
        assert!(
            metrics_close(&want, &got) && close(want.bc_error, got.bc_error, 1e-4),
            "step {step}:\n{want:?}\n{got:?}"
        );
        first.get_or_insert(got.bc_error);
        last = Some(got.bc_error);
    }
    let want = weights::collect(reference.varmap(), &learner_tensor_names())?;
    let got = fused.tensors()?;
    for ((name, a), (other, b)) in want.iter().zip(&got) {
        assert_eq!(name, other);
        let diff = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
        assert!(diff < 1e-3, "{name}: max |Δ| {diff}");
    }
    let (first, last) = (first.unwrap_or(0.0), last.unwrap_or(0.0));
    assert!(
        first > 0.1,
        "an untrained policy is far from random labels: {first}"
    );
    assert!(
        last < 0.5 * first,
        "40 updates with λ_BC = 0.4 halve the distance to the expert: {first} -> {last}"
    );
    // Without the term the same updates leave the distance where it was.
    let plain = OacConfig {
        bc_weight: 0.0,
        ..cfg
    };
    let mut without = FusedLearner::new(&plain, CAPTURE_DIMS)?;
    let mut plain_last = 0.0;
    for _ in 0..40 {
        plain_last = without.update(&batch)?.bc_error;
    }
    assert!(plain_last > 0.8 * first, "{plain_last} against {first}");
    Ok(())
}

#[test]
fn expert_columns_are_checked() -> TestResult {
    let mut fused = FusedLearner::new(&OacConfig::paper(), CAPTURE_DIMS)?;
    let mut batch = labelled_batch(6, 1)?;
    batch.expert_weight[4] = 2.0;
    let error = fused
        .update(&batch)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(error.contains("expert_weight"), "{error}");
    let mut batch = labelled_batch(6, 1)?;
    batch.expert_action.pop();
    let error = fused
        .update(&batch)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(error.contains("expert_action"), "{error}");
    Ok(())
}

#[test]
fn a_fused_copy_keeps_the_update_count() -> TestResult {
    let cfg = OacConfig {
        hidden_sizes: [16, 16],
        ..OacConfig::oac_reference()
    };
    let mut reference = Learner::new(&cfg, CAPTURE_DIMS, &Device::Cpu)?;
    let batch = random_batch(CAPTURE_DIMS, 8, 1)?;
    for _ in 0..3 {
        reference.update(&batch)?;
    }
    assert_eq!(FusedLearner::from_learner(&reference)?.updates(), 3);
    Ok(())
}
