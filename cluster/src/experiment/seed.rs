//! One seed of an experiment: environments and updates in turn.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use capture_agent::{Batch, Dims, FusedActor, OacConfig};
use capture_learner::engine::Engine;
use capture_replay::buffer::RingBuffer;
use capture_replay::{Transition, Transitions};
use capture_sim::control::{ApproachEnv, Environment, Reacher, ReacherConfig};
use capture_sim::task::vec_env::episode_seed;
use capture_sim::task::{TaskConfig, scenario};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use super::evaluation::{Best, UpdateTotals, eval_line, evaluate};
use super::{Algo, Experiment, FingerContact, Result, Task, io_error};
use crate::error::ClusterError;

/// The hyperparameters: the `oac-reference` preset, SAC with the shift off, the task's warm-up.
fn agent_config(args: &Experiment, seed: u64) -> OacConfig {
    let mut cfg = OacConfig::oac_reference();
    cfg.seed = seed;
    cfg.warmup_steps = args.warmup.unwrap_or(match args.task {
        Task::Reacher => 1000,
        Task::Approach => cfg.warmup_steps,
    });
    cfg.buffer_capacity = cfg.buffer_capacity.min(args.steps.max(cfg.batch_size));
    if let Some(gamma) = args.gamma {
        cfg.gamma = gamma;
    }
    if let Some(target) = args.target_entropy {
        cfg.target_entropy = Some(target);
    }
    match args.algo {
        Algo::Sac => (cfg.beta_ub, cfg.delta) = (0.0, 0.0),
        Algo::Oac => {
            cfg.beta_ub = args.beta_ub.unwrap_or(cfg.beta_ub);
            cfg.delta = args.delta.unwrap_or(cfg.delta);
        }
    }
    cfg
}

fn make_env(args: &Experiment) -> Result<Box<dyn Environment>> {
    Ok(match args.task {
        Task::Reacher => Box::new(Reacher::new(ReacherConfig::default())?),
        Task::Approach => {
            let a = &args.approach;
            let mut config = TaskConfig {
                time_limit_s: a.time_limit_s,
                ..TaskConfig::default()
            };
            config.action.arm = a.arm_action;
            config.reward.corridor_measure = a.corridor;
            config.stage.end_on_finger_contact_in_approach = a.finger_contact == FingerContact::End;
            Box::new(
                ApproachEnv::new(config, scenario::find(&a.scenario, &[])?)?
                    .with_action_repeat(a.action_repeat)?
                    .with_progress_reward(a.progress_reward)?,
            )
        }
    })
}

/// Writes one JSON object per line, flushed at once.
struct Metrics(File, PathBuf);

impl Metrics {
    fn create(path: PathBuf) -> Result<Self> {
        let file = File::create(&path).map_err(|e| io_error(&path, e))?;
        Ok(Self(file, path))
    }

    fn write(&mut self, value: serde_json::Value) -> Result<()> {
        writeln!(self.0, "{value}")
            .and_then(|()| self.0.flush())
            .map_err(|e| io_error(&self.1, e))
    }
}

pub(super) fn train_seed(args: &Experiment, seed: u64, dir: &Path) -> Result<()> {
    let cfg = agent_config(args, seed);
    let mut envs = (0..args.envs)
        .map(|_| make_env(args))
        .collect::<Result<Vec<_>>>()?;
    let mut eval_env = make_env(args)?;
    let dims = Dims {
        obs_dim: envs[0].obs_dim(),
        act_dim: envs[0].act_dim(),
    };
    let eval_every = args.eval_every.unwrap_or(match args.task {
        Task::Reacher => 1000,
        Task::Approach => 2000,
    });
    let eval_episodes = args.eval_episodes.unwrap_or(match args.task {
        Task::Reacher => 10,
        Task::Approach => 1,
    });
    let a = &args.approach;
    let config = serde_json::to_string_pretty(&json!({
        "task": args.task.name(), "algo": args.algo.name(), "label": args.label,
        "seed": seed,
        "steps": args.steps, "envs": args.envs, "eval_every": eval_every,
        "eval_episodes": eval_episodes, "refresh_every": args.refresh_every,
        "threads": args.threads, "learner_backend": args.learner_backend,
        "scenario": a.scenario,
        "approach_time_limit_s": a.time_limit_s,
        "arm_action": a.arm_action, "action_repeat": a.action_repeat,
        "progress_reward": a.progress_reward, "corridor": a.corridor,
        "finger_contact": a.finger_contact, "demonstrators": args.demonstrators,
        "agent": cfg,
    }))
    .map_err(|e| ClusterError::Run(format!("config.json: {e}")))?;
    let config_path = dir.join("config.json");
    std::fs::write(&config_path, config).map_err(|e| io_error(&config_path, e))?;
    let mut metrics = Metrics::create(dir.join("metrics.jsonl"))?;
    let mut learner = Engine::new(args.learner_backend, &cfg, dims)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0FAC_7105);
    let mut refreshes = 0u64;
    let mut actor = FusedActor::from_bytes(&learner.actor_bytes()?, &cfg, dims, seed)?;
    let mut replay = RingBuffer::new(dims.obs_dim, dims.act_dim, cfg.buffer_capacity.max(1));
    let mut totals = UpdateTotals::default();
    let start = Instant::now();

    let k = envs.len();
    let mut episodes = vec![0u64; k];
    let mut returns = vec![0.0f64; k];
    let mut lengths = vec![0usize; k];
    let mut obs = Vec::with_capacity(k * dims.obs_dim);
    for (index, env) in envs.iter_mut().enumerate() {
        obs.extend(env.reset(episode_seed(seed, index, 0))?);
        if index < args.demonstrators && env.demonstration().is_none() {
            return Err(ClusterError::Run(format!(
                "the {} task has no scripted expert for demonstrators",
                args.task.name()
            )));
        }
    }
    let mut env_steps = 0usize;
    let mut next_eval = 0usize;
    let mut best = Best::new(dir);
    while env_steps < args.steps {
        if env_steps >= next_eval {
            let eval = evaluate(eval_env.as_mut(), &learner, &cfg, dims, eval_episodes)?;
            let is_best = best.offer(eval.mean_return, &learner)?;
            metrics.write(eval_line(
                &eval, env_steps, &learner, &totals, &start, false, is_best,
            ))?;
            totals = UpdateTotals::default();
            next_eval += eval_every;
        }
        let mut actions = if env_steps < cfg.warmup_steps {
            (0..k * dims.act_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect()
        } else {
            actor.explore(&obs)?
        };
        for (index, env) in envs.iter_mut().enumerate().take(args.demonstrators) {
            let demonstration = env
                .demonstration()
                .ok_or_else(|| ClusterError::Run("the scripted expert gave no action".into()))?;
            actions[index * dims.act_dim..(index + 1) * dims.act_dim]
                .copy_from_slice(&demonstration);
        }
        let mut rows = Transitions::with_capacity(dims.obs_dim, dims.act_dim, k);
        for (index, env) in envs.iter_mut().enumerate() {
            let (o, a) = (index * dims.obs_dim, index * dims.act_dim);
            let action = &actions[a..a + dims.act_dim];
            let t = env.step(action)?;
            rows.push(Transition {
                obs: &obs[o..o + dims.obs_dim],
                action,
                reward: t.reward as f32,
                next_obs: &t.observation,
                terminated: t.terminated,
                truncated: t.truncated,
                extras: &[],
            })?;
            returns[index] += t.reward;
            lengths[index] += 1;
            env_steps += 1;
            let next = if t.done() {
                let kind = if index < args.demonstrators {
                    "demonstration"
                } else {
                    "episode"
                };
                metrics.write(json!({
                    "kind": kind, "env_steps": env_steps, "episode_return": returns[index],
                    "episode_length": lengths[index], "success": t.success,
                    "terminated": t.terminated, "wall_s": start.elapsed().as_secs_f64(),
                }))?;
                episodes[index] += 1;
                (returns[index], lengths[index]) = (0.0, 0);
                env.reset(episode_seed(seed, index, episodes[index]))?
            } else {
                t.observation
            };
            obs[o..o + dims.obs_dim].copy_from_slice(&next);
        }
        replay.push(&rows);
        if env_steps >= cfg.warmup_steps && replay.len() >= cfg.batch_size {
            for _ in 0..k {
                let (sampled, _) = replay.sample(&mut rng, cfg.batch_size);
                let batch = Batch {
                    obs: sampled.obs,
                    action: sampled.action,
                    reward: sampled.reward,
                    next_obs: sampled.next_obs,
                    terminated: sampled.terminated,
                    ..Batch::default()
                };
                let m = learner.update(&batch)?;
                totals.count += 1;
                totals.critic_loss += m.critic_loss;
                totals.policy_loss += m.policy_loss;
                totals.alpha += m.alpha;
                totals.entropy += m.entropy;
                totals.mean_q += m.mean_q;
                if learner.updates().is_multiple_of(args.refresh_every.max(1)) {
                    refreshes += 1;
                    let noise_seed = seed ^ refreshes.wrapping_mul(0xA24B_AED4_963E_E407);
                    actor =
                        FusedActor::from_bytes(&learner.actor_bytes()?, &cfg, dims, noise_seed)?;
                }
            }
        }
    }
    let eval = evaluate(eval_env.as_mut(), &learner, &cfg, dims, eval_episodes)?;
    let is_best = best.offer(eval.mean_return, &learner)?;
    metrics.write(eval_line(
        &eval, env_steps, &learner, &totals, &start, true, is_best,
    ))?;
    learner.save(&dir.join("learner.safetensors"))?;
    tracing::info!(
        task = args.task.name(),
        algo = args.algo.name(),
        seed,
        env_steps,
        eval_return = eval.mean_return,
        wall_s = start.elapsed().as_secs_f64(),
        "seed finished"
    );
    Ok(())
}
