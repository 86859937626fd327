//! The compiled MJCF matches the paper's robot (Table 1) and keeps its published names.

use capture_sim::robot::{self, ARM, SEGMENT1, SEGMENT2};
use capture_sim::{Physics, Pose, SceneOptions, TargetKind};
use mujoco_rs::prelude::{MjModel, MjtObjBase};

fn scene(kind: TargetKind) -> Physics {
    Physics::new(&SceneOptions::new(
        kind,
        SceneOptions::default_target_pose(kind),
    ))
    .expect("scene compiles")
}

fn body(model: &MjModel, name: &str) -> usize {
    model
        .name_to_id(MjtObjBase::mjOBJ_BODY, name)
        .unwrap_or_else(|| panic!("no body {name}"))
}

#[test]
fn every_target_compiles_with_the_published_names() {
    for kind in TargetKind::ALL {
        let physics = scene(kind);
        let model = physics.model();
        for link in ARM.iter() {
            body(model, link.body);
            assert!(
                model
                    .name_to_id(MjtObjBase::mjOBJ_JOINT, link.joint)
                    .is_some(),
                "{}",
                link.joint
            );
        }
        for i in 1..=4 {
            for j in 1..=2 {
                body(model, &robot::finger_body(i, j));
                assert!(
                    model
                        .name_to_id(MjtObjBase::mjOBJ_JOINT, &robot::finger_joint(i, j))
                        .is_some()
                );
            }
        }
        body(model, "target");
        for site in ["ee", "grasp_center"] {
            assert!(
                model.name_to_id(MjtObjBase::mjOBJ_SITE, site).is_some(),
                "{site}"
            );
        }
        assert_eq!(model.ffi().nu, 14, "one motor per joint");
        assert_eq!(
            model.ffi().nv,
            14 + 6,
            "14 hinges and the target's free joint"
        );
    }
}

#[test]
fn masses_and_inertias_equal_table_1() {
    let physics = scene(TargetKind::Satellite);
    let model = physics.model();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    for link in ARM.iter() {
        let b = body(model, link.body);
        assert!(
            close(model.body_mass()[b], link.mass),
            "{} mass {}",
            link.body,
            model.body_mass()[b]
        );
        let inertia = model.body_inertia()[b];
        let mut got = inertia.to_vec();
        let mut want = link.inertia.to_vec();
        got.sort_by(f64::total_cmp);
        want.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!(
                close(*g, *w),
                "{} inertia {inertia:?} vs {:?}",
                link.body,
                link.inertia
            );
        }
    }
    for i in 1..=4 {
        for (j, spec) in [(1, SEGMENT1), (2, SEGMENT2)] {
            let b = body(model, &robot::finger_body(i, j));
            assert!(close(model.body_mass()[b], spec.mass));
            let inertia = model.body_inertia()[b];
            for (g, w) in inertia.iter().zip(&spec.inertia) {
                assert!(close(*g, *w), "finger {i} segment {j}: {inertia:?}");
            }
        }
    }
    let target = body(model, "target");
    assert!(close(model.body_mass()[target], 40.0));
    let inertia = model.body_inertia()[target];
    for (g, w) in inertia.iter().zip(&[6.386, 6.329, 5.640]) {
        assert!(close(*g, *w), "satellite inertia {inertia:?}");
    }
}

#[test]
fn link_lengths_follow_table_1() {
    let mut physics = scene(TargetKind::Satellite);
    physics.reset_robot(&[0.0; 14]);
    physics.forward();
    // At q = 0 the arm is straight up: the palm face sits at the summed link lengths.
    let total: f64 = ARM.iter().map(|l| l.length).sum::<f64>() + 2.0 * robot::PALM_HALF_THICKNESS;
    let ee = physics.ee_pose();
    assert!(
        (ee.position.z - total).abs() < 1e-9 && ee.position.x.abs() < 1e-9,
        "{:?}",
        ee.position
    );
    assert!((ee.rotation * nalgebra::Vector3::z() - nalgebra::Vector3::z()).norm() < 1e-9);
}

#[test]
fn options_are_zero_gravity_implicitfast_elliptic() {
    let physics = scene(TargetKind::Plate);
    let opt = physics.model().opt();
    assert_eq!(opt.gravity, [0.0, 0.0, 0.0]);
    assert_eq!(
        opt.integrator,
        mujoco_rs::mujoco_c::mjtIntegrator::mjINT_IMPLICITFAST as i32
    );
    assert_eq!(
        opt.cone,
        mujoco_rs::mujoco_c::mjtCone::mjCONE_ELLIPTIC as i32
    );
}

#[test]
fn exported_scene_loads_from_a_file_in_stock_mujoco() {
    let dir = std::env::temp_dir().join(format!("capture-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    for kind in TargetKind::ALL {
        let pose = Pose::parse("-1.5,0.5,1.2,0.3,-0.4,1.0").expect("pose");
        let path = dir.join(format!("{kind}.xml"));
        std::fs::write(&path, SceneOptions::new(kind, pose).to_mjcf()).expect("write");
        let model = MjModel::from_xml(&path).expect("stock MuJoCo loads the export");
        let target = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "target")
            .expect("target");
        let p = model.body_pos()[target];
        assert!(
            (p[0] + 1.5).abs() < 1e-12 && (p[1] - 0.5).abs() < 1e-12 && (p[2] - 1.2).abs() < 1e-12
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
