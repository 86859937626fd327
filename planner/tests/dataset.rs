//! The generator in real MuJoCo: deterministic for a seed, annotations inside the grasp
//! region, IK solutions that reach the annotated pose, files that round-trip, bad input refused.

use capture_planner::PlannerError;
use capture_planner::dataset::{self, Dataset, GeneratorOptions};
use capture_sim::physics::Physics;
use capture_sim::pose::Pose;
use capture_sim::scene::SceneOptions;
use capture_sim::targets::TargetKind;
use nalgebra::Vector3;
use std::sync::OnceLock;

/// A few samples of every target type, generated once for the whole file.
fn small() -> &'static Dataset {
    static DATA: OnceLock<Dataset> = OnceLock::new();
    DATA.get_or_init(|| {
        dataset::generate(&GeneratorOptions {
            targets: TargetKind::ALL.to_vec(),
            count: 4,
            seed: 11,
            threads: 2,
        })
        .expect("generate")
    })
}

#[test]
fn generator_is_deterministic_for_a_seed() {
    let options = GeneratorOptions {
        targets: vec![TargetKind::Rod, TargetKind::Satellite],
        count: 3,
        seed: 5,
        threads: 2,
    };
    let a = dataset::generate(&options).expect("first");
    let b = dataset::generate(&GeneratorOptions {
        threads: 1,
        ..options.clone()
    })
    .expect("second");
    assert_eq!(a, b, "same seed, different thread count: same dataset");
    let c = dataset::generate(&GeneratorOptions { seed: 6, ..options }).expect("third");
    assert_ne!(
        a.samples[0].p_t, c.samples[0].p_t,
        "another seed draws other poses"
    );
    assert_eq!(a.manifest.seed, 5);
    assert_eq!(a.manifest.generator_version, dataset::GENERATOR_VERSION);
}

#[test]
fn annotations_lie_inside_the_grasp_region() {
    let data = small();
    for kind in TargetKind::ALL {
        let accepted = data.accepted().filter(|s| s.target == kind).count();
        assert_eq!(accepted, 4, "{kind}: the count is of accepted samples");
    }
    for sample in &data.samples {
        let region = sample.target.grasp_region();
        let target = sample.target_pose().expect("target pose");
        let g = sample.capture_pose().expect("g");
        // In the target's frame: the grasp point within the region, the approach axis the
        // region's, and R one of the region's equivalent grasps.
        let local = target.inverse().compose(&g);
        assert!(
            (local.position - region.point).norm() <= region.radius,
            "{sample:?}"
        );
        let approach = local.rotation * Vector3::z();
        assert!((approach - region.approach).norm() < 1e-9, "{sample:?}");
        let equivalent = region.equivalent_capture_poses(&target)[sample.symmetry];
        assert!(
            equivalent.rotation.angle_to(&g.rotation) < 1e-9,
            "{sample:?}"
        );
        // Inside the sampling box.
        let (lo, hi) = dataset::sampling_box();
        assert!((0..3).all(|k| sample.p_t[k] >= lo[k] && sample.p_t[k] <= hi[k]));
    }
}

#[test]
fn ik_solutions_reach_the_annotated_pose() {
    let data = small();
    let tolerance = capture_sim::ik::IkOptions::default();
    for kind in TargetKind::ALL {
        let mut physics = Physics::new(&SceneOptions::new(
            kind,
            SceneOptions::default_target_pose(kind),
        ))
        .expect("physics");
        for sample in data.accepted().filter(|s| s.target == kind) {
            physics.reset_robot(&capture_sim::ik::with_open_hand(&sample.ik_arm));
            physics.forward();
            let reached = physics.grasp_center_pose();
            let g = sample.capture_pose().expect("g");
            assert!(
                (reached.position - g.position).norm() < tolerance.position_tolerance,
                "{kind}: {:?} vs {:?}",
                reached.position,
                g.position
            );
            assert!(reached.rotation.angle_to(&g.rotation) < tolerance.orientation_tolerance);
            assert!(sample.ik_position_error_m < tolerance.position_tolerance);
        }
    }
}

#[test]
fn files_round_trip_and_bad_files_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    dataset::write(small(), dir.path()).expect("write");
    let back = dataset::read(dir.path()).expect("read");
    assert_eq!(back.manifest, small().manifest);
    assert_eq!(back.samples.len(), small().samples.len());
    for (a, b) in back.samples.iter().zip(&small().samples) {
        assert_eq!(a.target, b.target);
        assert!((0..3).all(|k| (a.g_position[k] - b.g_position[k]).abs() < 1e-12));
    }

    // A missing folder names the file.
    let missing = dataset::read(&dir.path().join("nowhere")).expect_err("missing");
    assert!(matches!(missing, PlannerError::Io { .. }), "{missing}");
    assert!(missing.to_string().contains("manifest.json"), "{missing}");

    // NaN in a pose: the line is named.
    let samples = dir.path().join(dataset::SAMPLES_FILE);
    let text = std::fs::read_to_string(&samples).expect("samples");
    let first = text.lines().next().expect("a line");
    let value: serde_json::Value = serde_json::from_str(first).expect("json");
    let x = value["p_t"][0].to_string();
    let broken = text.replacen(&x, "NaN", 1);
    std::fs::write(&samples, broken).expect("write");
    let error = dataset::read(dir.path()).expect_err("NaN");
    assert!(error.to_string().contains("line 1"), "{error}");

    // A manifest of another format.
    let manifest = dir.path().join(dataset::MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest).expect("manifest");
    std::fs::write(&manifest, text.replace(dataset::FORMAT, "something-else")).expect("write");
    let error = dataset::read(dir.path()).expect_err("format");
    assert!(error.to_string().contains("something-else"), "{error}");
}

#[test]
fn bad_generator_input_is_refused() {
    let error = "asteroid"
        .parse::<TargetKind>()
        .expect_err("unknown target");
    assert!(error.to_string().contains("asteroid"));
    let error = dataset::generate(&GeneratorOptions {
        targets: vec![TargetKind::Rod],
        count: 0,
        seed: 0,
        threads: 1,
    })
    .expect_err("zero count");
    assert!(error.to_string().contains("count"), "{error}");
    let mut physics = Physics::new(&SceneOptions::new(
        TargetKind::Rod,
        SceneOptions::default_target_pose(TargetKind::Rod),
    ))
    .expect("physics");
    let nan = Pose::new(Vector3::new(f64::NAN, -1.0, 1.0), Default::default());
    let error = dataset::annotate(&mut physics, TargetKind::Rod, &nan).expect_err("NaN");
    assert!(error.to_string().contains("not finite"), "{error}");
}
