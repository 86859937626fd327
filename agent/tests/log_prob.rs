//! The tanh-corrected log-probability against finite differences, in f64.

use candle_core::{DType, Device, Tensor, Var};
use capture_agent::policy::{HALF_LN_2PI, log_one_minus_tanh_sq, tanh_gaussian_log_prob};

type TestResult = Result<(), Box<dyn std::error::Error>>;

const MEAN: [f64; 4] = [0.3, -1.2, 2.5, 0.0];
const LOG_STD: [f64; 4] = [-0.5, 0.2, -1.0, 0.7];
const EPS: [f64; 4] = [0.8, -0.4, 1.3, -2.0];

fn t(values: &[f64]) -> Result<Tensor, candle_core::Error> {
    Tensor::from_slice(values, (1, values.len()), &Device::Cpu)
}

/// log π(tanh(μ + σε)) as a plain f64 function of (μ, log σ) for fixed ε.
fn log_prob(mean: &[f64], log_std: &[f64]) -> Result<f64, Box<dyn std::error::Error>> {
    let pre_tanh: Vec<f64> = (0..4)
        .map(|j| mean[j] + log_std[j].exp() * EPS[j])
        .collect();
    let value = tanh_gaussian_log_prob(&t(&EPS)?, &t(&pre_tanh)?, &t(log_std)?)?;
    Ok(value.flatten_all()?.to_vec1::<f64>()?[0])
}

#[test]
fn log_prob_matches_change_of_variables_with_numeric_jacobian() -> TestResult {
    let h = 1e-6;
    let mut expected = 0.0;
    for j in 0..4 {
        let u = MEAN[j] + LOG_STD[j].exp() * EPS[j];
        let gaussian = -0.5 * EPS[j] * EPS[j] - LOG_STD[j] - HALF_LN_2PI;
        let jacobian = ((u + h).tanh() - (u - h).tanh()) / (2.0 * h);
        expected += gaussian - jacobian.ln();
    }
    let got = log_prob(&MEAN, &LOG_STD)?;
    assert!((got - expected).abs() < 1e-7, "log π {got} vs {expected}");
    Ok(())
}

#[test]
fn gaussian_term_is_the_normal_density() -> TestResult {
    // At u = 0 the tanh correction vanishes (tanh'(0) = 1): log π = log N(0; μ, σ).
    let mean = [0.4];
    let log_std = [-0.3f64];
    let eps = [-mean[0] / log_std[0].exp()];
    let value = tanh_gaussian_log_prob(&t(&eps)?, &t(&[0.0])?, &t(&log_std)?)?;
    let sigma = log_std[0].exp();
    let expected = -0.5 * (mean[0] / sigma).powi(2) - sigma.ln() - HALF_LN_2PI;
    let got = value.flatten_all()?.to_vec1::<f64>()?[0];
    assert!((got - expected).abs() < 1e-12);
    Ok(())
}

#[test]
fn log_prob_gradient_matches_finite_differences() -> TestResult {
    let mean = Var::from_tensor(&t(&MEAN)?)?;
    let log_std = Var::from_tensor(&t(&LOG_STD)?)?;
    let eps = t(&EPS)?;
    let pre_tanh = (mean.as_tensor() + (log_std.as_tensor().exp()? * &eps)?)?;
    let value = tanh_gaussian_log_prob(&eps, &pre_tanh, log_std.as_tensor())?.sum_all()?;
    let grads = value.backward()?;
    let grad_of = |var: &Var| -> Result<Vec<f64>, Box<dyn std::error::Error>> {
        let grad = grads.get(var.as_tensor()).ok_or("no gradient")?;
        Ok(grad.flatten_all()?.to_vec1::<f64>()?)
    };
    let (grad_mean, grad_log_std) = (grad_of(&mean)?, grad_of(&log_std)?);
    let h = 1e-6;
    for j in 0..4 {
        let (mut up, mut down) = (MEAN, MEAN);
        up[j] += h;
        down[j] -= h;
        let numeric = (log_prob(&up, &LOG_STD)? - log_prob(&down, &LOG_STD)?) / (2.0 * h);
        assert!(
            (numeric - grad_mean[j]).abs() < 1e-6,
            "∂/∂μ[{j}]: {} vs {numeric}",
            grad_mean[j]
        );
        let (mut up, mut down) = (LOG_STD, LOG_STD);
        up[j] += h;
        down[j] -= h;
        let numeric = (log_prob(&MEAN, &up)? - log_prob(&MEAN, &down)?) / (2.0 * h);
        assert!(
            (numeric - grad_log_std[j]).abs() < 1e-6,
            "∂/∂logσ[{j}]: {} vs {numeric}",
            grad_log_std[j]
        );
    }
    Ok(())
}

#[test]
fn stable_correction_matches_naive_form_and_stays_finite() -> TestResult {
    let u = [-3.0, -0.5, 0.0, 0.7, 2.0];
    let stable = log_one_minus_tanh_sq(&t(&u)?)?
        .flatten_all()?
        .to_vec1::<f64>()?;
    for (value, u) in stable.iter().zip(u) {
        let naive = (1.0 - u.tanh().powi(2)).ln();
        assert!((value - naive).abs() < 1e-12, "u {u}: {value} vs {naive}");
    }
    let saturated = log_one_minus_tanh_sq(&t(&[-40.0, 40.0])?.to_dtype(DType::F32)?)?;
    let saturated = saturated.flatten_all()?.to_vec1::<f32>()?;
    for value in saturated {
        // 2(ln 2 − 40 − softplus(−80)) ≈ −78.61
        assert!((value - (-78.613_7)).abs() < 1e-3, "{value}");
    }
    Ok(())
}
