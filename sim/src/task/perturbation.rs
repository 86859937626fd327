//! Non-cooperative targets and imperfect models (issue 20): what can be perturbed, how much,
//! and the seeded draw of one episode's perturbations.
//!
//! Every perturbation is off by default, so the paper's static, exact setting is unchanged:
//!
//! 1. *spin*: the target starts turning at a rate uniform in [0, `spin_max_deg_per_s`] about
//!    a uniformly random axis;
//! 2. *drift*: it starts moving at a speed uniform in [0, `drift_max_m_per_s`] in a uniformly
//!    random direction;
//! 3. *unknown target*: its mass and inertia scaled by one factor uniform in
//!    1 ± `target_mass_fraction`, its contact friction by 1 ± `target_friction_fraction`;
//! 4. *wrong robot model*: each arm link's mass and inertia scaled by 1 ± `arm_mass_fraction`,
//!    each joint's damping by 1 ± `joint_damping_fraction`. Controllers keep the nominal model:
//!    the environment computes M(q) and C(q, q̇) for its velocity action spaces, and the
//!    scripted controller plans, on a separately compiled nominal `MjModel`;
//! 5. *sensing*: Gaussian noise on the observed target position (σ `target_position_noise_m`)
//!    and attitude (a rotation of σ `target_angle_noise_deg` about a random axis), on the joint
//!    encoders (`joint_position_noise_rad`, `joint_velocity_noise_rad_per_s`), and
//!    `latency_steps` control periods of delay on every measurement;
//! 6. *actuation*: each motor's torque scaled by 1 ± `torque_gain_fraction`.
//!
//! A draw depends only on the episode seed (its own stream, so the scenario's draw is the same
//! with and without perturbations).

use crate::physics::NJ;
pub use crate::scene::ModelScales;
use crate::{Result, SimError};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Most control periods of latency a config may ask for (the measurement queue's length).
pub const MAX_LATENCY_STEPS: usize = 20;

/// How much of each perturbation (module docs); all zero by default.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perturbations {
    /// Largest initial target spin, °/s.
    pub spin_max_deg_per_s: f64,
    /// Largest initial target drift, m/s.
    pub drift_max_m_per_s: f64,
    /// Target mass and inertia within 1 ± this.
    pub target_mass_fraction: f64,
    /// Target contact friction within 1 ± this.
    pub target_friction_fraction: f64,
    /// Each arm link's mass and inertia within 1 ± this.
    pub arm_mass_fraction: f64,
    /// Each joint's damping within 1 ± this.
    pub joint_damping_fraction: f64,
    /// σ of the observed target position, m.
    pub target_position_noise_m: f64,
    /// σ of the observed target attitude, °.
    pub target_angle_noise_deg: f64,
    /// σ of the joint angle readings, rad.
    pub joint_position_noise_rad: f64,
    /// σ of the joint speed readings, rad/s.
    pub joint_velocity_noise_rad_per_s: f64,
    /// Control periods between a measurement and the observation that carries it.
    pub latency_steps: usize,
    /// Each motor's torque within 1 ± this.
    pub torque_gain_fraction: f64,
}

/// The named levels of `capture evaluate --suite noncooperative`.
pub const LEVELS: [&str; 8] = [
    "static", "spin-1", "spin-3", "spin-5", "drift", "model", "sensing", "all",
];

impl Perturbations {
    /// The suite's level `name` (one of [`LEVELS`]).
    pub fn level(name: &str) -> Result<Self> {
        let spin = |deg: f64| Self {
            spin_max_deg_per_s: deg,
            ..Self::default()
        };
        let model = Self {
            target_mass_fraction: 0.5,
            target_friction_fraction: 0.3,
            arm_mass_fraction: 0.2,
            joint_damping_fraction: 0.3,
            ..Self::default()
        };
        let sensing = Self {
            target_position_noise_m: 0.005,
            target_angle_noise_deg: 0.5,
            joint_position_noise_rad: 0.001,
            joint_velocity_noise_rad_per_s: 0.005,
            latency_steps: 1,
            torque_gain_fraction: 0.1,
            ..Self::default()
        };
        Ok(match name {
            "static" => Self::default(),
            "spin-1" => spin(1.0),
            "spin-3" => spin(3.0),
            "spin-5" => spin(5.0),
            "drift" => Self {
                drift_max_m_per_s: 0.02,
                ..Self::default()
            },
            "model" => model,
            "sensing" => sensing,
            "all" => Self {
                spin_max_deg_per_s: 3.0,
                drift_max_m_per_s: 0.02,
                ..Self {
                    target_position_noise_m: sensing.target_position_noise_m,
                    target_angle_noise_deg: sensing.target_angle_noise_deg,
                    joint_position_noise_rad: sensing.joint_position_noise_rad,
                    joint_velocity_noise_rad_per_s: sensing.joint_velocity_noise_rad_per_s,
                    latency_steps: sensing.latency_steps,
                    torque_gain_fraction: sensing.torque_gain_fraction,
                    ..model
                }
            },
            other => {
                return Err(SimError::Config(format!(
                    "unknown perturbation level `{other}`: use one of {}",
                    LEVELS.join(", ")
                )));
            }
        })
    }

    /// Refuses negative, non-finite or impossible amounts.
    pub fn validate(&self) -> Result<()> {
        let amounts = [
            ("spin_max_deg_per_s", self.spin_max_deg_per_s, f64::INFINITY),
            ("drift_max_m_per_s", self.drift_max_m_per_s, f64::INFINITY),
            ("target_mass_fraction", self.target_mass_fraction, 0.99),
            (
                "target_friction_fraction",
                self.target_friction_fraction,
                0.99,
            ),
            ("arm_mass_fraction", self.arm_mass_fraction, 0.99),
            ("joint_damping_fraction", self.joint_damping_fraction, 1.0),
            (
                "target_position_noise_m",
                self.target_position_noise_m,
                f64::INFINITY,
            ),
            (
                "target_angle_noise_deg",
                self.target_angle_noise_deg,
                f64::INFINITY,
            ),
            (
                "joint_position_noise_rad",
                self.joint_position_noise_rad,
                f64::INFINITY,
            ),
            (
                "joint_velocity_noise_rad_per_s",
                self.joint_velocity_noise_rad_per_s,
                f64::INFINITY,
            ),
            ("torque_gain_fraction", self.torque_gain_fraction, 0.99),
        ];
        for (name, value, most) in amounts {
            if !(value.is_finite() && (0.0..=most).contains(&value)) {
                return Err(SimError::Config(format!(
                    "perturbations.{name} = {value}: it must be finite, at least 0 and at most {most}"
                )));
            }
        }
        if self.latency_steps > MAX_LATENCY_STEPS {
            return Err(SimError::Config(format!(
                "perturbations.latency_steps = {}: at most {MAX_LATENCY_STEPS}",
                self.latency_steps
            )));
        }
        Ok(())
    }

    /// Whether the simulated model differs from the nominal one.
    pub fn perturbs_model(&self) -> bool {
        self.target_mass_fraction > 0.0
            || self.target_friction_fraction > 0.0
            || self.arm_mass_fraction > 0.0
            || self.joint_damping_fraction > 0.0
    }

    /// Whether what the controllers see differs from the truth.
    pub fn perturbs_sensing(&self) -> bool {
        self.target_position_noise_m > 0.0
            || self.target_angle_noise_deg > 0.0
            || self.joint_position_noise_rad > 0.0
            || self.joint_velocity_noise_rad_per_s > 0.0
            || self.latency_steps > 0
    }

    /// One episode's perturbations, from the episode seed alone.
    pub fn draw(&self, seed: u64) -> Draw {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
        let mut within = |fraction: f64| {
            if fraction > 0.0 {
                1.0 + rng.random_range(-fraction..=fraction)
            } else {
                1.0
            }
        };
        let model = ModelScales {
            target_mass: within(self.target_mass_fraction),
            target_friction: within(self.target_friction_fraction),
            arm_mass: std::array::from_fn(|_| within(self.arm_mass_fraction)),
            joint_damping: std::array::from_fn(|_| within(self.joint_damping_fraction)),
        };
        let torque_gains = std::array::from_fn(|_| within(self.torque_gain_fraction));
        let spin = random_direction(&mut rng)
            * rng.random_range(0.0..=1.0)
            * self.spin_max_deg_per_s.to_radians();
        let drift =
            random_direction(&mut rng) * rng.random_range(0.0..=1.0) * self.drift_max_m_per_s;
        Draw {
            spin_rad_per_s: spin,
            drift_m_per_s: drift,
            model,
            torque_gains,
            sensing_seed: rng.random(),
        }
    }
}

/// A uniformly random unit vector.
pub fn random_direction(rng: &mut impl Rng) -> Vector3<f64> {
    let z: f64 = rng.random_range(-1.0..=1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// One episode's drawn perturbations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    /// The target's initial angular velocity in its body frame, rad/s.
    pub spin_rad_per_s: Vector3<f64>,
    /// The target's initial linear velocity, m/s.
    pub drift_m_per_s: Vector3<f64>,
    pub model: ModelScales,
    /// Factor on each motor's torque (actuator order).
    pub torque_gains: [f64; NJ],
    /// Seed of the episode's sensing noise.
    pub sensing_seed: u64,
}

impl Default for Draw {
    fn default() -> Self {
        Self {
            spin_rad_per_s: Vector3::zeros(),
            drift_m_per_s: Vector3::zeros(),
            model: ModelScales::default(),
            torque_gains: [1.0; NJ],
            sensing_seed: 0,
        }
    }
}

/// What the robot measures at one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub q: [f64; NJ],
    pub qdot: [f64; NJ],
    pub target: crate::pose::Pose,
}

/// Adds the sensing noise of `perturbations` to a true measurement.
pub fn measure(
    perturbations: &Perturbations,
    truth: Measurement,
    rng: &mut ChaCha8Rng,
) -> Measurement {
    let mut gauss = |sigma: f64| -> f64 {
        if sigma > 0.0 {
            let u1: f64 = rng.random_range(f64::EPSILON..1.0);
            let u2: f64 = rng.random();
            sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        } else {
            0.0
        }
    };
    let mut out = truth;
    for value in &mut out.q {
        *value += gauss(perturbations.joint_position_noise_rad);
    }
    for value in &mut out.qdot {
        *value += gauss(perturbations.joint_velocity_noise_rad_per_s);
    }
    for k in 0..3 {
        out.target.position[k] += gauss(perturbations.target_position_noise_m);
    }
    if perturbations.target_angle_noise_deg > 0.0 {
        let angle = gauss(perturbations.target_angle_noise_deg.to_radians());
        let axis = random_direction(rng);
        out.target.rotation = UnitQuaternion::from_scaled_axis(axis * angle) * out.target.rotation;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_draws_the_same_and_others_differ() {
        let all = Perturbations::level("all").expect("level");
        assert_eq!(all.draw(7), all.draw(7));
        assert_ne!(all.draw(7), all.draw(8));
    }

    #[test]
    fn draws_stay_within_their_ranges() {
        let all = Perturbations::level("all").expect("level");
        let mut largest_spin: f64 = 0.0;
        for seed in 0..2000 {
            let d = all.draw(seed);
            assert!(d.spin_rad_per_s.norm() <= 3f64.to_radians() + 1e-12);
            assert!(d.drift_m_per_s.norm() <= 0.02 + 1e-12);
            assert!((0.5..=1.5).contains(&d.model.target_mass));
            assert!((0.7..=1.3).contains(&d.model.target_friction));
            assert!(d.model.arm_mass.iter().all(|s| (0.8..=1.2).contains(s)));
            assert!(
                d.model
                    .joint_damping
                    .iter()
                    .all(|s| (0.7..=1.3).contains(s))
            );
            assert!(d.torque_gains.iter().all(|s| (0.9..=1.1).contains(s)));
            largest_spin = largest_spin.max(d.spin_rad_per_s.norm());
        }
        // The whole range is used, not a corner of it.
        assert!(largest_spin > 0.95 * 3f64.to_radians());
    }

    #[test]
    fn the_static_level_draws_nothing() {
        let d = Perturbations::level("static").expect("level").draw(3);
        assert_eq!(d.spin_rad_per_s, Vector3::zeros());
        assert!(d.model.is_nominal() && d.torque_gains == [1.0; NJ]);
    }

    #[test]
    fn spin_axes_are_spread_over_the_sphere() {
        let spin = Perturbations::level("spin-5").expect("level");
        let mean: Vector3<f64> = (0..4000)
            .map(|s| spin.draw(s).spin_rad_per_s.normalize())
            .sum::<Vector3<f64>>()
            / 4000.0;
        assert!(mean.norm() < 0.05, "mean axis {mean:?}");
    }

    #[test]
    fn bad_amounts_are_refused() {
        let bad = Perturbations {
            target_mass_fraction: 1.5,
            ..Perturbations::default()
        };
        assert!(bad.validate().is_err());
        let nan = Perturbations {
            spin_max_deg_per_s: f64::NAN,
            ..Perturbations::default()
        };
        assert!(nan.validate().is_err());
        let late = Perturbations {
            latency_steps: MAX_LATENCY_STEPS + 1,
            ..Perturbations::default()
        };
        assert!(late.validate().is_err());
        assert!(Perturbations::level("tumbling").is_err());
        for level in LEVELS {
            Perturbations::level(level)
                .expect("level")
                .validate()
                .expect("valid");
        }
    }

    #[test]
    fn sensing_noise_has_the_asked_spread() {
        let sensing = Perturbations::level("sensing").expect("level");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth = Measurement {
            q: [0.0; NJ],
            qdot: [0.0; NJ],
            target: crate::pose::Pose::default(),
        };
        let n = 4000;
        let (mut sum2, mut angle2) = (0.0, 0.0);
        for _ in 0..n {
            let m = measure(&sensing, truth.clone(), &mut rng);
            sum2 += m.target.position.x.powi(2);
            angle2 += m.target.rotation.angle().powi(2);
        }
        let sigma = (sum2 / n as f64).sqrt();
        assert!((sigma - 0.005).abs() < 0.0005, "σ = {sigma}");
        let sigma_angle = (angle2 / n as f64).sqrt().to_degrees();
        assert!((sigma_angle - 0.5).abs() < 0.05, "σ = {sigma_angle}°");
    }
}
