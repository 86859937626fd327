//! Raw physics throughput: `capture bench physics`.

use crate::Result;
use crate::physics::Physics;
use crate::planner::CapturePlanner;
use crate::targets::TargetKind;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Steps per second of one target's scene.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsRow {
    pub target: String,
    pub min_steps_per_s: f64,
    pub median_steps_per_s: f64,
    pub max_steps_per_s: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsReport {
    pub benchmark: &'static str,
    pub timestep_s: f64,
    pub steps_per_round: usize,
    pub rounds: usize,
    pub targets: Vec<PhysicsRow>,
}

/// Steps each target's scene with the hand closing on the target from the capture pose (so
/// contacts are part of the cost), on the calling thread.
pub fn physics(steps: usize, rounds: usize) -> Result<PhysicsReport> {
    let mut rows = Vec::new();
    for kind in TargetKind::ALL {
        let mut rates = Vec::with_capacity(rounds);
        for _ in 0..rounds.max(1) {
            let mut physics = Physics::at_capture_pose(kind)?;
            physics.set_finger_torques_closing(1.0);
            let start = Instant::now();
            physics.step_n(steps)?;
            rates.push(steps as f64 / start.elapsed().as_secs_f64());
        }
        rates.sort_by(f64::total_cmp);
        rows.push(PhysicsRow {
            target: kind.name().to_string(),
            min_steps_per_s: rates[0],
            median_steps_per_s: rates[rates.len() / 2],
            max_steps_per_s: rates[rates.len() - 1],
        });
    }
    Ok(PhysicsReport {
        benchmark: "physics",
        timestep_s: crate::scene::TIMESTEP,
        steps_per_round: steps,
        rounds,
        targets: rows,
    })
}

/// Environment throughput beside the raw physics rate (`capture bench env`).
#[derive(Debug, Clone, Serialize)]
pub struct EnvReport {
    pub benchmark: &'static str,
    pub scenario: String,
    pub substeps: usize,
    /// Raw physics steps/s of the same scene under the same torques.
    pub physics_steps_per_s: f64,
    /// The ceiling for environment steps: physics rate / substeps.
    pub physics_bound_env_steps_per_s: f64,
    /// One `CaptureEnv`, env steps/s.
    pub single_env_steps_per_s: f64,
    /// Share of the single environment's `step` time spent outside the physics substeps,
    /// measured inside the same steps (so both see the same states and load).
    pub wrapper_overhead: f64,
    /// The same share estimated against the separate raw-physics rounds (state distribution and
    /// machine load differ, so it is noisier).
    pub wrapper_overhead_vs_raw: f64,
    /// Mean time of one `reset` (scenario draw with IK checks), ms.
    pub reset_ms: f64,
    pub vectorized: Vec<VecEnvRow>,
    /// One `CaptureEnv` per capture planner, side by side.
    pub planners: Vec<PlannerRow>,
    /// One `CaptureEnv` per action space (`task::action`) and with the open-hand hold off,
    /// timed in alternating rounds.
    pub variants: Vec<VariantRow>,
}

/// One configuration of the environment's control path.
#[derive(Debug, Clone, Serialize)]
pub struct VariantRow {
    pub variant: String,
    /// Env steps/s (median of rounds).
    pub env_steps_per_s: f64,
    /// Against the default configuration (torques with the open-hand hold) of the same rounds.
    pub ratio_to_default: f64,
}

/// The cost of one capture planner (g = f(p_t, r_t)), which the environment calls once per
/// control step.
#[derive(Debug, Clone, Serialize)]
pub struct PlannerRow {
    pub planner: String,
    /// One `plan` call on the target poses the episode went through, µs (median of rounds).
    pub plan_us: f64,
    /// One `CaptureEnv` taking g from this planner, env steps/s.
    pub env_steps_per_s: f64,
    /// `plan_us` as a share of one env step at `env_steps_per_s`.
    pub plan_share_of_step: f64,
}

/// One vectorised configuration.
#[derive(Debug, Clone, Serialize)]
pub struct VecEnvRow {
    pub envs: usize,
    pub threads: usize,
    /// Environment steps per second summed over all instances, automatic resets included.
    pub env_steps_per_s: f64,
    /// Versus one single environment.
    pub speedup: f64,
}

/// Measures `steps` control steps per configuration with seeded random actions; then one
/// environment per entry of `planners`.
pub fn env(
    steps: usize,
    scenario_name: &str,
    threads: usize,
    planners: &[Arc<dyn CapturePlanner>],
) -> Result<EnvReport> {
    use crate::task::{ACT_DIM, CaptureEnv, TaskConfig, VecEnv, scenario};
    use rand::{Rng, SeedableRng};
    let spec = scenario::find(scenario_name, &[])?;
    let config = TaskConfig::default();
    let substeps = config.substeps();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut action = move || -> Vec<f32> {
        (0..ACT_DIM)
            .map(|_| rng.random_range(-0.3f32..0.3))
            .collect()
    };

    // Raw physics and the wrapper are timed in alternating rounds, so that both see the same
    // machine load; the report gives the medians.
    let mut env = CaptureEnv::new(config.clone())?;
    env.reset(0, &spec)?;
    let scenario = env
        .scenario()
        .cloned()
        .ok_or(crate::SimError::EpisodeOver)?;
    let mut physics = Physics::new(&crate::scene::SceneOptions::new(
        scenario.target,
        scenario.target_pose,
    ))?;
    physics.reset_robot(&crate::ik::with_open_hand(&scenario.start_arm));
    let limits = crate::robot::torque_limits();
    const ROUNDS: usize = 5;
    let per_round = (steps / ROUNDS).max(1);
    let mut raw_rates = Vec::with_capacity(ROUNDS);
    let mut env_rates = Vec::with_capacity(ROUNDS);
    let mut total_env_seconds = 0.0;
    for _ in 0..ROUNDS {
        let physics_steps = per_round * substeps;
        let start = Instant::now();
        for k in 0..physics_steps {
            if k % substeps == 0 {
                let tau: Vec<f64> = action()
                    .iter()
                    .zip(&limits)
                    .map(|(a, l)| f64::from(*a) * l)
                    .collect();
                physics.set_torques(&tau)?;
            }
            if physics.step().is_err() {
                physics.reset_robot(&crate::ik::with_open_hand(&scenario.start_arm));
                physics.set_target_pose(&scenario.target_pose);
            }
        }
        raw_rates.push(physics_steps as f64 / start.elapsed().as_secs_f64());
        // The environment; resets are excluded from the timing.
        let mut elapsed = 0.0;
        for done_steps in 0..per_round {
            let a = action();
            let start = Instant::now();
            let result = env.step(&a)?;
            elapsed += start.elapsed().as_secs_f64();
            if result.terminated || result.truncated {
                env.reset(done_steps as u64, &spec)?;
            }
        }
        env_rates.push(per_round as f64 / elapsed);
        total_env_seconds += elapsed;
    }
    let physics_rate = median(raw_rates);
    let single = median(env_rates);
    let resets = 20;
    let start = Instant::now();
    for seed in 0..resets {
        env.reset(1000 + seed, &spec)?;
    }
    let reset_ms = start.elapsed().as_secs_f64() * 1e3 / resets as f64;

    let mut vectorized = Vec::new();
    for n in [1usize, 2, 4, 8] {
        let mut vec_env = VecEnv::new(n, config.clone(), spec.clone(), 1, threads.min(n))?;
        vec_env.reset()?;
        let rounds = (steps / n).max(1);
        let mut elapsed = 0.0;
        for _ in 0..rounds {
            let actions: Vec<f32> = (0..n).flat_map(|_| action()).collect();
            let start = Instant::now();
            vec_env.step(&actions)?;
            elapsed += start.elapsed().as_secs_f64();
        }
        let rate = (rounds * n) as f64 / elapsed;
        vectorized.push(VecEnvRow {
            envs: n,
            threads: threads.min(n),
            env_steps_per_s: rate,
            speedup: rate / single,
        });
    }
    let mut planner_rows = Vec::new();
    for planner in planners {
        planner_rows.push(planner_row(
            planner.clone(),
            &config,
            &spec,
            steps,
            &mut action,
        )?);
    }
    let variants = variant_rows(&config, &spec, steps, &mut action)?;
    let bound = physics_rate / substeps as f64;
    Ok(EnvReport {
        benchmark: "env",
        scenario: scenario_name.to_string(),
        substeps,
        physics_steps_per_s: physics_rate,
        physics_bound_env_steps_per_s: bound,
        single_env_steps_per_s: single,
        wrapper_overhead: 1.0 - env.physics_time().as_secs_f64() / total_env_seconds,
        wrapper_overhead_vs_raw: 1.0 - single / bound,
        reset_ms,
        vectorized,
        planners: planner_rows,
        variants,
    })
}

/// Env steps/s of the control-path variants, each stepped `steps / 5` times per round in
/// alternating rounds; the first variant is the default configuration.
fn variant_rows(
    config: &crate::task::TaskConfig,
    spec: &crate::task::ScenarioSpec,
    steps: usize,
    action: &mut impl FnMut() -> Vec<f32>,
) -> Result<Vec<VariantRow>> {
    use crate::task::action::{ActionConfig, ArmAction};
    let with_arm = |arm: ArmAction| crate::task::TaskConfig {
        action: ActionConfig {
            arm,
            ..config.action.clone()
        },
        ..config.clone()
    };
    let mut no_hold = with_arm(ArmAction::Torque);
    no_hold.stage.hold_fingers_open_in_approach = false;
    // The residual pays for the scripted controller's command each step and its path plan at
    // each episode's first step.
    let mut residual = with_arm(ArmAction::GraspTwist);
    residual.action.residual_scale = 0.5;
    let variants = [
        ("torque, open-hand hold", with_arm(ArmAction::Torque)),
        ("torque, no hold", no_hold),
        ("joint_velocity, hold", with_arm(ArmAction::JointVelocity)),
        ("grasp_twist, hold", with_arm(ArmAction::GraspTwist)),
        ("grasp_twist residual on scripted (k 0.5), hold", residual),
    ];
    let mut envs = Vec::new();
    for (_, task) in &variants {
        let mut env = crate::task::CaptureEnv::new(task.clone())?;
        env.reset(0, spec)?;
        envs.push(env);
    }
    const ROUNDS: usize = 5;
    let per_round = (steps / ROUNDS).max(1);
    let mut rates = vec![Vec::with_capacity(ROUNDS); variants.len()];
    for round in 0..ROUNDS {
        for (env, rates) in envs.iter_mut().zip(&mut rates) {
            let mut elapsed = 0.0;
            for k in 0..per_round {
                let a = action();
                let start = Instant::now();
                let result = env.step(&a)?;
                elapsed += start.elapsed().as_secs_f64();
                if result.terminated || result.truncated {
                    env.reset((round * per_round + k) as u64, spec)?;
                }
            }
            rates.push(per_round as f64 / elapsed);
        }
    }
    let medians: Vec<f64> = rates.into_iter().map(median).collect();
    Ok(variants
        .iter()
        .zip(&medians)
        .map(|((name, _), rate)| VariantRow {
            variant: name.to_string(),
            env_steps_per_s: *rate,
            ratio_to_default: rate / medians[0],
        })
        .collect())
}

/// Steps one environment that takes g from `planner`, recording the target poses it passes
/// through, then times `plan` alone on those poses.
fn planner_row(
    planner: Arc<dyn CapturePlanner>,
    config: &crate::task::TaskConfig,
    spec: &crate::task::ScenarioSpec,
    steps: usize,
    action: &mut impl FnMut() -> Vec<f32>,
) -> Result<PlannerRow> {
    let mut env = crate::task::CaptureEnv::with_planner(config.clone(), planner.clone())?;
    env.reset(0, spec)?;
    let mut poses = Vec::with_capacity(steps);
    let mut elapsed = 0.0;
    for done_steps in 0..steps.max(1) {
        let a = action();
        let start = Instant::now();
        let result = env.step(&a)?;
        elapsed += start.elapsed().as_secs_f64();
        if let Some(physics) = env.physics() {
            poses.push((physics.options().target, physics.target_pose()));
        }
        if result.terminated || result.truncated {
            env.reset(done_steps as u64, spec)?;
        }
    }
    let env_steps_per_s = steps.max(1) as f64 / elapsed;
    const ROUNDS: usize = 5;
    let mut rounds = Vec::with_capacity(ROUNDS);
    for _ in 0..ROUNDS {
        let start = Instant::now();
        for (kind, pose) in &poses {
            std::hint::black_box(planner.plan(*kind, pose)?);
        }
        rounds.push(start.elapsed().as_secs_f64() * 1e6 / poses.len().max(1) as f64);
    }
    let plan_us = median(rounds);
    Ok(PlannerRow {
        planner: planner.name().to_string(),
        plan_us,
        env_steps_per_s,
        plan_share_of_step: plan_us * env_steps_per_s / 1e6,
    })
}

/// The median of timing rounds (the upper one of an even count).
fn median(mut rounds: Vec<f64>) -> f64 {
    rounds.sort_by(f64::total_cmp);
    rounds[rounds.len() / 2]
}
