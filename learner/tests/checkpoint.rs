//! A learner restored from its checkpoint continues exactly as the learner that wrote it.

use capture_agent::bench::random_batch;
use capture_agent::{Batch, CAPTURE_DIMS, FusedLearner, OacConfig};
use capture_learner::checkpoint::{self, Counters};

type TestResult<T = ()> = Result<T, Box<dyn std::error::Error>>;
/// Named flat values.
type Named = Vec<(String, Vec<f32>)>;

fn config() -> OacConfig {
    OacConfig {
        hidden_sizes: [32, 24],
        batch_size: 16,
        seed: 5,
        ..OacConfig::oac_reference()
    }
}

fn batches(count: u64) -> TestResult<Vec<Batch>> {
    (0..count)
        .map(|seed| Ok(random_batch(CAPTURE_DIMS, 16, 100 + seed)?))
        .collect()
}

/// Every parameter, target, log α and Adam moment of `learner`, by name.
fn everything(learner: &FusedLearner) -> TestResult<Named> {
    let mut tensors = learner.tensors()?;
    tensors.extend(learner.optimizer_tensors()?);
    tensors
        .into_iter()
        .map(|(name, t)| Ok((name, t.flatten_all()?.to_vec1::<f32>()?)))
        .collect()
}

/// The largest absolute difference between two actor blobs' parameters.
fn largest_gap(a: &[u8], b: &[u8]) -> TestResult<f32> {
    let device = candle_core::Device::Cpu;
    let (a, b) = (
        capture_agent::weights::from_safetensors(a, &device)?,
        capture_agent::weights::from_safetensors(b, &device)?,
    );
    let mut gap = 0.0f32;
    for (name, t) in &a {
        let other = b.get(name).ok_or_else(|| format!("missing {name}"))?;
        gap = gap.max((t - other)?.abs()?.max_all()?.to_scalar::<f32>()?);
    }
    Ok(gap)
}

fn counters(updates: u64) -> Counters {
    Counters {
        updates,
        version: 7,
        seed: 5,
    }
}

#[test]
fn restored_learner_continues_bit_for_bit() -> TestResult {
    let dir = tempfile::tempdir()?;
    let data = batches(8)?;
    let mut original = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    for batch in &data[..5] {
        original.update(batch)?;
    }
    checkpoint::save(dir.path(), &original, &counters(5))?;
    // A writer killed mid-write leaves its temporary file behind; it is never read.
    std::fs::write(
        dir.path().join("learner.safetensors.tmp"),
        b"half a checkpoint",
    )?;

    // A fresh learner with another seed: nothing but the checkpoint makes it equal.
    let mut restored = FusedLearner::new(
        &OacConfig {
            seed: 99,
            ..config()
        },
        CAPTURE_DIMS,
    )?;
    let saved = checkpoint::restore(dir.path(), &mut restored)?;
    assert_eq!(saved, Some(counters(5)));
    assert_eq!(restored.updates(), 5);
    assert_eq!(everything(&restored)?, everything(&original)?);

    // Weights alone (what the checkpoint held before): the same parameters, fresh moments.
    let mut weights_only = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    weights_only.load_bytes(&original.to_bytes()?)?;

    for batch in &data[5..] {
        let want = original.update(batch)?;
        let got = restored.update(batch)?;
        assert_eq!(format!("{want:?}"), format!("{got:?}"));
        weights_only.update(batch)?;
    }
    assert_eq!(everything(&restored)?, everything(&original)?);
    // The first tensor is policy.fc1.weight.
    let (want, drifted) = (everything(&original)?, everything(&weights_only)?);
    let largest = want[0]
        .1
        .iter()
        .zip(&drifted[0].1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        largest > 1e-4,
        "without the Adam moments the updates differ (max |Δ| {largest})"
    );
    Ok(())
}

#[test]
fn mismatched_or_corrupt_checkpoints_are_refused_and_leave_the_learner_alone() -> TestResult {
    let dir = tempfile::tempdir()?;
    let mut small = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    small.update(&batches(1)?[0])?;
    checkpoint::save(dir.path(), &small, &counters(1))?;

    let wider = OacConfig {
        hidden_sizes: [40, 24],
        ..config()
    };
    let mut other = FusedLearner::new(&wider, CAPTURE_DIMS)?;
    let before = everything(&other)?;
    let error = checkpoint::restore(dir.path(), &mut other)
        .expect_err("a checkpoint of other network sizes")
        .to_string();
    assert!(error.contains("learner.safetensors"), "{error}");
    assert!(error.contains("shape"), "{error}");
    assert_eq!(everything(&other)?, before);

    let path = checkpoint::weights_path(dir.path());
    let bytes = std::fs::read(&path)?;
    std::fs::write(&path, &bytes[..bytes.len() / 2])?;
    let mut fresh = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    let error = checkpoint::restore(dir.path(), &mut fresh)
        .expect_err("a truncated checkpoint")
        .to_string();
    assert!(error.contains("learner.safetensors"), "{error}");

    let empty = tempfile::tempdir()?;
    assert_eq!(checkpoint::restore(empty.path(), &mut fresh)?, None);
    Ok(())
}

#[test]
fn checkpoint_without_optimizer_state_still_resumes_its_weights() -> TestResult {
    let dir = tempfile::tempdir()?;
    let mut old = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    old.update(&batches(1)?[0])?;
    std::fs::write(checkpoint::weights_path(dir.path()), old.to_bytes()?)?;
    std::fs::write(
        checkpoint::counters_path(dir.path()),
        serde_json::to_vec(&counters(1))?,
    )?;
    let mut fresh = FusedLearner::new(&config(), CAPTURE_DIMS)?;
    assert_eq!(
        checkpoint::restore(dir.path(), &mut fresh)?,
        Some(counters(1))
    );
    assert_eq!(fresh.to_bytes()?, old.to_bytes()?);
    Ok(())
}

/// The candle backend's checkpoint: weights, counters, Adam moments and the noise stream come
/// back, in the candle learner and in the fused one, which then update as the learner that
/// wrote it (the candle one bit for bit); one of other network sizes is refused by both and
/// changes nothing.
#[test]
fn candle_checkpoints_resume_in_either_backend_and_refuse_other_sizes() -> TestResult {
    use capture_learner::Backend;
    use capture_learner::engine::Engine;
    let dir = tempfile::tempdir()?;
    let mut candle = Engine::new(Backend::Candle, &config(), CAPTURE_DIMS)?;
    for batch in batches(3)? {
        candle.update(&batch)?;
    }
    checkpoint::save_engine(dir.path(), &candle, &counters(3))?;
    let trained = candle.actor_bytes()?;
    let mut restored = Vec::new();
    for backend in [Backend::Candle, Backend::Fused] {
        let mut fresh = Engine::new(backend, &config(), CAPTURE_DIMS)?;
        assert_ne!(fresh.actor_bytes()?, trained);
        assert_eq!(
            checkpoint::restore_engine(dir.path(), &mut fresh)?,
            Some(counters(3))
        );
        assert_eq!(fresh.actor_bytes()?, trained, "{backend:?}");
        restored.push(fresh);
    }
    let next = random_batch(CAPTURE_DIMS, 16, 999)?;
    candle.update(&next)?;
    let want = candle.actor_bytes()?;
    let (mut candle_again, mut fused) = (restored.remove(0), restored.remove(0));
    candle_again.update(&next)?;
    assert_eq!(
        candle_again.actor_bytes()?,
        want,
        "the candle resume is exact"
    );
    fused.update(&next)?;
    let gap = largest_gap(&fused.actor_bytes()?, &want)?;
    assert!(gap < 1e-5, "the fused resume is {gap} off");
    let other_sizes = OacConfig {
        hidden_sizes: [32, 30],
        ..config()
    };
    for backend in [Backend::Candle, Backend::Fused] {
        let mut other = Engine::new(backend, &other_sizes, CAPTURE_DIMS)?;
        let before = other.actor_bytes()?;
        let error = checkpoint::restore_engine(dir.path(), &mut other)
            .expect_err("a checkpoint of other network sizes")
            .to_string();
        assert!(
            error.contains("learner.safetensors"),
            "{backend:?}: {error}"
        );
        assert_eq!(other.actor_bytes()?, before, "{backend:?}");
    }
    Ok(())
}
