//! Closing the fingers at full torque on each target: no explosion, no tunnelling, and the
//! closed hand holds the target.

use capture_sim::{Physics, TargetKind};
use nalgebra::Vector3;

/// Largest penetration accepted at any contact, m: well under the 0.045–0.05 m finger radius,
/// so no finger tunnels into a target (MuJoCo's soft contacts allow a few mm).
const MAX_PENETRATION: f64 = 0.02;
/// Largest change of the target's pose in the hand while holding, m.
const MAX_HOLD_DRIFT: f64 = 0.01;

#[test]
fn full_torque_closing_holds_every_target() {
    for kind in TargetKind::ALL {
        let mut physics = Physics::at_capture_pose(kind).expect("scene");
        assert_eq!(
            physics.target_contacts().points,
            0,
            "{kind}: the open hand must start clear of the target"
        );
        physics.set_finger_torques_closing(1.0);
        let mut deepest: f64 = 0.0;
        for _ in 0..1500 {
            physics
                .step()
                .unwrap_or_else(|error| panic!("{kind}: {error}"));
            deepest = deepest.max(physics.target_contacts().max_penetration);
        }
        let contacts = physics.target_contacts();
        assert!(
            contacts.all_fingers(),
            "{kind}: fingers touching {:?}",
            contacts.finger
        );
        assert!(
            !contacts.palm && !contacts.arm,
            "{kind}: the palm or arm touches the target"
        );
        // Hold for 2 s, with a 20 N push on the target for the first second.
        let in_hand = physics
            .grasp_center_pose()
            .inverse()
            .compose(&physics.target_pose());
        let mut drift: f64 = 0.0;
        for step in 0..1000 {
            let push = if step < 500 {
                Vector3::new(0.0, 0.0, 20.0)
            } else {
                Vector3::zeros()
            };
            physics.apply_target_force(push);
            physics
                .step()
                .unwrap_or_else(|error| panic!("{kind}: {error}"));
            deepest = deepest.max(physics.target_contacts().max_penetration);
            let now = physics
                .grasp_center_pose()
                .inverse()
                .compose(&physics.target_pose());
            drift = drift.max((now.position - in_hand.position).norm());
        }
        eprintln!("{kind}: deepest penetration {deepest:.4} m, drift while held {drift:.4} m");
        assert!(deepest < MAX_PENETRATION, "{kind}: penetration {deepest}");
        assert!(
            drift < MAX_HOLD_DRIFT,
            "{kind}: the target slipped {drift} m in the hand"
        );
        assert!(
            physics.target_contacts().all_fingers(),
            "{kind}: lost a finger contact"
        );
    }
}
