//! How much arithmetic one [`super::FusedLearner::update`] is, and how fast this machine's
//! matmul runs on a large product: the two numbers that put an updates/s figure against the
//! hardware (`capture bench learner` reports both).
//!
//! Only the matrix products are counted, at 2·m·n·k FLOPs each. The update's element-wise work
//! (bias, ReLU masks, tanh, log-probabilities, Adam, Polyak) is not; in the profile of
//! `agent/PERF.md` no element-wise symbol reaches 4 % of the samples.

use std::time::Instant;

use gemm::Parallelism;

use super::dense::{Layout, Mat, matmul};
use crate::config::Dims;

/// FLOPs of the forward pass of `layout` on `rows` rows.
fn forward_flops(layout: &Layout, rows: usize) -> u64 {
    layout
        .layers
        .iter()
        .map(|l| 2 * (rows * l.in_dim * l.out_dim) as u64)
        .sum()
}

/// FLOPs of a backward pass: dW of every layer when `params`, dX of the top two layers always
/// (the hidden gradients), and dX of the first layer when `input`.
fn backward_flops(layout: &Layout, rows: usize, params: bool, input: bool) -> u64 {
    let product = |i: usize| {
        let l = layout.layers[i];
        2 * (rows * l.in_dim * l.out_dim) as u64
    };
    let weights = if params { (0..3).map(product).sum() } else { 0 };
    let inputs = product(2) + product(1) + if input { product(0) } else { 0 };
    weights + inputs
}

/// Matmul FLOPs of one [`super::FusedLearner::update`] with `hidden` widths on `batch`
/// transitions, in the order the update runs them. The benchmark uses it as the work of the same
/// update in candle's autograd and in torch, whose own products may differ a little.
pub fn update_matmul_flops(dims: Dims, hidden: [usize; 2], batch: usize) -> u64 {
    let policy = Layout::new(dims.obs_dim, hidden, 2 * dims.act_dim);
    let critic = Layout::new(dims.obs_dim + dims.act_dim, hidden, 1);
    // π on s and on s'.
    2 * forward_flops(&policy, batch)
        // Q̄1, Q̄2 on (s', a').
        + 2 * forward_flops(&critic, batch)
        // Q1, Q2 on (s, a): forward and parameter gradients.
        + 2 * (forward_flops(&critic, batch) + backward_flops(&critic, batch, true, false))
        // Q1, Q2 on (s, a_π): forward and the gradient to their input.
        + 2 * (forward_flops(&critic, batch) + backward_flops(&critic, batch, false, true))
        // π's parameter gradients.
        + backward_flops(&policy, batch, true, false)
}

/// GFLOP/s of the learner's own matmul (gemm 0.19, with the learner's operand layout) on an
/// `n`×`n`×`n` product, the best of `reps` runs after one untimed run. `threads` > 1 splits the
/// product on rayon's pool, as a large product should; 1 runs it on the calling thread.
pub fn peak_matmul_gflops(n: usize, reps: usize, threads: usize) -> f64 {
    let lhs: Vec<f32> = (0..n * n).map(|i| ((i % 7) as f32 - 3.0) * 0.1).collect();
    let rhs: Vec<f32> = (0..n * n).map(|i| ((i % 5) as f32 - 2.0) * 0.1).collect();
    let mut dst = vec![0.0f32; n * n];
    let par = if threads > 1 {
        Parallelism::Rayon(threads)
    } else {
        Parallelism::None
    };
    let mut best = f64::INFINITY;
    for rep in 0..=reps {
        let start = Instant::now();
        matmul(
            &mut dst,
            n,
            n,
            n,
            Mat {
                data: &lhs,
                rs: n,
                cs: 1,
            },
            Mat {
                data: &rhs,
                rs: n,
                cs: 1,
            },
            false,
            par,
        );
        let seconds = start.elapsed().as_secs_f64();
        if rep > 0 {
            best = best.min(seconds);
        }
    }
    std::hint::black_box(&dst);
    2.0 * (n as f64).powi(3) / best / 1e9
}

#[cfg(test)]
mod tests {
    use super::super::FusedLearner;
    use super::super::dense::MATMUL_FLOPS;
    use super::*;
    use crate::bench::random_batch;
    use crate::config::OacConfig;

    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    /// One update's products on this thread (one thread, so that rayon runs nothing elsewhere).
    fn counted_update(
        dims: Dims,
        hidden: [usize; 2],
        rows: usize,
    ) -> Result<u64, crate::AgentError> {
        let cfg = OacConfig {
            hidden_sizes: hidden,
            ..OacConfig::oac_reference()
        };
        let mut learner = FusedLearner::new(&cfg, dims)?;
        learner.threads = 1;
        let batch = random_batch(dims, rows, 7)?;
        MATMUL_FLOPS.with(|flops| flops.set(0));
        learner.update(&batch)?;
        Ok(MATMUL_FLOPS.with(|flops| flops.get()))
    }

    #[test]
    fn the_count_is_the_products_an_update_runs() -> TestResult {
        let dims = Dims {
            obs_dim: 9,
            act_dim: 3,
        };
        // 10 rows go through gemm, 3 through the few-rows path.
        for (hidden, rows) in [([16, 12], 10), ([8, 20], 3)] {
            let counted = counted_update(dims, hidden, rows)?;
            assert_eq!(
                counted,
                update_matmul_flops(dims, hidden, rows),
                "{hidden:?} x {rows}"
            );
        }
        Ok(())
    }

    #[test]
    fn the_benchmark_shapes_cost_683_9_mflop() {
        let flops = update_matmul_flops(crate::config::CAPTURE_DIMS, [256, 256], 256);
        // π: 2 × 45.9 M forward + 83.1 M backward; Q: 6 × 44.2 M forward, 2 × 77.9 M parameter
        // gradients, 2 × 44.2 M input gradients.
        assert_eq!(flops, 683_933_696);
    }
}
