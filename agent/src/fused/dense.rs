//! Three-layer ReLU MLPs on flat f32 buffers with hand-written backward passes.
//!
//! A network's parameters live in one flat `Vec<f32>`: for each layer, W `[in, out]` row-major
//! (the transpose of PyTorch's `[out, in]`, so that Y = X W feeds `gemm` without a transposed
//! operand) followed by b `[out]`. Activations are row-major `[rows, features]`.

use gemm::Parallelism;

/// Offsets of one layer inside a network's flat parameter buffer.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Dense {
    pub in_dim: usize,
    pub out_dim: usize,
    pub w_off: usize,
    pub b_off: usize,
}

/// The layout of `in → h0 → h1 → out`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Layout {
    pub layers: [Dense; 3],
    pub len: usize,
}

impl Layout {
    pub fn new(input: usize, hidden: [usize; 2], output: usize) -> Self {
        let sizes = [input, hidden[0], hidden[1], output];
        let mut offset = 0;
        let layers = std::array::from_fn(|i| {
            let (in_dim, out_dim) = (sizes[i], sizes[i + 1]);
            let layer = Dense {
                in_dim,
                out_dim,
                w_off: offset,
                b_off: offset + in_dim * out_dim,
            };
            offset += in_dim * out_dim + out_dim;
            layer
        });
        Self {
            layers,
            len: offset,
        }
    }

    pub fn input(&self) -> usize {
        self.layers[0].in_dim
    }
}

/// Forward activations of one pass: input `x`, hidden `h1`, `h2` (after ReLU), output `y`.
#[derive(Debug, Default)]
pub(crate) struct Cache {
    pub rows: usize,
    pub x: Vec<f32>,
    pub h1: Vec<f32>,
    pub h2: Vec<f32>,
    pub y: Vec<f32>,
}

impl Cache {
    /// Sizes the buffers for `rows` rows of `layout` (no reallocation once large enough).
    pub fn prepare(&mut self, layout: &Layout, rows: usize) {
        let [l1, l2, l3] = layout.layers;
        self.rows = rows;
        self.x.resize(rows * l1.in_dim, 0.0);
        self.h1.resize(rows * l1.out_dim, 0.0);
        self.h2.resize(rows * l2.out_dim, 0.0);
        self.y.resize(rows * l3.out_dim, 0.0);
    }
}

/// Backward scratch: gradients w.r.t. `h2`, `h1` and the input.
#[derive(Debug, Default)]
pub(crate) struct Scratch {
    pub dh2: Vec<f32>,
    pub dh1: Vec<f32>,
    pub dx: Vec<f32>,
}

/// A strided matrix operand: element (i, j) at `data[i * rs + j * cs]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl Mat<'_> {
    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }
}

/// Below this many rows (an actor's few observations) `gemm`'s packing of the whole weight
/// matrix costs more than the product; [`small_matmul`] streams the weights instead.
const SMALL_ROWS: usize = 4;

/// [`matmul`] for a few rows: axpy over contiguous weight rows when `rhs.cs == 1`, otherwise
/// dot products over contiguous weight columns (`rhs.rs == 1`, the transposed case).
fn small_matmul(
    dst: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    lhs: Mat,
    rhs: Mat,
    accumulate: bool,
) {
    if !accumulate {
        dst[..m * n].fill(0.0);
    }
    for i in 0..m {
        let out = &mut dst[i * n..(i + 1) * n];
        if rhs.cs == 1 {
            for kk in 0..k {
                let a = lhs.data[i * lhs.rs + kk * lhs.cs];
                let row = &rhs.data[kk * rhs.rs..kk * rhs.rs + n];
                for (o, w) in out.iter_mut().zip(row) {
                    *o += a * w;
                }
            }
        } else {
            let lhs_row: Vec<f32> = (0..k)
                .map(|kk| lhs.data[i * lhs.rs + kk * lhs.cs])
                .collect();
            for (j, o) in out.iter_mut().enumerate() {
                let column = &rhs.data[j * rhs.cs..];
                *o += dot(&lhs_row, column, k, rhs.rs);
            }
        }
    }
}

/// Σ_kk a[kk] · b[kk · stride] with eight partial sums (so that it vectorises when stride = 1).
fn dot(a: &[f32], b: &[f32], k: usize, stride: usize) -> f32 {
    if stride != 1 {
        return (0..k).map(|kk| a[kk] * b[kk * stride]).sum();
    }
    let (a, b) = (&a[..k], &b[..k]);
    let mut lanes = [0.0f32; 8];
    let (a_chunks, b_chunks) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = a_chunks
        .remainder()
        .iter()
        .zip(b_chunks.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in a_chunks.zip(b_chunks) {
        for lane in 0..8 {
            lanes[lane] += x[lane] * y[lane];
        }
    }
    lanes.iter().sum::<f32>() + tail
}

#[cfg(test)]
thread_local! {
    /// 2·m·n·k of every [`matmul`] on this thread, so that tests can check
    /// [`super::flops::update_matmul_flops`] against the products an update really runs.
    pub(crate) static MATMUL_FLOPS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// dst[m, n] (row-major, stride n) = (accumulate ? dst : 0) + lhs[m, k] · rhs[k, n].
#[allow(clippy::too_many_arguments)] // a BLAS-shaped call: sizes, operands, mode, threads
pub(crate) fn matmul(
    dst: &mut [f32],
    m: usize,
    n: usize,
    k: usize,
    lhs: Mat,
    rhs: Mat,
    accumulate: bool,
    par: Parallelism,
) {
    assert!(
        dst.len() >= m * n && lhs.fits(m, k) && rhs.fits(k, n),
        "matmul operand too small"
    );
    #[cfg(test)]
    MATMUL_FLOPS.with(|flops| flops.set(flops.get() + 2 * (m * n * k) as u64));
    if m < SMALL_ROWS {
        small_matmul(dst, m, n, k, lhs, rhs, accumulate);
        return;
    }
    // SAFETY: the assertion above keeps every index gemm touches inside the three slices; dst
    // is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// y = x W + b (then ReLU if `relu`), x `[rows, in]`, y `[rows, out]`.
fn linear_forward(
    params: &[f32],
    layer: Dense,
    x: &[f32],
    y: &mut [f32],
    rows: usize,
    relu: bool,
    par: Parallelism,
) {
    let bias = &params[layer.b_off..layer.b_off + layer.out_dim];
    for row in y.chunks_exact_mut(layer.out_dim).take(rows) {
        row.copy_from_slice(bias);
    }
    let weight = Mat {
        data: &params[layer.w_off..layer.b_off],
        rs: layer.out_dim,
        cs: 1,
    };
    let input = Mat {
        data: x,
        rs: layer.in_dim,
        cs: 1,
    };
    matmul(
        y,
        rows,
        layer.out_dim,
        layer.in_dim,
        input,
        weight,
        true,
        par,
    );
    if relu {
        for v in &mut y[..rows * layer.out_dim] {
            *v = v.max(0.0);
        }
    }
}

/// Forward through all three layers; `cache.x` holds the input.
pub(crate) fn forward(layout: &Layout, params: &[f32], cache: &mut Cache, par: Parallelism) {
    let [l1, l2, l3] = layout.layers;
    let rows = cache.rows;
    linear_forward(params, l1, &cache.x, &mut cache.h1, rows, true, par);
    linear_forward(params, l2, &cache.h1, &mut cache.h2, rows, true, par);
    linear_forward(params, l3, &cache.h2, &mut cache.y, rows, false, par);
}

/// Parameter gradients of one layer from its input `x` `[rows, in]` and output gradient
/// `dy` `[rows, out]`: dW = xᵀ dy, db = Σ_rows dy (added to `grads` if `accumulate`).
fn layer_param_grads(
    grads: &mut [f32],
    layer: Dense,
    x: &[f32],
    dy: &[f32],
    rows: usize,
    accumulate: bool,
    par: Parallelism,
) {
    let x_t = Mat {
        data: x,
        rs: 1,
        cs: layer.in_dim,
    };
    let dy_mat = Mat {
        data: dy,
        rs: layer.out_dim,
        cs: 1,
    };
    let (dw, db) =
        grads[layer.w_off..layer.b_off + layer.out_dim].split_at_mut(layer.b_off - layer.w_off);
    matmul(
        dw,
        layer.in_dim,
        layer.out_dim,
        rows,
        x_t,
        dy_mat,
        accumulate,
        par,
    );
    if !accumulate {
        db.fill(0.0);
    }
    for row in dy.chunks_exact(layer.out_dim).take(rows) {
        for (g, d) in db.iter_mut().zip(row) {
            *g += d;
        }
    }
}

/// dx = dy Wᵀ, dy `[rows, out]`, dx `[rows, in]`; then dx ⊙= (h > 0) if `relu_of` is given.
fn layer_input_grad(
    params: &[f32],
    layer: Dense,
    dy: &[f32],
    dx: &mut [f32],
    rows: usize,
    relu_of: Option<&[f32]>,
    par: Parallelism,
) {
    let dy_mat = Mat {
        data: dy,
        rs: layer.out_dim,
        cs: 1,
    };
    let weight_t = Mat {
        data: &params[layer.w_off..layer.b_off],
        rs: 1,
        cs: layer.out_dim,
    };
    matmul(
        dx,
        rows,
        layer.in_dim,
        layer.out_dim,
        dy_mat,
        weight_t,
        false,
        par,
    );
    if let Some(h) = relu_of {
        // Branch-free so that it vectorises (about half the units are inactive).
        for (g, h) in dx[..rows * layer.in_dim].iter_mut().zip(h) {
            *g = if *h > 0.0 { *g } else { 0.0 };
        }
    }
}

/// What a backward pass computes.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wants {
    /// Write (or add, with `accumulate`) parameter gradients into `grads`.
    pub params: bool,
    /// Add to existing parameter gradients instead of overwriting them.
    pub accumulate: bool,
    /// Leave ∂L/∂x `[rows, in]` in `scratch.dx`.
    pub input: bool,
}

/// Backward from `dy` `[rows, out]` through the pass recorded in `cache`.
#[allow(clippy::too_many_arguments)] // params and grads are separate borrows on purpose
pub(crate) fn backward(
    layout: &Layout,
    params: &[f32],
    grads: &mut [f32],
    cache: &Cache,
    dy: &[f32],
    scratch: &mut Scratch,
    wants: Wants,
    par: Parallelism,
) {
    let [l1, l2, l3] = layout.layers;
    let rows = cache.rows;
    scratch.dh2.resize(rows * l3.in_dim, 0.0);
    scratch.dh1.resize(rows * l2.in_dim, 0.0);
    scratch.dx.resize(rows * l1.in_dim, 0.0);
    if wants.params {
        layer_param_grads(grads, l3, &cache.h2, dy, rows, wants.accumulate, par);
    }
    layer_input_grad(params, l3, dy, &mut scratch.dh2, rows, Some(&cache.h2), par);
    if wants.params {
        layer_param_grads(
            grads,
            l2,
            &cache.h1,
            &scratch.dh2,
            rows,
            wants.accumulate,
            par,
        );
    }
    layer_input_grad(
        params,
        l2,
        &scratch.dh2,
        &mut scratch.dh1,
        rows,
        Some(&cache.h1),
        par,
    );
    if wants.params {
        layer_param_grads(
            grads,
            l1,
            &cache.x,
            &scratch.dh1,
            rows,
            wants.accumulate,
            par,
        );
    }
    if wants.input {
        layer_input_grad(params, l1, &scratch.dh1, &mut scratch.dx, rows, None, par);
    }
}

/// Adam moments of one flat parameter buffer.
#[derive(Debug, Clone)]
pub(crate) struct Adam {
    pub lr: f64,
    pub step: i32,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

/// β1, β2, ε of every optimiser (the PyTorch and candle defaults).
pub(crate) const ADAM_BETA1: f64 = 0.9;
pub(crate) const ADAM_BETA2: f64 = 0.999;
pub(crate) const ADAM_EPS: f64 = 1e-8;

impl Adam {
    pub fn new(len: usize, lr: f64) -> Self {
        Self {
            lr,
            step: 0,
            m: vec![0.0; len],
            v: vec![0.0; len],
        }
    }

    /// One Adam step (weight decay 0), in one pass over the buffers; the same arithmetic as
    /// `candle_nn::AdamW`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        self.step += 1;
        let scale_m = (1.0 / (1.0 - ADAM_BETA1.powi(self.step))) as f32;
        let scale_v = (1.0 / (1.0 - ADAM_BETA2.powi(self.step))) as f32;
        let (b1, b2) = (ADAM_BETA1 as f32, ADAM_BETA2 as f32);
        let (c1, c2) = ((1.0 - ADAM_BETA1) as f32, (1.0 - ADAM_BETA2) as f32);
        let (lr, eps) = (self.lr as f32, ADAM_EPS as f32);
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = *m * b1 + *g * c1;
            *v = *v * b2 + (*g * *g) * c2;
            let adjusted = (*m * scale_m) / ((*v * scale_v).sqrt() + eps);
            *p -= adjusted * lr;
        }
    }
}

#[cfg(test)]
mod adam_tests {
    use super::*;

    /// Kingma & Ba (2015), Algorithm 1, written out in f64 for one parameter: three steps
    /// with gradients 0.5, −2 and 1e-3 from θ = 1, lr 0.1.
    fn reference(grads: &[f64]) -> f64 {
        let (mut theta, mut m, mut v) = (1.0f64, 0.0f64, 0.0f64);
        for (t, g) in grads.iter().enumerate() {
            let t = (t + 1) as i32;
            m = 0.9 * m + 0.1 * g;
            v = 0.999 * v + 0.001 * g * g;
            let m_hat = m / (1.0 - 0.9f64.powi(t));
            let v_hat = v / (1.0 - 0.999f64.powi(t));
            theta -= 0.1 * m_hat / (v_hat.sqrt() + 1e-8);
        }
        theta
    }

    #[test]
    fn adam_steps_match_the_written_out_algorithm_with_bias_correction() {
        let grads = [0.5, -2.0, 1e-3];
        let mut adam = Adam::new(1, 0.1);
        let mut theta = [1.0f32];
        for (k, g) in grads.iter().enumerate() {
            adam.step(&mut theta, &[*g as f32]);
            let want = reference(&grads[..=k]);
            assert!(
                (f64::from(theta[0]) - want).abs() < 1e-6,
                "step {}: {} against {want}",
                k + 1,
                theta[0]
            );
        }
        // Without bias correction the first step would be 0.1 · 0.05 / (√0.00025) ≈ 0.0316,
        // not lr: the reference's first step is lr · sign(g).
        assert!((reference(&grads[..1]) - 0.9).abs() < 1e-6);
    }
}
