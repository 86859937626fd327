//! The perturbations of issue 20 do what they say, measured on the real MuJoCo scene.

use capture_sim::physics::{N_ARM, Physics};
use capture_sim::task::observation::{ACT_DIM, ARM_Q, TARGET_POSITION};
use capture_sim::task::perturbation::Perturbations;
use capture_sim::task::scenario::{self, ScenarioSpec};
use capture_sim::task::{CaptureEnv, TaskConfig};

fn spec() -> ScenarioSpec {
    scenario::find("random", &[]).expect("built-in scenario")
}

fn env_with(perturbations: Perturbations) -> CaptureEnv {
    let mut config = TaskConfig::default();
    config.action.arm = capture_sim::task::action::ArmAction::JointVelocity;
    config.perturbations = perturbations;
    CaptureEnv::new(config).expect("env")
}

/// Zero joint speeds: the arm holds still.
const HOLD: [f32; ACT_DIM] = [0.0; ACT_DIM];

/// The translational block of the full mass matrix over the target's free joint (its last six
/// dofs) is m·I: the target's mass as the dynamics see it.
fn measured_target_mass(physics: &Physics) -> f64 {
    let m = physics.mass_matrix_full();
    let n = m.nrows();
    (m[(n - 6, n - 6)] + m[(n - 5, n - 5)] + m[(n - 4, n - 4)]) / 3.0
}

#[test]
fn a_spinning_target_starts_at_the_drawn_rate() {
    let mut env = env_with(Perturbations::level("spin-5").expect("level"));
    let mut seen_fast = false;
    for seed in 0..6 {
        env.reset(seed, &spec()).expect("reset");
        let drawn = env.perturbation().expect("draw").spin_rad_per_s;
        let (_, omega) = env.physics().expect("physics").target_velocity();
        assert!(
            (omega - drawn).norm() < 1e-12,
            "{omega:?} against {drawn:?}"
        );
        assert!(drawn.norm() <= 5f64.to_radians() + 1e-12);
        // Over a control period (0.05 s, before any contact) it turns by |ω|·dt. (MuJoCo's
        // poses after a step are those its last substep began from, so the first period is
        // measured short by one substep; the second is measured whole.)
        env.step(&HOLD).expect("step");
        let before = env.physics().expect("physics").target_pose().rotation;
        env.step(&HOLD).expect("step");
        let after = env.physics().expect("physics").target_pose().rotation;
        let turned = after.angle_to(&before);
        let expected = drawn.norm() * env.config().control_period_s;
        assert!(
            (turned - expected).abs() <= 0.005 * expected + 1e-9,
            "turned {turned} rad, expected {expected}"
        );
        seen_fast |= drawn.norm() > 1f64.to_radians();
    }
    assert!(seen_fast, "six draws all below 1 °/s");
}

#[test]
fn a_drifting_target_moves_at_the_drawn_velocity_and_is_not_counted_as_pushed() {
    let mut env = env_with(Perturbations {
        drift_max_m_per_s: 0.05,
        ..Perturbations::default()
    });
    // A draw fast enough that 12 s of drift is beyond max_displacement_m (0.5 m).
    let seed = (0..200)
        .find(|&s| env.config().perturbations.draw(s).drift_m_per_s.norm() > 0.045)
        .expect("a fast draw");
    env.reset(seed, &spec()).expect("reset");
    let drift = env.perturbation().expect("draw").drift_m_per_s;
    let start = env.physics().expect("physics").target_pose().position;
    let steps = 240;
    for _ in 0..steps {
        let result = env.step(&HOLD).expect("step");
        assert!(
            result.info.end.is_none(),
            "the free drift ended the episode: {:?}",
            result.info.end
        );
    }
    let moved = env.physics().expect("physics").target_pose().position - start;
    let expected = drift * steps as f64 * env.config().control_period_s;
    assert!(
        (moved - expected).norm() < 1e-3,
        "{moved:?} against {expected:?}"
    );
    assert!(expected.norm() > 0.5);
}

#[test]
fn the_world_has_the_drawn_masses_and_the_belief_the_nominal_ones() {
    let mut env = env_with(Perturbations::level("model").expect("level"));
    let nominal = Physics::new(&capture_sim::scene::SceneOptions::new(
        capture_sim::targets::TargetKind::Satellite,
        capture_sim::scene::SceneOptions::default_target_pose(
            capture_sim::targets::TargetKind::Satellite,
        ),
    ))
    .expect("nominal");
    let mut checked = 0;
    for seed in 0..40 {
        env.reset(seed, &spec()).expect("reset");
        let world = env.physics().expect("world");
        if world.options().target != capture_sim::targets::TargetKind::Satellite {
            continue;
        }
        let scale = env.perturbation().expect("draw").model.target_mass;
        let belief = env.belief().expect("belief");
        let nominal_mass = measured_target_mass(&nominal);
        assert!((nominal_mass - 40.0).abs() < 1e-9, "nominal {nominal_mass}");
        assert!((measured_target_mass(world) - 40.0 * scale).abs() < 1e-9);
        assert!((measured_target_mass(belief) - 40.0).abs() < 1e-9);
        // The arm: the same angles, different inertia in the world, the nominal one in the
        // belief (what the computed-torque loop uses).
        let q = world.joint_positions();
        let mut fresh = Physics::new(belief.options()).expect("fresh nominal");
        fresh.reset_robot(&q);
        fresh.forward();
        let (mw, mb, mf) = (
            world.mass_matrix(),
            belief.mass_matrix(),
            fresh.mass_matrix(),
        );
        assert!(
            (&mb - &mf).abs().max() < 1e-9,
            "the belief's M is not the nominal M"
        );
        assert!(
            (&mw - &mb).abs().max() > 1e-3,
            "the world's M is the nominal M"
        );
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} satellites in 40 draws");
}

#[test]
fn the_observation_carries_the_noisy_measurement_and_the_truth_stays_exact() {
    let sensing = Perturbations::level("sensing").expect("level");
    let mut env = env_with(Perturbations {
        latency_steps: 0,
        ..sensing
    });
    let mut largest: f64 = 0.0;
    let mut total = 0.0;
    let n = 60;
    env.reset(3, &spec()).expect("reset");
    for _ in 0..n {
        let result = env.step(&HOLD).expect("step");
        let truth = env.physics().expect("world").target_pose().position;
        let seen = env.belief().expect("belief").target_pose().position;
        let observed = &result.observation[TARGET_POSITION];
        for k in 0..3 {
            assert!((f64::from(observed[k]) - seen[k]).abs() < 1e-5);
        }
        let error = (seen - truth).norm();
        largest = largest.max(error);
        total += error;
    }
    // |e| of a 3-D Gaussian with σ = 5 mm has mean σ·√(8/π) ≈ 8 mm.
    let mean = total / n as f64;
    assert!((0.005..0.011).contains(&mean), "mean error {mean}");
    assert!(largest < 0.03, "largest error {largest}");
}

#[test]
fn latency_delays_every_measurement_by_one_control_period() {
    let mut env = env_with(Perturbations {
        latency_steps: 1,
        ..Perturbations::default()
    });
    env.reset(5, &spec()).expect("reset");
    // Move the arm so that consecutive measurements differ.
    let mut action = HOLD;
    action[..N_ARM].copy_from_slice(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0]);
    let mut previous_truth = env.physics().expect("world").joint_positions();
    for _ in 0..20 {
        let result = env.step(&action).expect("step");
        let observed = &result.observation[ARM_Q];
        for k in 0..N_ARM {
            assert!(
                (f64::from(observed[k]) - previous_truth[k]).abs() < 1e-5,
                "joint {k}: observed {} against the last step's {}",
                observed[k],
                previous_truth[k]
            );
        }
        assert!(
            (0..N_ARM).any(|k| (result.info.joint_positions[k] - previous_truth[k]).abs() > 1e-4),
            "the arm did not move"
        );
        previous_truth = result.info.joint_positions;
    }
}

#[test]
fn without_perturbations_the_belief_is_the_world() {
    let mut env = env_with(Perturbations::default());
    env.reset(1, &spec()).expect("reset");
    let world = env.physics().expect("world") as *const Physics;
    let belief = env.belief().expect("belief") as *const Physics;
    assert_eq!(world, belief);
    let draw = env.perturbation().expect("draw");
    assert!(draw.model.is_nominal() && draw.spin_rad_per_s.norm() == 0.0);
}
