//! Episodes labelled by the scripted controller, for behaviour cloning and DAgger (Ross et al.
//! 2011): whoever acts, the controller computes in every state what it would command there
//! (its own plan from the episode's start and its feedback onto it), and each row keeps the
//! observation, that label â and a weight per action entry.
//!
//! The finger entries weigh 0 during the approach where the task holds the hand open whatever
//! the action says, as in the actor's labels (`ActorConfig::expert_labels`).
//!
//! [`ExpertNoise`] perturbs what the controller *does* in its own episodes while its rows keep
//! the clean label (DART, Laskey et al. 2017): the demonstrations then cover a tube of states
//! around the controller's route, each labelled with how the controller steers back, which is
//! what a cloned policy needs once its own small errors take it off that route.

use super::env::{CaptureEnv, EndReason, Stage};
use super::evaluate::Controller;
use super::observation::{ACT_DIM, OBS_DIM, distance_to_p};
use super::scenario::ScenarioSpec;
use super::scripted::{ScriptedController, ScriptedState};
use crate::Result;
use crate::physics::N_ARM;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Noise on the controller's executed action in its own episodes: per entry an AR(1) process
/// n_t = ρ·n_{t−1} + √(1 − ρ²)·σ·ε_t with ε_t ~ N(0, 1) and n_0 ~ N(0, σ²), so each entry has
/// standard deviation σ and correlation time about one control period / (1 − ρ). The
/// executed action is clamp(â + s·n, −1, 1) with s = clamp(d_p / quiet_m − 1, 0, 1): no noise
/// while the grasp centre is within `quiet_m` of P (the stand-off and the final approach,
/// where a push sends a finger into the target), all of it beyond 2·`quiet_m`. The row keeps â.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExpertNoise {
    /// σ, in normalised action units; 0 is no noise.
    pub sigma: f64,
    /// ρ in [0, 1): 0 is white noise.
    pub rho: f64,
    /// Distance from P within which no noise is added, m.
    pub quiet_m: f64,
}

impl ExpertNoise {
    /// Checks σ ≥ 0, ρ in [0, 1) and `quiet_m` ≥ 0, all finite.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(format!(
                "expert noise sigma ({}) must be finite and >= 0",
                self.sigma
            ));
        }
        if !(self.rho.is_finite() && (0.0..1.0).contains(&self.rho)) {
            return Err(format!("expert noise rho ({}) must be in [0, 1)", self.rho));
        }
        if !(self.quiet_m.is_finite() && self.quiet_m >= 0.0) {
            return Err(format!(
                "expert noise quiet distance ({}) must be finite and >= 0",
                self.quiet_m
            ));
        }
        Ok(())
    }
}

/// Whether the policy takes over with the grasp centre `d_p` from P, for a hand-over at
/// `hand_over_m` (0: from the start).
pub fn hands_over(d_p: f64, hand_over_m: f64) -> bool {
    hand_over_m == 0.0 || d_p < hand_over_m
}

/// How a labelled episode is run, beyond who acts.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LabelledOptions {
    /// Noise on the controller's executed action in its own episodes.
    pub expert_noise: ExpertNoise,
    /// In the policy's episodes the controller acts (without noise) until the grasp centre is
    /// first within this distance of P, and the policy from then on; 0 hands over at the
    /// start. A distance of about the pre-grasp stand-off asks the policy for the final
    /// approach and the enclosing alone.
    pub hand_over_m: f64,
}

impl LabelledOptions {
    /// Checks the noise and a finite `hand_over_m` ≥ 0.
    pub fn validate(&self) -> std::result::Result<(), String> {
        self.expert_noise.validate()?;
        if !(self.hand_over_m.is_finite() && self.hand_over_m >= 0.0) {
            return Err(format!(
                "the hand-over distance ({}) must be finite and >= 0",
                self.hand_over_m
            ));
        }
        Ok(())
    }
}

/// One episode's draw of [`ExpertNoise`].
struct NoiseProcess {
    noise: ExpertNoise,
    rng: ChaCha8Rng,
    n: Option<[f64; ACT_DIM]>,
}

impl NoiseProcess {
    fn new(noise: ExpertNoise, seed: u64) -> Self {
        Self {
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xDA27_0000_0000_0001),
            n: None,
        }
    }

    /// clamp(label + s·n_t, −1, 1) at the distance `d_p` of the grasp centre from P.
    fn perturb(&mut self, label: &[f32; ACT_DIM], d_p: f64) -> Vec<f32> {
        let ExpertNoise {
            sigma,
            rho,
            quiet_m,
        } = self.noise;
        if sigma == 0.0 {
            return label.to_vec();
        }
        let rng = &mut self.rng;
        let mut draw = || -> f64 { StandardNormal.sample(rng) };
        let n = match self.n {
            None => std::array::from_fn(|_| sigma * draw()),
            Some(prev) => {
                let fresh = (1.0 - rho * rho).sqrt() * sigma;
                std::array::from_fn(|k| rho * prev[k] + fresh * draw())
            }
        };
        self.n = Some(n);
        let scale = if quiet_m == 0.0 {
            1.0
        } else {
            (d_p / quiet_m - 1.0).clamp(0.0, 1.0)
        };
        label
            .iter()
            .zip(n)
            .map(|(&a, n)| (a as f64 + scale * n).clamp(-1.0, 1.0) as f32)
            .collect()
    }
}

/// Rows of (observation, label â, weight w), row-major: `OBS_DIM`, `ACT_DIM` and `ACT_DIM`
/// values per row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelledRows {
    pub obs: Vec<f32>,
    pub labels: Vec<f32>,
    pub weights: Vec<f32>,
}

impl LabelledRows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.obs.len() / OBS_DIM
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// Appends every row of `other`.
    pub fn append(&mut self, other: &mut LabelledRows) {
        self.obs.append(&mut other.obs);
        self.labels.append(&mut other.labels);
        self.weights.append(&mut other.weights);
    }

    fn push(&mut self, obs: &[f32], label: &[f32; ACT_DIM], weights: &[f32; ACT_DIM]) {
        self.obs.extend_from_slice(obs);
        self.labels.extend_from_slice(label);
        self.weights.extend_from_slice(weights);
    }
}

/// The weight of each entry of a label in `env`'s present state: 1 for the arm, and for the
/// fingers 1 where they answer to the action, 0 where the task holds the hand open.
pub fn label_weights(env: &CaptureEnv) -> [f32; ACT_DIM] {
    let fingers_free =
        !env.config().stage.hold_fingers_open_in_approach || env.stage() == Some(Stage::Enclose);
    let finger = if fingers_free { 1.0 } else { 0.0 };
    std::array::from_fn(|k| if k < N_ARM { 1.0 } else { finger })
}

/// How a labelled episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelledEnd {
    /// Whether the scripted controller acted (a demonstration) or the policy did.
    pub by_expert: bool,
    /// In the policy's episodes, the decision at which the policy took over (`None`: the
    /// hand never came within `hand_over_m` of P, so the controller acted throughout).
    pub handed_over_at: Option<usize>,
    pub success: bool,
    pub end: Option<EndReason>,
    /// Decisions taken.
    pub steps: usize,
    /// Distance of the grasp centre from g at the end, m.
    pub end_d_p: f64,
}

/// Runs one episode of `spec` drawn with `seed`, appending a row labelled by `expert` for
/// every decision. `policy` acts when given (from the hand-over of `options` on); otherwise
/// `expert` acts on its own labels, perturbed by the noise of `options` (drawn from `seed`).
pub fn run_labelled_episode(
    env: &mut CaptureEnv,
    expert: &ScriptedController,
    mut policy: Option<&mut dyn Controller>,
    options: &LabelledOptions,
    spec: &ScenarioSpec,
    seed: u64,
    rows: &mut LabelledRows,
) -> Result<LabelledEnd> {
    let mut state = ScriptedState::default();
    let mut noise = NoiseProcess::new(options.expert_noise, seed);
    let mut handed_over_at = None;
    let mut observation = env.reset(seed, spec)?;
    let by_expert = policy.is_none();
    if let Some(policy) = policy.as_deref_mut() {
        policy.reset();
    }
    let mut steps = 0;
    loop {
        let label = expert.command(env, &mut state);
        rows.push(&observation, &label, &label_weights(env));
        let d_p = distance_to_p(&observation);
        let near = hands_over(d_p, options.hand_over_m);
        if policy.is_some() && handed_over_at.is_none() && near {
            handed_over_at = Some(steps);
        }
        let action = match policy.as_deref_mut() {
            Some(policy) if handed_over_at.is_some() => policy.act(env, &observation)?,
            Some(_) => label.to_vec(),
            None => noise.perturb(&label, d_p),
        };
        let result = env.step(&action)?;
        steps += 1;
        if result.terminated || result.truncated {
            let info = &result.info;
            return Ok(LabelledEnd {
                by_expert,
                handed_over_at,
                success: info.end == Some(EndReason::Success) || info.captured_at.is_some(),
                end: info.end,
                steps,
                end_d_p: info.d_p,
            });
        }
        observation = result.observation;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{TaskConfig, action::ArmAction, scenario};

    /// The controller's own episode on the paper's Fig. 11 pose captures, and every row holds
    /// the action it took: the rows are its demonstration. The finger entries weigh 0 while
    /// the hand is held open.
    #[test]
    fn a_demonstration_is_labelled_with_the_actions_taken() {
        let mut config = TaskConfig::default();
        config.action.arm = ArmAction::JointVelocity;
        let mut env = CaptureEnv::new(config).expect("env");
        let spec = scenario::find("fig11", &[]).expect("fig11");
        let mut rows = LabelledRows::default();
        let end = run_labelled_episode(
            &mut env,
            &ScriptedController::default(),
            None,
            &LabelledOptions::default(),
            &spec,
            0,
            &mut rows,
        )
        .expect("episode");
        assert!(end.by_expert && end.success, "{end:?}");
        assert_eq!(rows.len(), end.steps);
        assert_eq!(rows.labels.len(), end.steps * ACT_DIM);
        assert_eq!(rows.weights.len(), end.steps * ACT_DIM);
        let first = &rows.weights[..ACT_DIM];
        assert!(first[..N_ARM].iter().all(|&w| w == 1.0));
        assert!(first[N_ARM..].iter().all(|&w| w == 0.0), "{first:?}");
        let last = &rows.weights[(end.steps - 1) * ACT_DIM..];
        assert!(last.iter().all(|&w| w == 1.0), "enclosing: {last:?}");
        // The arm label of the first row is a real command, not zero.
        assert!(rows.labels[..N_ARM].iter().any(|a| a.abs() > 0.05));
    }

    /// The noise has the standard deviation σ and the lag-one correlation ρ it is given, and a
    /// σ of 0 leaves the label as it is.
    #[test]
    fn expert_noise_has_its_sigma_and_rho() {
        let label = [0.0f32; ACT_DIM];
        let mut none = NoiseProcess::new(ExpertNoise::default(), 3);
        assert_eq!(none.perturb(&label, 1.0), label.to_vec());
        let (sigma, rho, quiet_m) = (0.2, 0.9, 0.4);
        let noise = ExpertNoise {
            sigma,
            rho,
            quiet_m,
        };
        let mut near = NoiseProcess::new(noise, 3);
        assert_eq!(near.perturb(&label, 0.39), label.to_vec(), "inside quiet_m");
        let mut process = NoiseProcess::new(noise, 3);
        let draws: Vec<Vec<f32>> = (0..20_000).map(|_| process.perturb(&label, 0.8)).collect();
        let k = 2;
        let x: Vec<f64> = draws.iter().map(|d| d[k] as f64).collect();
        let var = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
        let lag = x.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (x.len() - 1) as f64;
        assert!((var.sqrt() - sigma).abs() < 0.02, "std {}", var.sqrt());
        assert!((lag / var - rho).abs() < 0.03, "rho {}", lag / var);
        assert!(noise.validate().is_ok());
        assert!(
            ExpertNoise {
                sigma: -1.0,
                ..noise
            }
            .validate()
            .is_err()
        );
        assert!(ExpertNoise { rho: 1.0, ..noise }.validate().is_err());
        assert!(
            ExpertNoise {
                quiet_m: f64::NAN,
                ..noise
            }
            .validate()
            .is_err()
        );
    }

    /// With noise on what it does, the teacher still captures the Fig. 11 pose (it steers back),
    /// its route leaves the clean one (the rows' observations differ), and the first row, whose
    /// state no noise has touched yet, holds the clean run's label.
    #[test]
    fn a_noisy_demonstration_keeps_clean_labels_off_the_clean_route() {
        let mut config = TaskConfig::default();
        config.action.arm = ArmAction::JointVelocity;
        let mut env = CaptureEnv::new(config).expect("env");
        let spec = scenario::find("fig11", &[]).expect("fig11");
        let teacher = ScriptedController::teacher();
        let run = |env: &mut CaptureEnv, noise| {
            let mut rows = LabelledRows::default();
            let options = LabelledOptions {
                expert_noise: noise,
                ..LabelledOptions::default()
            };
            let end = run_labelled_episode(env, &teacher, None, &options, &spec, 0, &mut rows)
                .expect("episode");
            (end, rows)
        };
        let (clean_end, clean) = run(&mut env, ExpertNoise::default());
        let noise = ExpertNoise {
            sigma: 0.3,
            rho: 0.95,
            quiet_m: 0.4,
        };
        let (noisy_end, noisy) = run(&mut env, noise);
        assert!(
            clean_end.success && noisy_end.success,
            "{clean_end:?} {noisy_end:?}"
        );
        assert_eq!(clean.obs[..OBS_DIM], noisy.obs[..OBS_DIM]);
        assert_eq!(clean.labels[..ACT_DIM], noisy.labels[..ACT_DIM]);
        let row = 20;
        let (a, b) = (
            &clean.obs[row * OBS_DIM..(row + 1) * OBS_DIM],
            &noisy.obs[row * OBS_DIM..(row + 1) * OBS_DIM],
        );
        assert!(
            a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-4),
            "the route did not change"
        );
    }

    /// A policy that holds the arm still.
    struct Still;

    impl Controller for Still {
        fn reset(&mut self) {}
        fn act(&mut self, _env: &CaptureEnv, _observation: &[f32]) -> Result<Vec<f32>> {
            Ok(vec![0.0; ACT_DIM])
        }
    }

    /// With a hand-over distance the controller brings the hand to within it of P and the
    /// policy acts from then on: a policy that holds still then leaves the hand there, inside
    /// the hand-over distance and outside the switch to enclosing, until the time limit. With
    /// no hand-over distance the same policy acts from the start and the hand stays put.
    #[test]
    fn the_policy_takes_over_once_the_hand_is_near() {
        let mut config = TaskConfig::default();
        config.action.arm = ArmAction::JointVelocity;
        let mut env = CaptureEnv::new(config).expect("env");
        let spec = scenario::find("fig11", &[]).expect("fig11");
        let teacher = ScriptedController::teacher();
        let run = |env: &mut CaptureEnv, hand_over_m| {
            let options = LabelledOptions {
                hand_over_m,
                ..LabelledOptions::default()
            };
            let mut rows = LabelledRows::default();
            let mut still = Still;
            let end = run_labelled_episode(
                env,
                &teacher,
                Some(&mut still),
                &options,
                &spec,
                0,
                &mut rows,
            )
            .expect("episode");
            assert_eq!(rows.len(), end.steps);
            end
        };
        let near = run(&mut env, 0.3);
        let at = near.handed_over_at.expect("the hand came within 0.3 m");
        assert!(at > 10, "handed over at {at}");
        assert!(!near.by_expert && !near.success, "{near:?}");
        assert_eq!(near.end, Some(EndReason::TimeLimit), "{near:?}");
        assert!(near.end_d_p < 0.3 && near.end_d_p > 0.08, "{near:?}");
        let start = run(&mut env, 0.0);
        assert_eq!(start.handed_over_at, Some(0));
        assert!(start.end_d_p > 0.3, "{start:?}");
        assert!(
            LabelledOptions {
                hand_over_m: -1.0,
                ..LabelledOptions::default()
            }
            .validate()
            .is_err()
        );
    }
}
