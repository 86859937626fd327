//! The measured version of the paper's Table 3 ("capture strategies for different targets"):
//! for one recorded capture, how the hand approached, how the fingers enclosed and how stable
//! the grasp was, read from the [`Trajectory`] rather than described in prose.

use super::env::{EndReason, Stage};
use super::trajectory::Trajectory;
use crate::pose::Pose;
use crate::targets::TargetKind;
use serde::{Deserialize, Serialize};

/// Table 3's three columns, measured (units in the field names; `None` where the episode
/// never got there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptureStrategy {
    pub scenario: String,
    pub target: TargetKind,
    pub success: bool,
    pub end: Option<EndReason>,
    // ---- Approach ----
    /// Simulated time until the switch to the enclose stage.
    pub approach_time_s: Option<f64>,
    /// Largest grasp-centre speed during the approach (between control steps).
    pub approach_max_ee_speed_m_per_s: f64,
    /// Largest arm joint speed over the whole episode (the paper stays under 0.15 rad/s).
    pub max_arm_joint_speed_rad_per_s: f64,
    /// d_p and o_p when the enclose stage began.
    pub switch_position_error_mm: Option<f64>,
    pub switch_orientation_error_deg: Option<f64>,
    // ---- Enclosing ----
    /// Fingers 1…4 in the order they first touched the target after the switch.
    pub finger_contact_order: Vec<usize>,
    /// Time from the switch to each finger's first contact (finger 1…4).
    pub finger_first_contact_s: [Option<f64>; 4],
    /// Time between the first and the last finger's first contact (the paper's "almost
    /// simultaneously" for the irregular target).
    pub finger_contact_spread_s: Option<f64>,
    /// Time from the switch until all four fingers touched at once.
    pub all_fingers_after_s: Option<f64>,
    /// Finger joint angles θ_i1, θ_i2 at the end, rad.
    pub final_finger_q_rad: [[f64; 2]; 4],
    // ---- Grasp stability ----
    /// Contact points between hand and target in the last row.
    pub final_contact_points: usize,
    /// Fingers touching in the last row.
    pub final_fingers_touching: usize,
    /// How far the target moved in the hand's frame from the first four-finger contact to
    /// the end: position and rotation.
    pub drift_in_hand_mm: Option<f64>,
    pub drift_in_hand_deg: Option<f64>,
    /// How far the target moved in the world over the episode.
    pub target_displacement_mm: f64,
    /// Largest normal force between robot and target.
    pub peak_contact_force_n: f64,
    /// Simulated time of the episode.
    pub duration_s: f64,
}

fn pose(values: &[f64; 6]) -> Option<Pose> {
    Pose::from_xyz_euler(*values).ok()
}

/// Measures Table 3's quantities on one trajectory.
pub fn measure(trajectory: &Trajectory) -> CaptureStrategy {
    let steps = &trajectory.steps;
    let switch = steps.iter().position(|s| s.stage == Stage::Enclose);
    let switch_time = switch.map(|k| steps[k].time_s);
    let approach_rows = &steps[..switch.unwrap_or(steps.len())];
    let approach_max_ee_speed_m_per_s = approach_rows
        .windows(2)
        .map(|w| {
            let (a, b) = (&w[0].ee_pose, &w[1].ee_pose);
            let distance =
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            distance / (w[1].time_s - w[0].time_s).max(f64::EPSILON)
        })
        .fold(0.0, f64::max);
    let max_arm_joint_speed_rad_per_s = steps
        .iter()
        .flat_map(|s| s.arm_qdot_rad_per_s.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);

    let mut finger_first_contact_s = [None; 4];
    let mut all_fingers_row = None;
    if let Some(k0) = switch {
        for (k, row) in steps.iter().enumerate().skip(k0) {
            for (i, &touching) in row.finger_contact.iter().enumerate() {
                if touching && finger_first_contact_s[i].is_none() {
                    finger_first_contact_s[i] = Some(row.time_s - steps[k0].time_s);
                }
            }
            if all_fingers_row.is_none() && row.finger_contact.iter().all(|&t| t) {
                all_fingers_row = Some(k);
            }
        }
    }
    let mut finger_contact_order: Vec<usize> = (0..4)
        .filter(|&i| finger_first_contact_s[i].is_some())
        .collect();
    finger_contact_order.sort_by(|&a, &b| {
        finger_first_contact_s[a]
            .unwrap_or(f64::INFINITY)
            .total_cmp(&finger_first_contact_s[b].unwrap_or(f64::INFINITY))
    });
    let finger_contact_spread_s = match finger_first_contact_s {
        [Some(a), Some(b), Some(c), Some(d)] => {
            Some(a.max(b).max(c).max(d) - a.min(b).min(c).min(d))
        }
        _ => None,
    };

    let last = steps.last();
    let in_hand = |k: usize| -> Option<Pose> {
        Some(
            pose(&steps[k].ee_pose)?
                .inverse()
                .compose(&pose(&steps[k].target_pose)?),
        )
    };
    let drift = all_fingers_row.and_then(|k| {
        let (start, end) = (in_hand(k)?, in_hand(steps.len() - 1)?);
        Some((
            (end.position - start.position).norm() * 1e3,
            end.rotation.angle_to(&start.rotation).to_degrees(),
        ))
    });
    let target_displacement_mm = match (steps.first(), last) {
        (Some(a), Some(b)) => {
            let (a, b) = (&a.target_pose, &b.target_pose);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt() * 1e3
        }
        _ => 0.0,
    };
    CaptureStrategy {
        scenario: trajectory.scenario.clone(),
        target: trajectory.target,
        success: trajectory.success,
        end: trajectory.end,
        approach_time_s: switch_time,
        approach_max_ee_speed_m_per_s,
        max_arm_joint_speed_rad_per_s,
        switch_position_error_mm: switch.map(|k| steps[k].d_p_m * 1e3),
        switch_orientation_error_deg: switch.map(|k| steps[k].o_p_rad.to_degrees()),
        finger_contact_order: finger_contact_order.into_iter().map(|i| i + 1).collect(),
        finger_first_contact_s,
        finger_contact_spread_s,
        all_fingers_after_s: all_fingers_row
            .zip(switch_time)
            .map(|(k, t0)| steps[k].time_s - t0),
        final_finger_q_rad: last.map(|s| s.finger_q_rad).unwrap_or_default(),
        final_contact_points: last.map(|s| s.contact_points).unwrap_or(0),
        final_fingers_touching: last
            .map(|s| s.finger_contact.iter().filter(|&&t| t).count())
            .unwrap_or(0),
        drift_in_hand_mm: drift.map(|d| d.0),
        drift_in_hand_deg: drift.map(|d| d.1),
        target_displacement_mm,
        peak_contact_force_n: steps
            .iter()
            .map(|s| s.max_contact_force_n)
            .fold(0.0, f64::max),
        duration_s: last.map(|s| s.time_s).unwrap_or(0.0),
    }
}
