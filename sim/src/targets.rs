//! The non-cooperative targets of §3.2 and §4.4 and their grasp regions (Fig. 6).
//!
//! Each target is one free body named `target` whose frame is its geometric centre. Its
//! grasp region — the blue areas of Fig. 6 — is stored in that frame: the point P where the
//! gripper's `grasp_center` site belongs, the approach direction (the {E} z axis at capture)
//! and the {E} x axis, plus the symmetries that give equivalent grasps.
//!
//! - `satellite`: a 2×1×1 m, 40 kg box with Table 1's inertia and two solar panels on its ±y
//!   faces, set back towards −x. The gripper approaches along the main (long) x axis and
//!   encloses the +x end of the body, away from the panels. This is the grasp the paper's
//!   Fig. 11 shows: the end-effector finishes 0.93 m along the target's x axis.
//! - `plate`: a 1×1×0.04 m panel; approached along its normal, fingers on its four edges.
//! - `rod`: a 1.6 m long, 0.2 m thick cylinder along x; approached across its middle with the
//!   fingers at 45° to the axis, so all four wrap it (Table 3: "align with the target axis,
//!   encircle the target").
//! - `irregular`: a 1 m cube (14 kg) with a spherical tank, a nozzle and a fin on it (20 kg
//!   in all); grasped at the bare +x end of the cube.

use crate::pose::{Pose, rotation_from_x_z};
use crate::{Result, SimError};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Stand-off of the pre-grasp pose behind the capture pose along the approach axis, m: the
/// hand comes in straight along the axis over this last stretch.
pub const PRE_GRASP_DISTANCE: f64 = 0.3;

/// The four target types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum TargetKind {
    Satellite,
    Plate,
    Rod,
    Irregular,
}

impl TargetKind {
    pub const ALL: [TargetKind; 4] = [
        TargetKind::Satellite,
        TargetKind::Plate,
        TargetKind::Rod,
        TargetKind::Irregular,
    ];

    pub fn name(self) -> &'static str {
        match self {
            TargetKind::Satellite => "satellite",
            TargetKind::Plate => "plate",
            TargetKind::Rod => "rod",
            TargetKind::Irregular => "irregular",
        }
    }

    /// Index used for one-hot encodings.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The grasp region of this target, in its own frame.
    pub fn grasp_region(self) -> GraspRegion {
        let x = Vector3::x();
        let y = Vector3::y();
        let z = Vector3::z();
        match self {
            TargetKind::Satellite => GraspRegion {
                point: Vector3::new(0.90, 0.0, 0.0),
                approach: -x,
                ee_x: y,
                radius: 0.10,
                symmetry_turns: 2,
            },
            TargetKind::Plate => GraspRegion {
                point: Vector3::new(0.0, 0.0, 0.17),
                approach: -z,
                ee_x: x,
                radius: 0.10,
                symmetry_turns: 4,
            },
            TargetKind::Rod => GraspRegion {
                point: Vector3::new(0.0, 0.0, -0.10),
                approach: -z,
                ee_x: (x + y).normalize(),
                radius: 0.10,
                symmetry_turns: 2,
            },
            TargetKind::Irregular => GraspRegion {
                point: Vector3::new(0.40, 0.0, 0.0),
                approach: -x,
                ee_x: y,
                radius: 0.08,
                symmetry_turns: 1,
            },
        }
    }

    /// The `<body name="target">` element at `pose`, with a free joint.
    pub fn body_xml(self, pose: &Pose) -> String {
        let q = crate::pose::mujoco_quat(&pose.rotation);
        let p = pose.position;
        let geoms = match self {
            TargetKind::Satellite => SATELLITE_GEOMS,
            TargetKind::Plate => PLATE_GEOMS,
            TargetKind::Rod => ROD_GEOMS,
            TargetKind::Irregular => IRREGULAR_GEOMS,
        };
        format!(
            "    <body name=\"target\" pos=\"{} {} {}\" quat=\"{} {} {} {}\" childclass=\"target\">\n      <freejoint name=\"target_free\"/>\n{geoms}      <site name=\"target_grasp\" pos=\"{gx} {gy} {gz}\" size=\"0.03\" rgba=\"0 0 1 1\"/>\n    </body>\n",
            p.x,
            p.y,
            p.z,
            q[0],
            q[1],
            q[2],
            q[3],
            gx = self.grasp_region().point.x,
            gy = self.grasp_region().point.y,
            gz = self.grasp_region().point.z,
        )
    }
}

/// Satellite body with Table 1's mass and inertia (the panels are massless so the body's
/// compiled mass and inertia are exactly Table 1's).
const SATELLITE_GEOMS: &str = r#"      <inertial pos="0 0 0" mass="40" diaginertia="6.386 6.329 5.640"/>
      <geom name="satellite_body" type="box" size="1 0.5 0.5" rgba="0.8 0.65 0.2 1" mass="0"/>
      <geom name="satellite_boom_left" type="capsule" fromto="-0.3 0.5 0 -0.3 0.6 0" size="0.02" mass="0"/>
      <geom name="satellite_boom_right" type="capsule" fromto="-0.3 -0.5 0 -0.3 -0.6 0" size="0.02" mass="0"/>
      <geom name="satellite_panel_left" type="box" pos="-0.3 1.1 0" size="0.4 0.5 0.01" rgba="0.1 0.15 0.5 1" mass="0"/>
      <geom name="satellite_panel_right" type="box" pos="-0.3 -1.1 0" size="0.4 0.5 0.01" rgba="0.1 0.15 0.5 1" mass="0"/>
"#;

/// 10 kg aluminium-like plate, inertia from its geometry.
const PLATE_GEOMS: &str = r#"      <geom name="plate" type="box" size="0.5 0.5 0.02" mass="10" rgba="0.6 0.6 0.65 1"/>
"#;

/// 8 kg rod along x.
const ROD_GEOMS: &str = r#"      <geom name="rod" type="cylinder" fromto="-0.8 0 0 0.8 0 0" size="0.1" mass="8" rgba="0.55 0.5 0.45 1"/>
"#;

/// A combined target: a box, a spherical tank on its −x end and a cylindrical nozzle on top.
const IRREGULAR_GEOMS: &str = r#"      <geom name="irregular_box" type="box" size="0.5 0.5 0.5" mass="14" rgba="0.7 0.4 0.3 1"/>
      <geom name="irregular_tank" type="sphere" pos="-0.75 0 0" size="0.35" mass="4" rgba="0.6 0.6 0.6 1"/>
      <geom name="irregular_nozzle" type="cylinder" fromto="-0.2 0 0.5 -0.2 0 0.9" size="0.12" mass="1.5" rgba="0.3 0.3 0.3 1"/>
      <geom name="irregular_fin" type="box" pos="-0.15 0.62 -0.2" size="0.15 0.12 0.02" mass="0.5" rgba="0.3 0.3 0.6 1"/>
"#;

impl fmt::Display for TargetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TargetKind {
    type Err = SimError;
    fn from_str(text: &str) -> Result<Self> {
        TargetKind::ALL
            .into_iter()
            .find(|kind| kind.name() == text)
            .ok_or_else(|| SimError::UnknownTarget(text.to_string()))
    }
}

/// Where and how a target is grasped, in the target's own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspRegion {
    /// Where the gripper's `grasp_center` site belongs (P), m.
    pub point: Vector3<f64>,
    /// The {E} z axis at capture: the direction in which the fingers close (unit).
    pub approach: Vector3<f64>,
    /// The {E} x axis at capture, orthogonal to `approach` (unit): where finger 1 points.
    pub ee_x: Vector3<f64>,
    /// Radius of the region around `point` in which a grasp point is acceptable, m.
    pub radius: f64,
    /// Rotations by 2π/n about the approach axis that give an equivalent grasp.
    pub symmetry_turns: u32,
}

impl GraspRegion {
    /// The {E} orientation at capture, in the target frame.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        rotation_from_x_z(self.ee_x, self.approach)
    }

    /// The planned capture pose g = (P | R) in the world, for a target at `target`: the pose
    /// the `grasp_center` site should take.
    pub fn capture_pose(&self, target: &Pose) -> Pose {
        target.compose(&Pose::new(self.point, self.rotation()))
    }

    /// The pre-grasp pose: the capture pose backed off along the approach axis by
    /// [`PRE_GRASP_DISTANCE`].
    pub fn pre_grasp_pose(capture: &Pose) -> Pose {
        Self::backed_off(capture, PRE_GRASP_DISTANCE)
    }

    /// The capture pose backed off along its approach axis ({E} z) by `distance` metres, at
    /// the same attitude.
    pub fn backed_off(capture: &Pose, distance: f64) -> Pose {
        Pose::new(
            capture.position - capture.rotation * Vector3::z() * distance,
            capture.rotation,
        )
    }

    /// All equivalent capture poses (one per symmetry turn).
    pub fn equivalent_capture_poses(&self, target: &Pose) -> Vec<Pose> {
        self.equivalents_of(&self.capture_pose(target))
    }

    /// The capture poses equivalent to `base` (itself first): `base` turned about its
    /// approach axis by 2πk/n, k = 0…n−1.
    pub fn equivalents_of(&self, base: &Pose) -> Vec<Pose> {
        (0..self.symmetry_turns.max(1))
            .map(|k| {
                let turn = std::f64::consts::TAU * k as f64 / self.symmetry_turns.max(1) as f64;
                let about_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn);
                Pose::new(base.position, base.rotation * about_z)
            })
            .collect()
    }

    /// The equivalent capture pose whose attitude is nearest `current` (for example the
    /// gripper's present attitude).
    pub fn nearest_capture_pose(&self, target: &Pose, current: &UnitQuaternion<f64>) -> Pose {
        let candidates = self.equivalent_capture_poses(target);
        let mut best = candidates[0];
        for candidate in candidates {
            if candidate.rotation.angle_to(current) < best.rotation.angle_to(current) {
                best = candidate;
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_is_refused() {
        for kind in TargetKind::ALL {
            assert_eq!(kind.name().parse::<TargetKind>().expect("known"), kind);
        }
        let error = "asteroid".parse::<TargetKind>().expect_err("unknown");
        assert!(error.to_string().contains("asteroid"));
    }

    #[test]
    fn grasp_frames_are_rotations() {
        for kind in TargetKind::ALL {
            let region = kind.grasp_region();
            assert!(region.approach.dot(&region.ee_x).abs() < 1e-12, "{kind}");
            let r = region.rotation();
            assert!((r * Vector3::z() - region.approach).norm() < 1e-9, "{kind}");
            assert!((r * Vector3::x() - region.ee_x).norm() < 1e-9, "{kind}");
        }
    }
}
