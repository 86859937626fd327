//! [`FusedLearner::update`]: the update of [`crate::Learner::update`] by hand. With more than one
//! thread the two critics (and the two policy passes) run side by side on rayon's pool, each
//! with a single-threaded `gemm`; only the policy's backward pass splits its matmuls.

use gemm::Parallelism;

use super::dense::{Cache, Layout, Wants, backward, forward};
use super::{CriticPass, FusedLearner, Net, PolicyPass};
use crate::batch::Batch;
use crate::config::Dims;
use crate::error::Result;
use crate::noise::standard_normal_values;
use crate::policy::HALF_LN_2PI;
use crate::update::UpdateMetrics;

/// Runs `a` and `b`, side by side on rayon's pool when `parallel`.
fn both<A: Send, B: Send>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

/// Policy forward on `obs` `[B, obs_dim]` and the reparameterised sample with `pass.eps`.
fn policy_pass(
    net: &Net,
    obs: &[f32],
    rows: usize,
    act: usize,
    bounds: (f32, f32),
    pass: &mut PolicyPass,
) {
    let n = rows * act;
    for buffer in [&mut pass.pre_tanh, &mut pass.action, &mut pass.std] {
        buffer.resize(n, 0.0);
    }
    pass.clamp_open.resize(n, false);
    pass.log_prob.resize(rows, 0.0);
    pass.cache.prepare(&net.layout, rows);
    pass.cache.x.copy_from_slice(obs);
    forward(&net.layout, &net.params, &mut pass.cache, Parallelism::None);
    let out = &pass.cache.y;
    let ln2 = std::f32::consts::LN_2;
    for (row, log_prob) in pass.log_prob.iter_mut().enumerate() {
        let mut total = 0.0f32;
        for j in 0..act {
            let k = row * act + j;
            let raw = out[row * 2 * act + act + j];
            let log_std = raw.clamp(bounds.0, bounds.1);
            let sigma = log_std.exp();
            let eps = pass.eps[k];
            let u = out[row * 2 * act + j] + sigma * eps;
            // log(1 − tanh²u) = 2(ln 2 − u − softplus(−2u)).
            let softplus = (-2.0 * u).max(0.0) + (-(2.0 * u).abs()).exp().ln_1p();
            total += -0.5 * eps * eps - log_std - HALF_LN_2PI as f32 - 2.0 * (ln2 - u - softplus);
            pass.pre_tanh[k] = u;
            pass.action[k] = u.tanh();
            pass.std[k] = sigma;
            pass.clamp_open[k] = raw >= bounds.0 && raw <= bounds.1;
        }
        *log_prob = total;
    }
}

/// Fills `cache.x` with `[obs | action]` rows and runs the critic with `params`.
fn critic_forward(
    cache: &mut Cache,
    layout: &Layout,
    params: &[f32],
    obs: &[f32],
    action: &[f32],
    dims: Dims,
    rows: usize,
) {
    cache.prepare(layout, rows);
    let width = layout.input();
    for r in 0..rows {
        let dst = &mut cache.x[r * width..(r + 1) * width];
        dst[..dims.obs_dim].copy_from_slice(&obs[r * dims.obs_dim..(r + 1) * dims.obs_dim]);
        dst[dims.obs_dim..].copy_from_slice(&action[r * dims.act_dim..(r + 1) * dims.act_dim]);
    }
    forward(layout, params, cache, Parallelism::None);
}

/// Critic step on (s, a) towards `target` `[B]`: returns (Σ (Q − y)², Σ Q, ‖∇‖²).
fn critic_step(
    net: &mut Net,
    side: &mut CriticPass,
    batch: &Batch,
    target: &[f32],
    dims: Dims,
) -> (f64, f64, f64) {
    let rows = batch.len();
    critic_forward(
        &mut side.data,
        &net.layout,
        &net.params,
        &batch.obs,
        &batch.action,
        dims,
        rows,
    );
    side.dy.resize(rows, 0.0);
    let (mut squared, mut q_sum) = (0.0f64, 0.0f64);
    for ((dy, q), y) in side.dy.iter_mut().zip(&side.data.y).zip(target) {
        let error = q - y;
        squared += (error * error) as f64;
        q_sum += *q as f64;
        *dy = error / rows as f32;
    }
    let wants = Wants {
        params: true,
        accumulate: false,
        input: false,
    };
    backward(
        &net.layout,
        &net.params,
        &mut net.grads,
        &side.data,
        &side.dy,
        &mut side.scratch,
        wants,
        Parallelism::None,
    );
    let grad_sq = sum_sq(&net.grads);
    net.adam.step(&mut net.params, &net.grads);
    (squared, q_sum, grad_sq)
}

fn mean(values: &[f32]) -> f64 {
    values.iter().map(|v| *v as f64).sum::<f64>() / values.len().max(1) as f64
}

fn sum_sq(values: &[f32]) -> f64 {
    values.iter().map(|v| (*v as f64) * (*v as f64)).sum()
}

fn polyak(target: &mut [f32], online: &[f32], tau: f32) {
    for (t, w) in target.iter_mut().zip(online) {
        *t = *w * tau + *t * (1.0 - tau);
    }
}

impl FusedLearner {
    /// One update, the same steps as [`crate::Learner::update`]; validates `batch` first.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateMetrics> {
        batch.validate(self.dims)?;
        let dims = self.dims;
        let (rows, act) = (batch.len(), dims.act_dim);
        let parallel = self.threads > 1;
        let bounds = (self.cfg.log_std_min as f32, self.cfg.log_std_max as f32);
        let b = &mut self.buffers;
        b.current.eps = standard_normal_values(&mut self.rng, rows * act);
        b.next.eps = standard_normal_values(&mut self.rng, rows * act);
        let (policy, q1, q2) = (&mut self.policy, &mut self.q1, &mut self.q2);
        let (q1_target, q2_target) = (&mut self.q1_target, &mut self.q2_target);
        let layout = q1.layout;

        // a ~ π(·|s) and a' ~ π(·|s').
        let (current, next) = (&mut b.current, &mut b.next);
        both(
            parallel,
            || policy_pass(policy, &batch.obs, rows, act, bounds, current),
            || policy_pass(policy, &batch.next_obs, rows, act, bounds, next),
        );
        let alpha = (self.log_alpha as f64).exp();
        // During the critic burn-in the policy and α stay as they are.
        let train_policy = self.updates >= self.cfg.critic_burn_in_updates;

        // Temperature: ∂J/∂log α = −(mean log π + target entropy).
        let gap = mean(&b.current.log_prob) + self.target_entropy;
        let alpha_loss = -(self.log_alpha as f64) * gap;
        self.last_alpha_grad = -gap as f32;
        if train_policy {
            let mut log_alpha = [self.log_alpha];
            self.alpha_adam.step(&mut log_alpha, &[-gap as f32]);
            self.log_alpha = log_alpha[0];
        }

        // Bootstrap target y = r + γ (1 − terminated)(min(Q̄1, Q̄2)(s', a') − α log π(a'|s')).
        let (side1, side2) = (&mut b.side1, &mut b.side2);
        let next_action = &b.next.action;
        both(
            parallel,
            || {
                critic_forward(
                    &mut side1.pi,
                    &layout,
                    q1_target,
                    &batch.next_obs,
                    next_action,
                    dims,
                    rows,
                )
            },
            || {
                critic_forward(
                    &mut side2.pi,
                    &layout,
                    q2_target,
                    &batch.next_obs,
                    next_action,
                    dims,
                    rows,
                )
            },
        );
        let gamma = self.cfg.gamma as f32;
        b.target.resize(rows, 0.0);
        for r in 0..rows {
            let q_lb = b.side1.pi.y[r].min(b.side2.pi.y[r]);
            let soft = q_lb - b.next.log_prob[r] * alpha as f32;
            b.target[r] = batch.reward[r] + (gamma - gamma * batch.terminated[r]) * soft;
        }

        // Critics, one Adam step each.
        let (side1, side2, target) = (&mut b.side1, &mut b.side2, &b.target);
        let ((sq1, qs1, g1), (sq2, qs2, g2)) = both(
            parallel,
            || critic_step(q1, side1, batch, target, dims),
            || critic_step(q2, side2, batch, target, dims),
        );
        let critic_loss = 0.5 * (sq1 + sq2) / rows as f64;
        let mean_q = 0.5 * (qs1 + qs2) / rows as f64;
        let critic_grad_norm = (g1 + g2).sqrt();

        // Policy against the updated critics: J = mean(α log π − min(Q1, Q2)(s, a_π)).
        let (side1, side2, action) = (&mut b.side1, &mut b.side2, &b.current.action);
        let (q1_params, q2_params) = (&q1.params, &q2.params);
        both(
            parallel,
            || {
                critic_forward(
                    &mut side1.pi,
                    &layout,
                    q1_params,
                    &batch.obs,
                    action,
                    dims,
                    rows,
                )
            },
            || {
                critic_forward(
                    &mut side2.pi,
                    &layout,
                    q2_params,
                    &batch.obs,
                    action,
                    dims,
                    rows,
                )
            },
        );
        let inv_rows = 1.0 / rows as f32;
        let mut policy_loss = 0.0f64;
        let mut q_lb_abs = 0.0f64;
        for r in 0..rows {
            let first = b.side1.pi.y[r] <= b.side2.pi.y[r];
            let q_lb = if first {
                b.side1.pi.y[r]
            } else {
                b.side2.pi.y[r]
            };
            q_lb_abs += f64::from(q_lb.abs());
            policy_loss += (alpha as f32 * b.current.log_prob[r] - q_lb) as f64;
            b.side1.dy[r] = if first { -inv_rows } else { 0.0 };
            b.side2.dy[r] = if first { 0.0 } else { -inv_rows };
        }
        policy_loss /= rows as f64;
        let input_only = Wants {
            params: false,
            accumulate: false,
            input: true,
        };
        let (side1, side2) = (&mut b.side1, &mut b.side2);
        let backward_input = |side: &mut CriticPass, params: &[f32]| {
            backward(
                &layout,
                params,
                &mut [],
                &side.pi,
                &side.dy,
                &mut side.scratch,
                input_only,
                Parallelism::None,
            );
        };
        both(
            parallel,
            || backward_input(side1, q1_params),
            || backward_input(side2, q2_params),
        );
        b.d_action.resize(rows * act, 0.0);
        let width = layout.input();
        // λ_a mean ‖a‖² adds 2 λ_a a / rows to ∂J/∂a.
        let penalty = self.cfg.action_penalty as f32;
        for r in 0..rows {
            for j in 0..act {
                let column = r * width + dims.obs_dim + j;
                let a = b.current.action[r * act + j];
                b.d_action[r * act + j] = b.side1.scratch.dx[column]
                    + b.side2.scratch.dx[column]
                    + 2.0 * penalty * a * inv_rows;
                policy_loss += f64::from(penalty * a * a * inv_rows);
            }
        }

        // Through a = tanh(u), u = μ + σε, and log π = Σ(−½ε² − log σ − ½ln2π − log(1 − tanh²u)).
        b.d_policy_out.resize(rows * 2 * act, 0.0);
        let alpha_over_rows = alpha as f32 * inv_rows;
        let pass = &b.current;
        for r in 0..rows {
            for j in 0..act {
                let k = r * act + j;
                let a = pass.action[k];
                // ∂(−log(1 − tanh²u))/∂u = 2 tanh u.
                let d_u = b.d_action[k] * (1.0 - a * a) + alpha_over_rows * 2.0 * a;
                let d_log_std = if pass.clamp_open[k] {
                    d_u * pass.std[k] * pass.eps[k] - alpha_over_rows
                } else {
                    0.0
                };
                b.d_policy_out[r * 2 * act + j] = d_u;
                b.d_policy_out[r * 2 * act + act + j] = d_log_std;
            }
        }
        // λ_BC q̄ Σ_rj w_rj (tanh μ_rj − â_rj)² / B adds 2 λ_BC q̄ w (tanh μ − â)(1 − tanh² μ) / B
        // to ∂J/∂μ, with q̄ = max(1, mean |Q_LB|) held constant.
        let mut bc_sum = 0.0f64;
        if batch.has_expert() {
            let bc_scale = (self.cfg.bc_weight * (q_lb_abs / rows as f64).max(1.0)) as f32;
            let out = &pass.cache.y;
            for r in 0..rows {
                for j in 0..act {
                    let weight = batch.expert_weight[r * act + j];
                    let m = out[r * 2 * act + j].tanh();
                    let gap = m - batch.expert_action[r * act + j];
                    bc_sum += f64::from(weight * gap * gap);
                    b.d_policy_out[r * 2 * act + j] +=
                        2.0 * bc_scale * weight * gap * (1.0 - m * m) * inv_rows;
                }
            }
            policy_loss += f64::from(bc_scale) * bc_sum / rows as f64;
        }
        let bc_error = crate::update::bc_error(
            bc_sum / rows as f64,
            rows,
            batch.expert_weight.iter().map(|w| f64::from(*w)).sum(),
        );
        let gemm_par = if parallel {
            Parallelism::Rayon(self.threads)
        } else {
            Parallelism::None
        };
        let params_only = Wants {
            params: true,
            accumulate: false,
            input: false,
        };
        let scratch = &mut b.side1.scratch;
        backward(
            &policy.layout,
            &policy.params,
            &mut policy.grads,
            &pass.cache,
            &b.d_policy_out,
            scratch,
            params_only,
            gemm_par,
        );
        let policy_grad_norm = sum_sq(&policy.grads).sqrt();
        if train_policy {
            policy.adam.step(&mut policy.params, &policy.grads);
        }

        // Targets: w̄ ← τ w + (1 − τ) w̄.
        let tau = self.cfg.tau as f32;
        both(
            parallel,
            || polyak(q1_target, &q1.params, tau),
            || polyak(q2_target, &q2.params, tau),
        );
        self.updates += 1;
        Ok(UpdateMetrics {
            critic_loss,
            policy_loss,
            alpha_loss,
            alpha,
            mean_q,
            entropy: -mean(&b.current.log_prob),
            critic_grad_norm,
            policy_grad_norm,
            bc_error,
        })
    }
}
