//! The state of §3.5 as the networks see it. Every index is listed here and nowhere else.
//!
//! | indices | quantity | unit |
//! |---|---|---|
//! | 0..6 | arm joint angles q_1…q_6 | rad |
//! | 6..12 | arm joint velocities q̇_1…q̇_6 | rad/s |
//! | 12..20 | finger joint angles θ_11, θ_12, θ_21, …, θ_42 | rad |
//! | 20..28 | finger joint velocities | rad/s |
//! | 28..31 | end-effector position (grasp centre) x_b, y_b, z_b | m |
//! | 31..37 | end-effector attitude: first two columns of its rotation matrix | – |
//! | 37..40 | target position x_o, y_o, z_o | m |
//! | 40..46 | target attitude: first two columns of its rotation matrix | – |
//! | 46..49 | planned grasp point P of g = (P, R) | m |
//! | 49..55 | planned attitude R: first two columns | – |
//! | 55..58 | P − end-effector position | m |
//! | 58 | stage: 0 approach, 1 enclose | – |
//! | 59..63 | finger i touches the target (0 or 1), i = 1…4 | – |
//! | 63..66 | attitude error: rotation vector of R·R_bᵀ (world frame, norm = o_p) | rad |
//!
//! Attitudes go to the networks as two rotation-matrix columns (a continuous encoding; Euler
//! angles jump at ±π). Euler angles as the paper writes Ω_b and Ω_o are in `StepInfo`.
//!
//! Entries 55..58 and 63..66 add nothing the state of §3.5 lacks: they are g minus Ω_b, written
//! out so that the networks need not learn a subtraction of positions and a product of
//! rotations before they can learn to move towards g.

use crate::pose::Pose;
use nalgebra::{UnitQuaternion, Vector3};

pub const ARM_Q: std::ops::Range<usize> = 0..6;
pub const ARM_QDOT: std::ops::Range<usize> = 6..12;
pub const FINGER_Q: std::ops::Range<usize> = 12..20;
pub const FINGER_QDOT: std::ops::Range<usize> = 20..28;
pub const EE_POSITION: std::ops::Range<usize> = 28..31;
pub const EE_ROTATION: std::ops::Range<usize> = 31..37;
pub const TARGET_POSITION: std::ops::Range<usize> = 37..40;
pub const TARGET_ROTATION: std::ops::Range<usize> = 40..46;
pub const PLANNED_POSITION: std::ops::Range<usize> = 46..49;
pub const PLANNED_ROTATION: std::ops::Range<usize> = 49..55;
pub const POSITION_ERROR: std::ops::Range<usize> = 55..58;
pub const STAGE: usize = 58;
pub const FINGER_CONTACT: std::ops::Range<usize> = 59..63;
pub const ROTATION_ERROR: std::ops::Range<usize> = 63..66;

/// Length of the observation vector.
pub const OBS_DIM: usize = 66;
/// Length of the action vector: 14 normalised torques.
pub const ACT_DIM: usize = 14;

/// Largest joint speed an observation may report, rad/s; beyond it the physics has diverged.
pub const MAX_JOINT_SPEED: f64 = 20.0;
/// Largest position an observation may report, m.
pub const MAX_POSITION: f64 = 10.0;

/// Bounds of every entry: [low, high], on an arm whose base joint turns ±`base_range_deg`
/// (`TaskConfig::base_range_deg`).
pub fn bounds(base_range_deg: f64) -> Vec<[f64; 2]> {
    let mut b = vec![[0.0, 0.0]; OBS_DIM];
    let ranges = crate::robot::arm_ranges_deg(base_range_deg);
    for (slot, [lo, hi]) in b[ARM_Q].iter_mut().zip(ranges) {
        *slot = [lo.to_radians() - 0.05, hi.to_radians() + 0.05];
    }
    for i in 0..4 {
        let [lo1, hi1] = crate::robot::SEGMENT1.range_deg;
        let [lo2, hi2] = crate::robot::SEGMENT2.range_deg;
        b[FINGER_Q.start + 2 * i] = [lo1.to_radians() - 0.05, hi1.to_radians() + 0.05];
        b[FINGER_Q.start + 2 * i + 1] = [lo2.to_radians() - 0.05, hi2.to_radians() + 0.05];
    }
    for k in ARM_QDOT.chain(FINGER_QDOT) {
        b[k] = [-MAX_JOINT_SPEED, MAX_JOINT_SPEED];
    }
    for k in EE_POSITION
        .chain(TARGET_POSITION)
        .chain(PLANNED_POSITION)
        .chain(POSITION_ERROR)
    {
        b[k] = [-MAX_POSITION, MAX_POSITION];
    }
    for k in EE_ROTATION.chain(TARGET_ROTATION).chain(PLANNED_ROTATION) {
        b[k] = [-1.0 - 1e-6, 1.0 + 1e-6];
    }
    for k in ROTATION_ERROR {
        b[k] = [-std::f64::consts::PI - 1e-6, std::f64::consts::PI + 1e-6];
    }
    b[STAGE] = [0.0, 1.0];
    for k in FINGER_CONTACT {
        b[k] = [0.0, 1.0];
    }
    b
}

/// d_p, the grasp centre's distance from P, read off an observation's P − x_b entries.
pub fn distance_to_p(observation: &[f32]) -> f64 {
    observation[POSITION_ERROR]
        .iter()
        .map(|&x| f64::from(x).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The two first columns of R, as 6 numbers.
pub fn rotation_6d(rotation: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = rotation.to_rotation_matrix().into_inner();
    [
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
    ]
}

/// Everything that goes into one observation.
#[derive(Debug, Clone, Copy)]
pub struct ObservationParts<'a> {
    pub q: &'a [f64; 14],
    pub qdot: &'a [f64; 14],
    pub ee: &'a Pose,
    pub target: &'a Pose,
    pub planned: &'a Pose,
    pub enclosing: bool,
    pub finger_contact: [bool; 4],
}

/// Writes the observation into `out` (length [`OBS_DIM`]).
pub fn write(parts: &ObservationParts<'_>, out: &mut [f32]) {
    let mut put = |range: std::ops::Range<usize>, values: &[f64]| {
        for (slot, value) in out[range].iter_mut().zip(values) {
            *slot = *value as f32;
        }
    };
    put(ARM_Q, &parts.q[..6]);
    put(ARM_QDOT, &parts.qdot[..6]);
    put(FINGER_Q, &parts.q[6..]);
    put(FINGER_QDOT, &parts.qdot[6..]);
    put(EE_POSITION, parts.ee.position.as_slice());
    put(EE_ROTATION, &rotation_6d(&parts.ee.rotation));
    put(TARGET_POSITION, parts.target.position.as_slice());
    put(TARGET_ROTATION, &rotation_6d(&parts.target.rotation));
    put(PLANNED_POSITION, parts.planned.position.as_slice());
    put(PLANNED_ROTATION, &rotation_6d(&parts.planned.rotation));
    let error: Vector3<f64> = parts.planned.position - parts.ee.position;
    put(POSITION_ERROR, error.as_slice());
    put(STAGE..STAGE + 1, &[if parts.enclosing { 1.0 } else { 0.0 }]);
    let contacts: Vec<f64> = parts
        .finger_contact
        .iter()
        .map(|&c| if c { 1.0 } else { 0.0 })
        .collect();
    put(FINGER_CONTACT, &contacts);
    let rotation_error = (parts.planned.rotation * parts.ee.rotation.inverse()).scaled_axis();
    put(ROTATION_ERROR, rotation_error.as_slice());
}
