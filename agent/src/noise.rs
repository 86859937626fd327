//! Seeded noise: every random draw of the agent comes from a [`ChaCha8Rng`], so a seed fixes
//! runs on any device.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::error::Result;

/// ε ~ N(0, I) as f32: `[rows, cols]`, drawn row-major.
pub fn standard_normal(
    rng: &mut ChaCha8Rng,
    rows: usize,
    cols: usize,
    device: &Device,
) -> Result<Tensor> {
    Ok(Tensor::from_vec(
        standard_normal_values(rng, rows * cols),
        (rows, cols),
        device,
    )?)
}

/// The same draws as [`standard_normal`], `count` of them as a plain vector, for the fused
/// CPU paths (no tensor round trip).
pub fn standard_normal_values(rng: &mut ChaCha8Rng, count: usize) -> Vec<f32> {
    (0..count).map(|_| rng.sample(StandardNormal)).collect()
}

/// Uniform actions in [−1, 1): `rows × cols` values, row-major (the warm-up policy).
pub fn uniform_actions(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> Vec<f32> {
    (0..rows * cols)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect()
}
