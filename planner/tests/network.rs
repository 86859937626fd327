//! The planning network: a short training run beats the constant predictor on held-out
//! poses, the weights file round-trips, bad weights and NaN poses are refused, and the
//! environment takes g from the shipped network within the accuracy the README reports.

use capture_planner::dataset::{self, GeneratorOptions};
use capture_planner::eval::{self, ConstantPlanner};
use capture_planner::train::{self, TrainOptions};
use capture_planner::{NetworkPlanner, PlannerError, PlannerKind};
use capture_sim::pose::Pose;
use capture_sim::task::{CaptureEnv, TaskConfig, observation, scenario};
use capture_sim::{AnalyticPlanner, CapturePlanner, TargetKind};
use nalgebra::Vector3;
use std::sync::Arc;

fn generate(count: usize, seed: u64) -> dataset::Dataset {
    dataset::generate(&GeneratorOptions {
        targets: TargetKind::ALL.to_vec(),
        count,
        seed,
        threads: 2,
    })
    .expect("generate")
}

#[test]
fn a_short_training_run_beats_the_constant_predictor() {
    let train_data = generate(25, 1);
    let held_out = generate(6, 2);
    let options = TrainOptions {
        hidden: vec![64, 64],
        steps: 300,
        batch_size: 64,
        learning_rate: 3e-3,
        seed: 0,
    };
    let mut losses = Vec::new();
    let network = train::train(&train_data, &options, 50, |p| losses.push(p.loss)).expect("train");
    assert!(losses.last() < losses.first(), "the loss falls: {losses:?}");
    let constant = ConstantPlanner::fit(&train_data).expect("constant");
    let net = eval::evaluate(&network, &held_out, true, 2).expect("network score");
    let floor = eval::evaluate(&constant, &held_out, false, 1).expect("constant score");
    assert!(
        net.overall.mean_position_error_mm < floor.overall.mean_position_error_mm,
        "{net:?} vs {floor:?}"
    );
    assert!(
        net.overall.mean_orientation_error_deg < floor.overall.mean_orientation_error_deg,
        "{net:?} vs {floor:?}"
    );
    let share = net.overall.reachable_share.expect("reach checked");
    assert!((0.0..=1.0).contains(&share));

    // The file round-trips to the same predictions.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("planner.safetensors");
    network.save(&path).expect("save");
    let loaded = NetworkPlanner::load(&path).expect("load");
    assert_eq!(loaded.hidden(), vec![64, 64]);
    let pose = held_out.samples[0].target_pose().expect("pose");
    let a = network.plan(TargetKind::Rod, &pose).expect("plan");
    let b = loaded.plan(TargetKind::Rod, &pose).expect("plan");
    assert!((a.position - b.position).norm() < 1e-9 && a.rotation.angle_to(&b.rotation) < 1e-9);

    // The per-step path outside candle computes what the candle network computes.
    let targets: Vec<(TargetKind, Pose)> = held_out
        .samples
        .iter()
        .map(|s| (s.target, s.target_pose().expect("pose")))
        .collect();
    let batch = network.plan_batch(&targets).expect("batch");
    for ((kind, pose), candle) in targets.iter().zip(&batch) {
        let one = network.plan_one(*kind, pose).expect("one");
        assert!((one.position - candle.position).norm() < 1e-5, "{kind}");
        assert!(one.rotation.angle_to(&candle.rotation) < 1e-4, "{kind}");
    }
}

#[test]
fn bad_weights_and_poses_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = NetworkPlanner::load(&dir.path().join("none.safetensors")).expect_err("missing");
    assert!(matches!(missing, PlannerError::Io { .. }), "{missing}");
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not weights").expect("write");
    let error = NetworkPlanner::load(&junk).expect_err("junk");
    assert!(error.to_string().contains("safetensors"), "{error}");
    let error = "learned"
        .parse::<PlannerKind>()
        .expect_err("unknown planner");
    assert!(error.to_string().contains("learned"), "{error}");

    let network = NetworkPlanner::from_bytes(capture_planner::SHIPPED_WEIGHTS).expect("shipped");
    let nan = Pose::new(Vector3::new(-2.0, f64::NAN, 1.0), Default::default());
    for planner in [&network as &dyn CapturePlanner, &AnalyticPlanner] {
        let error = planner.plan(TargetKind::Plate, &nan).expect_err("NaN");
        assert!(error.to_string().contains("not finite"), "{error}");
    }
}

#[test]
fn the_environment_takes_g_from_the_shipped_network() {
    let network: Arc<dyn CapturePlanner> =
        capture_planner::build(PlannerKind::Network, None).expect("shipped network");
    assert_eq!(network.name(), "network");
    let mut learned = CaptureEnv::with_planner(TaskConfig::default(), network).expect("env");
    let mut exact = CaptureEnv::new(TaskConfig::default()).expect("env");
    for kind in TargetKind::ALL {
        let spec = scenario::find(&format!("random-{kind}"), &[]).expect("scenario");
        let a = learned.reset(3, &spec).expect("reset");
        let b = exact.reset(3, &spec).expect("reset");
        let action = [0.2f32; capture_sim::task::ACT_DIM];
        let (mut a, mut b) = (a, b);
        for _ in 0..5 {
            a = learned.step(&action).expect("step").observation;
            b = exact.step(&action).expect("step").observation;
        }
        // Same physics (g only enters the observation and the reward) …
        assert_eq!(
            a[observation::TARGET_POSITION],
            b[observation::TARGET_POSITION]
        );
        // … and a planned pose within a few centimetres and degrees of the exact one.
        let gap: f32 = a[observation::PLANNED_POSITION]
            .iter()
            .zip(&b[observation::PLANNED_POSITION])
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(gap < 0.03, "{kind}: planned points {gap} m apart");
        let learned_g = learned.planned_pose().expect("g");
        let exact_g = exact.planned_pose().expect("g");
        assert!(
            learned_g.rotation.angle_to(&exact_g.rotation).to_degrees() < 5.0,
            "{kind}: the network's R is far from the region's"
        );
    }
}
