//! Safetensors round trips, the exact parameter names, and clear errors for bad blobs.

use std::collections::BTreeSet;

use candle_core::{Device, Tensor};
use capture_agent::weights::{self, actor_tensor_names, learner_tensor_names};
use capture_agent::{Actor, AgentError, CAPTURE_DIMS, Learner, OacConfig};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn config(seed: u64) -> OacConfig {
    OacConfig {
        hidden_sizes: [32, 48],
        seed,
        ..OacConfig::paper()
    }
}

fn names_in(bytes: &[u8]) -> Result<BTreeSet<String>, Box<dyn std::error::Error>> {
    let file = safetensors::SafeTensors::deserialize(bytes)?;
    Ok(file.names().into_iter().map(str::to_owned).collect())
}

#[test]
fn documented_names_are_exact() {
    let actor = actor_tensor_names();
    assert_eq!(actor.len(), 18);
    assert_eq!(actor[0], "policy.fc1.weight");
    assert_eq!(actor[1], "policy.fc1.bias");
    assert_eq!(actor[11], "q1.fc3.bias");
    assert_eq!(actor[17], "q2.fc3.bias");
    let learner = learner_tensor_names();
    assert_eq!(learner.len(), 31);
    assert!(learner.contains(&"q1_target.fc2.weight".to_owned()));
    assert!(learner.contains(&"q2_target.fc3.bias".to_owned()));
    assert_eq!(learner[30], "log_alpha");
}

#[test]
fn learner_file_holds_exactly_the_documented_tensors_and_round_trips() -> TestResult {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("learner.safetensors");
    let source = Learner::new(&config(1), CAPTURE_DIMS, &Device::Cpu)?;
    source.save(&path)?;
    let bytes = std::fs::read(&path)?;
    let expected: BTreeSet<String> = learner_tensor_names().into_iter().collect();
    assert_eq!(names_in(&bytes)?, expected);
    let file = safetensors::SafeTensors::deserialize(&bytes)?;
    assert_eq!(
        file.tensor("policy.fc1.weight")?.shape(),
        &[32, CAPTURE_DIMS.obs_dim]
    );
    assert_eq!(file.tensor("policy.fc3.weight")?.shape(), &[28, 48]);
    assert_eq!(
        file.tensor("q1.fc1.weight")?.shape(),
        &[32, CAPTURE_DIMS.obs_dim + CAPTURE_DIMS.act_dim]
    );
    assert_eq!(file.tensor("q2.fc3.bias")?.shape(), &[1]);
    assert_eq!(file.tensor("log_alpha")?.shape(), &[1]);
    assert_eq!(
        file.tensor("q1.fc1.weight")?.dtype(),
        safetensors::Dtype::F32
    );

    let mut copy = Learner::new(&config(2), CAPTURE_DIMS, &Device::Cpu)?;
    let names = learner_tensor_names();
    let before = weights::collect(copy.varmap(), &names)?;
    let original = weights::collect(source.varmap(), &names)?;
    assert_ne!(
        values(&before[0].1)?,
        values(&original[0].1)?,
        "seeds must differ"
    );
    copy.load(&path)?;
    let after = weights::collect(copy.varmap(), &names)?;
    for ((name, a), (_, b)) in after.iter().zip(&original) {
        assert_eq!(values(a)?, values(b)?, "{name} changed in the round trip");
    }
    assert_eq!(copy.to_bytes()?, source.to_bytes()?);
    Ok(())
}

fn values(t: &Tensor) -> Result<Vec<f32>, candle_core::Error> {
    t.flatten_all()?.to_vec1::<f32>()
}

#[test]
fn actor_blob_holds_policy_and_both_critics() -> TestResult {
    let learner = Learner::new(&config(3), CAPTURE_DIMS, &Device::Cpu)?;
    let bytes = learner.actor_bytes()?;
    let expected: BTreeSet<String> = actor_tensor_names().into_iter().collect();
    assert_eq!(names_in(&bytes)?, expected);
    let actor = Actor::from_bytes(bytes, &config(3), CAPTURE_DIMS, &Device::Cpu, 0)?;
    let obs = vec![0.3f32; 2 * CAPTURE_DIMS.obs_dim];
    let in_learner = learner.policy().deterministic(&Tensor::from_slice(
        &obs,
        (2, CAPTURE_DIMS.obs_dim),
        &Device::Cpu,
    )?)?;
    assert_eq!(actor.deterministic(&obs)?, values(&in_learner)?);
    Ok(())
}

#[test]
fn missing_tensor_is_a_clear_error() -> TestResult {
    let learner = Learner::new(&config(4), CAPTURE_DIMS, &Device::Cpu)?;
    let mut tensors = weights::collect(learner.varmap(), &actor_tensor_names())?;
    tensors.retain(|(name, _)| name != "q2.fc2.bias");
    let blob = weights::to_safetensors(&tensors)?;
    let err = Actor::from_bytes(blob.clone(), &config(4), CAPTURE_DIMS, &Device::Cpu, 0)
        .err()
        .ok_or("loading must fail")?;
    assert!(matches!(err, AgentError::Weights(_)), "{err}");
    assert!(err.to_string().contains("q2.fc2.bias"), "{err}");

    let mut other = Learner::new(&config(5), CAPTURE_DIMS, &Device::Cpu)?;
    let err = other.load_bytes(&blob).err().ok_or("loading must fail")?;
    assert!(matches!(err, AgentError::Weights(_)), "{err}");
    Ok(())
}

#[test]
fn wrong_shape_and_garbage_are_clear_errors() -> TestResult {
    let small = Learner::new(&config(6), CAPTURE_DIMS, &Device::Cpu)?;
    let wide = OacConfig {
        hidden_sizes: [64, 64],
        ..config(6)
    };
    let err = Actor::from_bytes(small.actor_bytes()?, &wide, CAPTURE_DIMS, &Device::Cpu, 0)
        .err()
        .ok_or("shape mismatch must fail")?;
    assert!(matches!(err, AgentError::Weights(_)), "{err}");
    let mut learner = Learner::new(&wide, CAPTURE_DIMS, &Device::Cpu)?;
    let err = learner
        .load_bytes(&small.to_bytes()?)
        .err()
        .ok_or("must fail")?;
    assert!(err.to_string().contains("shape"), "{err}");
    let err = learner
        .load_bytes(b"not safetensors")
        .err()
        .ok_or("must fail")?;
    assert!(matches!(err, AgentError::Weights(_)), "{err}");
    let err = learner
        .load(std::path::Path::new("/nonexistent/learner.safetensors"))
        .err()
        .ok_or("must fail")?;
    assert!(matches!(err, AgentError::Io { .. }), "{err}");
    Ok(())
}

/// A blob whose first layers fit and a later one does not is refused before anything is
/// copied: the learner keeps every weight it had.
#[test]
fn a_blob_that_fits_only_in_part_changes_nothing() -> TestResult {
    let narrow = Learner::new(
        &OacConfig {
            hidden_sizes: [32, 24],
            ..config(7)
        },
        CAPTURE_DIMS,
        &Device::Cpu,
    )?;
    let mut learner = Learner::new(
        &OacConfig {
            hidden_sizes: [32, 30],
            ..config(8)
        },
        CAPTURE_DIMS,
        &Device::Cpu,
    )?;
    let before = learner.to_bytes()?;
    let err = learner
        .load_bytes(&narrow.to_bytes()?)
        .err()
        .ok_or("the second layer does not fit")?;
    assert!(err.to_string().contains("fc2"), "{err}");
    assert_eq!(learner.to_bytes()?, before);
    Ok(())
}

#[test]
fn a_warm_start_resets_only_log_sigma_and_alpha() -> TestResult {
    let source = Learner::new(&config(3), CAPTURE_DIMS, &Device::Cpu)?;
    let bytes = source.to_bytes()?;
    let act = CAPTURE_DIMS.act_dim;
    let warm = weights::warm_start_blob(&bytes, act, Some(-3.0), Some(0.01))?;
    let (before, after) = (
        weights::from_safetensors(&bytes, &Device::Cpu)?,
        weights::from_safetensors(&warm, &Device::Cpu)?,
    );
    assert_eq!(names_in(&warm)?, names_in(&bytes)?);
    for name in learner_tensor_names() {
        if name == "policy.fc3.weight" || name == "policy.fc3.bias" || name == "log_alpha" {
            continue;
        }
        assert_eq!(
            values(&after[&name])?,
            values(&before[&name])?,
            "{name} changed"
        );
    }
    let (w0, w1) = (&before["policy.fc3.weight"], &after["policy.fc3.weight"]);
    assert_eq!(
        values(&w1.narrow(0, 0, act)?)?,
        values(&w0.narrow(0, 0, act)?)?
    );
    assert!(values(&w1.narrow(0, act, act)?)?.iter().all(|&v| v == 0.0));
    assert!(values(&w0.narrow(0, act, act)?)?.iter().any(|&v| v != 0.0));
    let (b0, b1) = (&before["policy.fc3.bias"], &after["policy.fc3.bias"]);
    assert_eq!(
        values(&b1.narrow(0, 0, act)?)?,
        values(&b0.narrow(0, 0, act)?)?
    );
    assert_eq!(values(&b1.narrow(0, act, act)?)?, vec![-3.0; act]);

    // The edited blob loads, and the learner's α is the one asked for.
    let mut copy = Learner::new(&config(4), CAPTURE_DIMS, &Device::Cpu)?;
    copy.load_bytes(&warm)?;
    assert!((copy.alpha()? - 0.01).abs() < 1e-6, "α = {}", copy.alpha()?);
    // Nothing asked for: the blob's tensors come back unchanged.
    let same = weights::warm_start_blob(&bytes, act, None, None)?;
    let same = weights::from_safetensors(&same, &Device::Cpu)?;
    for name in learner_tensor_names() {
        assert_eq!(
            values(&same[&name])?,
            values(&before[&name])?,
            "{name} changed"
        );
    }
    Ok(())
}

#[test]
fn a_warm_start_rejects_a_bad_alpha_or_a_wrong_action_size() -> TestResult {
    let bytes = Learner::new(&config(5), CAPTURE_DIMS, &Device::Cpu)?.to_bytes()?;
    let act = CAPTURE_DIMS.act_dim;
    for alpha in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = weights::warm_start_blob(&bytes, act, None, Some(alpha))
            .expect_err("α must be positive and finite");
        assert!(matches!(err, AgentError::Weights(_)), "{err}");
    }
    let err = weights::warm_start_blob(&bytes, act + 1, Some(-2.0), None)
        .expect_err("the head has 2 × act outputs");
    assert!(err.to_string().contains("expected 2 ×"), "{err}");
    let err = weights::warm_start_blob(b"garbage", act, Some(-2.0), None)
        .expect_err("garbage is no blob");
    assert!(matches!(err, AgentError::Weights(_)), "{err}");
    Ok(())
}
