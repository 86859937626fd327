//! The dynamic model of §2.2 (eqs. 1–2), taken from MuJoCo, checked against the simulator.

use capture_sim::physics::{NJ, ready_configuration};
use capture_sim::scene::Integrator;
use capture_sim::{Physics, Pose, SceneOptions, SimError, TargetKind};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A scene whose target floats far from the robot, so nothing touches.
fn free_space(damped: bool) -> Physics {
    let far = Pose::parse("20,20,20,0,0,0").expect("pose");
    let options = SceneOptions::new(TargetKind::Satellite, far);
    let options = if damped {
        options
    } else {
        options.without_damping()
    };
    Physics::new(&options).expect("scene")
}

/// A configuration in the middle of every joint range.
fn mid_configuration() -> [f64; NJ] {
    let mut q = ready_configuration();
    for i in 0..4 {
        q[6 + 2 * i] = 0.2;
        q[6 + 2 * i + 1] = 0.9;
    }
    q
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let mut physics = free_space(true);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..50 {
        let mut q = mid_configuration();
        for value in q.iter_mut() {
            *value += rng.random_range(-0.5..0.5);
        }
        physics.reset_robot(&q);
        physics.forward();
        let m = physics.mass_matrix();
        let asymmetry = (&m - m.transpose()).abs().max();
        assert!(asymmetry < 1e-10, "asymmetry {asymmetry}");
        let eigen = m.clone().symmetric_eigen();
        let smallest = eigen.eigenvalues.min();
        assert!(smallest > 0.0, "smallest eigenvalue {smallest}");
        assert!(m.cholesky().is_some());
    }
}

/// With zero torque, zero damping and no contact, T = ½ q̇ᵀ M q̇ is a constant of the motion.
/// Checked twice over 5 s of free motion: with RK4, where the drift measures the model alone
/// (tolerance 1e-9; measured 6e-13), and with the task's implicitfast at 2 ms, a first-order
/// integrator whose drift is discretisation error (tolerance 1e-3; measured 1.4e-4).
#[test]
fn kinetic_energy_is_conserved_in_free_motion() {
    let rk4 = free_motion_energy_drift(Integrator::Rk4);
    assert!(rk4 < 1e-9, "RK4 relative drift {rk4}");
    let implicit = free_motion_energy_drift(Integrator::ImplicitFast);
    assert!(implicit < 1e-3, "implicitfast relative drift {implicit}");
}

fn free_motion_energy_drift(integrator: Integrator) -> f64 {
    let far = Pose::parse("20,20,20,0,0,0").expect("pose");
    let options = SceneOptions::new(TargetKind::Satellite, far)
        .without_damping()
        .with_integrator(integrator);
    let mut physics = Physics::new(&options).expect("scene");
    physics.reset_robot(&mid_configuration());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let qdot: [f64; NJ] = std::array::from_fn(|_| rng.random_range(-0.08..0.08));
    physics.set_joint_velocities(&qdot);
    physics.forward();
    let t0 = physics.kinetic_energy();
    assert!(t0 > 0.01, "the motion must carry energy: {t0}");
    let mut worst: f64 = 0.0;
    for _ in 0..2500 {
        physics.step().expect("stable free motion");
        assert_eq!(
            physics.data().nefc(),
            0,
            "a constraint became active at t = {}",
            physics.time()
        );
        worst = worst.max((physics.kinetic_energy() - t0).abs() / t0);
    }
    eprintln!(
        "{integrator:?}: kinetic energy {t0:.4} J, worst relative drift {worst:.2e} over 5 s"
    );
    // MuJoCo's own energy agrees with ½ q̇ᵀ M q̇.
    physics.forward();
    let mujoco = physics.data().energy()[1];
    assert!(
        (mujoco - physics.kinetic_energy()).abs() < 1e-9 * t0.max(1.0),
        "{mujoco}"
    );
    worst
}

/// Record a trajectory under random torques, then recover each applied torque from the
/// recorded q, q̇ and the finite-difference q̈ through τ = M(q) q̈ + C(q, q̇) q̇. Without damping
/// implicitfast advances q̇ by exactly dt·q̈, so the recovery is exact up to round-off.
#[test]
fn inverse_dynamics_of_a_recorded_trajectory_reproduces_the_torques() {
    let mut physics = free_space(false);
    physics.reset_robot(&mid_configuration());
    physics.forward();
    let dt = physics.model().opt().timestep;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let limits = capture_sim::robot::torque_limits();
    let mut worst: f64 = 0.0;
    for step in 0..400 {
        if step % 20 == 0 {
            let tau: Vec<f64> = limits
                .iter()
                .map(|l| rng.random_range(-0.3..0.3) * l)
                .collect();
            physics.set_torques(&tau).expect("torques");
        }
        let tau = DVector::from_column_slice(&physics.data().ctrl()[..NJ]);
        physics.forward();
        let m = physics.mass_matrix();
        let bias = physics.bias_forces();
        let v0 = DVector::from_column_slice(&physics.joint_velocities());
        physics.step().expect("stable");
        let v1 = DVector::from_column_slice(&physics.joint_velocities());
        let qacc = (v1 - v0) / dt;
        let recovered = &m * qacc + &bias;
        let error = (recovered - &tau).abs().max();
        worst = worst.max(error);
    }
    eprintln!("worst torque error {worst:.3e} N·m");
    assert!(worst < 1e-6, "worst torque error {worst}");
}

/// MuJoCo's inverse dynamics and the exposed model agree at arbitrary states.
#[test]
fn exposed_model_matches_forward_dynamics() {
    let mut physics = free_space(true);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let mut q = mid_configuration();
        q.iter_mut().for_each(|v| *v += rng.random_range(-0.3..0.3));
        physics.reset_robot(&q);
        let qdot: [f64; NJ] = std::array::from_fn(|_| rng.random_range(-0.5..0.5));
        physics.set_joint_velocities(&qdot);
        let tau: Vec<f64> = capture_sim::robot::torque_limits()
            .iter()
            .map(|l| rng.random_range(-0.5..0.5) * l)
            .collect();
        physics.set_torques(&tau).expect("torques");
        physics.forward();
        let qacc = physics.joint_accelerations();
        let recovered = physics.inverse_dynamics(&qacc) - physics.passive_forces();
        let error = (recovered - DVector::from_column_slice(&tau)).abs().max();
        assert!(error < 1e-8, "{error}");
    }
}

#[test]
fn a_diverging_step_fails_loudly() {
    let mut physics = free_space(true);
    physics.set_joint_velocities(&[1e12; NJ]);
    let mut failure = None;
    for _ in 0..10 {
        if let Err(error) = physics.step() {
            failure = Some(error);
            break;
        }
    }
    match failure {
        Some(SimError::PhysicsWarning { .. } | SimError::NonFinite { .. }) => {}
        other => panic!("expected a physics warning, got {other:?}"),
    }
}

#[test]
fn bad_torque_vectors_are_refused() {
    let mut physics = free_space(true);
    assert!(matches!(
        physics.set_torques(&[0.0; 3]),
        Err(SimError::Shape { .. })
    ));
    let mut tau = [0.0; NJ];
    tau[2] = f64::NAN;
    assert!(matches!(
        physics.set_torques(&tau),
        Err(SimError::NonFinite { .. })
    ));
}
