//! The candle learner's Adam state is open: its checkpoint carries the moments, the step
//! counts and the noise stream in the fused learner's format, so a restored candle learner
//! updates bit for bit like the one that wrote it, and `FusedLearner::from_learner` goes on
//! from the candle learner's moments instead of from zero.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use capture_agent::bench::random_batch;
use capture_agent::weights::{self, learner_tensor_names};
use capture_agent::{CAPTURE_DIMS, FusedLearner, Learner, OacConfig};

type TestResult<T = ()> = Result<T, Box<dyn std::error::Error>>;
/// Named flat values.
type Named = Vec<(String, Vec<f32>)>;

fn config() -> OacConfig {
    OacConfig {
        hidden_sizes: [64, 48],
        ..OacConfig::oac_reference()
    }
}

/// A candle learner after `n` updates on distinct random batches.
fn trained(n: u64) -> TestResult<Learner> {
    let mut learner = Learner::new(&config(), CAPTURE_DIMS, &Device::Cpu)?;
    for k in 0..n {
        learner.update(&random_batch(CAPTURE_DIMS, 32, 100 + k)?)?;
    }
    Ok(learner)
}

/// The tensors named `adam.*` in a checkpoint blob, sorted by name.
fn moments(blob: &[u8]) -> TestResult<Named> {
    let mut out: Named = weights::from_safetensors(blob, &Device::Cpu)?
        .into_iter()
        .filter(|(n, _)| n.starts_with("adam."))
        .map(|(n, t)| Ok((n, t.flatten_all()?.to_vec1::<f32>()?)))
        .collect::<Result<_, candle_core::Error>>()?;
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

fn parameters(tensors: &[(String, Tensor)]) -> Result<Vec<f32>, candle_core::Error> {
    let mut out = Vec::new();
    for (_, t) in tensors {
        out.extend(t.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(out)
}

#[test]
fn a_candle_checkpoint_restores_the_candle_learner_exactly() -> TestResult {
    let mut written = trained(4)?;
    let blob = written.checkpoint_bytes(HashMap::from([("k".into(), "v".into())]))?;
    // 31 learner tensors and two moments for each of the 19 optimised tensors.
    assert_eq!(moments(&blob)?.len(), 2 * 19);
    let mut restored = Learner::new(
        &OacConfig {
            seed: 7,
            ..config()
        },
        CAPTURE_DIMS,
        &Device::Cpu,
    )?;
    let metadata = restored.restore_checkpoint(&blob)?;
    assert_eq!(metadata.get("k").map(String::as_str), Some("v"));
    assert_eq!(restored.updates(), 4);
    // Weights only, as the candle backend resumed before: same weights, fresh Adam.
    let mut weights_only = Learner::new(&config(), CAPTURE_DIMS, &Device::Cpu)?;
    weights_only.load_bytes(&written.to_bytes()?)?;
    for k in 0..2 {
        let batch = random_batch(CAPTURE_DIMS, 32, 200 + k)?;
        written.update(&batch)?;
        restored.update(&batch)?;
        weights_only.update(&batch)?;
    }
    assert_eq!(restored.to_bytes()?, written.to_bytes()?, "bit for bit");
    assert_ne!(weights_only.to_bytes()?, written.to_bytes()?);
    assert_eq!(
        moments(&restored.checkpoint_bytes(HashMap::new())?)?,
        moments(&written.checkpoint_bytes(HashMap::new())?)?
    );
    Ok(())
}

#[test]
fn from_learner_carries_the_candle_learners_adam_moments() -> TestResult {
    let mut candle = trained(4)?;
    let mut fused = FusedLearner::from_learner(&candle)?;
    assert_eq!(fused.updates(), 4);
    let want = moments(&candle.checkpoint_bytes(HashMap::new())?)?;
    let got = moments(&fused.checkpoint_bytes(HashMap::new())?)?;
    assert_eq!(want.len(), 2 * 19);
    assert_eq!(got, want, "the moments are copied, not zeroed");
    assert!(
        want.iter().all(|(_, m)| m.iter().any(|x| *x != 0.0)),
        "four updates leave every moment non-zero"
    );

    // One more update on the same batch moves both learners' parameters alike: the step
    // Adam takes from these moments, not the lr·sign(g)-sized first step of fresh ones.
    let before = parameters(&weights::collect(candle.varmap(), &learner_tensor_names())?)?;
    let before_blob = candle.to_bytes()?;
    let batch = random_batch(CAPTURE_DIMS, 32, 300)?;
    candle.update(&batch)?;
    fused.update(&batch)?;
    let after_candle = parameters(&weights::collect(candle.varmap(), &learner_tensor_names())?)?;
    let after_fused = parameters(&fused.tensors()?)?;
    let (mut gap, mut step) = (0.0f64, 0.0f64);
    for ((b, c), f) in before.iter().zip(&after_candle).zip(&after_fused) {
        let (dc, df) = (f64::from(c - b), f64::from(f - b));
        gap += (dc - df).powi(2);
        step += dc.powi(2);
    }
    let relative = (gap / step).sqrt();
    assert!(
        relative < 1e-2,
        "the two learners' steps differ by {relative} of the step"
    );

    // Control: the same weights with fresh moments (and a fresh noise stream) take a visibly
    // different step from the same batch, so the check above can fail.
    let mut cold = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    cold.load_bytes(&before_blob)?;
    cold.update(&batch)?;
    let after_cold = parameters(&cold.tensors()?)?;
    let mut cold_gap = 0.0f64;
    for ((b, c), f) in before.iter().zip(&after_candle).zip(&after_cold) {
        cold_gap += (f64::from(c - b) - f64::from(f - b)).powi(2);
    }
    let cold_relative = (cold_gap / step).sqrt();
    eprintln!("step gap: carried moments {relative:.2e}, fresh moments {cold_relative:.2e}");
    assert!(
        cold_relative > 10.0 * relative && cold_relative > 0.05,
        "fresh moments step {cold_relative} of the step away, carried ones {relative}"
    );
    Ok(())
}
