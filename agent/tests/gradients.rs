//! The fused learner's hand-written backward passes equal candle's autograd, tensor by tensor:
//! one update's gradients of every parameter of the policy, both critics and log α, on the same
//! parameters, batch and noise (issue 23, item 1). Both sides compute in f32; the tolerance is a
//! relative error per tensor, ‖g_fused − g_candle‖ / ‖g_candle‖ ≤ 1e-4, with tensors whose
//! reference norm is below 1e-7 (gradients that vanish) compared absolutely.

use candle_core::{Device, Tensor};
use capture_agent::bench::random_batch;
use capture_agent::{Batch, CAPTURE_DIMS, Dims, FusedLearner, Learner, OacConfig};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// Relative tolerance per tensor.
const RELATIVE: f64 = 1e-4;

fn norm(tensor: &Tensor) -> Result<f64, candle_core::Error> {
    tensor
        .to_dtype(candle_core::DType::F64)?
        .sqr()?
        .sum_all()?
        .sqrt()?
        .to_scalar::<f64>()
}

/// One update of `reference` and of a fused copy taken before it, on `batch`, with `threads`
/// threads in the fused one; returns how many tensors carried a gradient that does not vanish.
fn compare_one_update(
    mut reference: Learner,
    batch: &Batch,
    threads: usize,
) -> Result<usize, Box<dyn std::error::Error>> {
    let mut fused = FusedLearner::from_learner(&reference)?;
    fused.set_threads(threads);
    reference.record_gradients();
    reference.update(batch)?;
    fused.update(batch)?;
    let want = reference.last_gradients();
    let got = fused.last_gradients()?;
    let mut want_names: Vec<&str> = want.iter().map(|(name, _)| name.as_str()).collect();
    let mut got_names: Vec<&str> = got.iter().map(|(name, _)| name.as_str()).collect();
    want_names.sort_unstable();
    got_names.sort_unstable();
    assert_eq!(want_names, got_names, "the two sides name other tensors");
    assert_eq!(want.len(), 19, "policy 6, two critics 6 each, log α");
    let mut nonzero = 0;
    for (name, expected) in want {
        let (_, actual) = got
            .iter()
            .find(|(other, _)| other == name)
            .ok_or("missing tensor")?;
        assert_eq!(expected.dims(), actual.dims(), "{name}: shapes differ");
        let gap = norm(&(actual - expected)?)?;
        let scale = norm(expected)?;
        if scale > 1e-7 {
            nonzero += 1;
            assert!(
                gap <= RELATIVE * scale,
                "{name}: ‖Δ‖ = {gap:e} against ‖g‖ = {scale:e} (relative {:e})",
                gap / scale
            );
        } else {
            assert!(
                gap <= 1e-9,
                "{name}: ‖Δ‖ = {gap:e} where candle's gradient vanishes"
            );
        }
    }
    Ok(nonzero)
}

fn learner(cfg: &OacConfig, dims: Dims) -> Result<Learner, Box<dyn std::error::Error>> {
    Ok(Learner::new(cfg, dims, &Device::Cpu)?)
}

#[test]
fn gradients_match_candle_at_the_shipped_sizes_on_one_and_two_threads() -> TestResult {
    // obs 66, act 14, 256×256 hidden, batch 256: the capture task's learner.
    let cfg = OacConfig::oac_reference();
    assert_eq!(cfg.hidden_sizes, [256, 256]);
    let batch = random_batch(CAPTURE_DIMS, 256, 11)?;
    for threads in [1, 2] {
        let nonzero = compare_one_update(learner(&cfg, CAPTURE_DIMS)?, &batch, threads)?;
        assert_eq!(
            nonzero, 19,
            "every tensor carries a gradient ({threads} threads)"
        );
    }
    Ok(())
}

#[test]
fn gradients_match_candle_on_a_batch_of_three() -> TestResult {
    // Fewer than four rows take the fused kernels' few-row path.
    let cfg = OacConfig {
        hidden_sizes: [64, 48],
        ..OacConfig::oac_reference()
    };
    let batch = random_batch(CAPTURE_DIMS, 3, 5)?;
    for threads in [1, 2] {
        let nonzero = compare_one_update(learner(&cfg, CAPTURE_DIMS)?, &batch, threads)?;
        assert_eq!(nonzero, 19);
    }
    Ok(())
}

#[test]
fn gradients_match_candle_with_log_sigma_at_its_clamp() -> TestResult {
    // The policy head starts with zero weights and its log σ biases moved from −1 to 3, above
    // log_std_max = 2: every log σ is clamped, so the gradient through log σ is cut on both
    // sides, while μ's still flows.
    let cfg = OacConfig {
        hidden_sizes: [32, 32],
        initial_log_std: Some(-1.0),
        ..OacConfig::oac_reference()
    };
    assert_eq!(cfg.log_std_max, 2.0);
    let reference = learner(&cfg, CAPTURE_DIMS)?;
    let mut moved = 0;
    {
        let data = reference.varmap().data().lock().map_err(|_| "poisoned")?;
        let head = data
            .iter()
            .filter(|(name, _)| name.starts_with("policy.") && name.ends_with(".bias"))
            .max_by_key(|(name, _)| name.as_str())
            .map(|(_, var)| var)
            .ok_or("no policy bias")?;
        let values: Vec<f32> = head.as_tensor().to_vec1()?;
        let shifted: Vec<f32> = values
            .iter()
            .map(|&value| {
                if value == -1.0 {
                    moved += 1;
                    3.0
                } else {
                    value
                }
            })
            .collect();
        head.set(&Tensor::new(shifted, &Device::Cpu)?)?;
    }
    assert_eq!(moved, CAPTURE_DIMS.act_dim, "one log σ bias per action");
    let batch = random_batch(CAPTURE_DIMS, 64, 7)?;
    let nonzero = compare_one_update(reference, &batch, 2)?;
    assert!(nonzero >= 12, "only {nonzero} tensors carried a gradient");
    Ok(())
}

#[test]
fn gradients_match_candle_with_zero_critics() -> TestResult {
    let cfg = OacConfig {
        hidden_sizes: [32, 32],
        ..OacConfig::oac_reference()
    };
    let reference = learner(&cfg, CAPTURE_DIMS)?;
    {
        let data = reference.varmap().data().lock().map_err(|_| "poisoned")?;
        for (name, var) in data.iter() {
            if name.starts_with("q1") || name.starts_with("q2") {
                var.set(&var.as_tensor().zeros_like()?)?;
            }
        }
    }
    let batch = random_batch(CAPTURE_DIMS, 64, 9)?;
    let nonzero = compare_one_update(reference, &batch, 1)?;
    // Zero critics pass no gradient to their hidden layers' weights but do to the biases of the
    // output layer, and the policy still learns through α log π.
    assert!(nonzero >= 4, "only {nonzero} tensors carried a gradient");
    Ok(())
}
