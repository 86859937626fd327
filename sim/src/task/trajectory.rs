//! Recording one episode of a controller, control step by control step: what the paper's
//! Figs. 9–13 plot (arm and finger joint angles and speeds, end-effector and target
//! positions and their distance) and what the measured Table 3 reads (stage, contacts,
//! contact force, reward terms). Row 0 is the state after `reset`; row k the state after
//! control step k. Written as CSV (one row per step, one column per scalar) or JSON.

use super::env::{CaptureEnv, EndReason, Stage, StepInfo};
use super::evaluate::Controller;
use super::reward::RewardTerms;
use super::scenario::ScenarioSpec;
use crate::physics::{N_ARM, NJ};
use crate::targets::TargetKind;
use crate::{Result, SimError};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// The state after one control step (units in the field names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep {
    /// Control steps taken (0 = after reset).
    pub step: usize,
    pub time_s: f64,
    pub stage: Stage,
    /// Arm joint angles q_1…q_6.
    pub arm_q_rad: [f64; N_ARM],
    pub arm_qdot_rad_per_s: [f64; N_ARM],
    /// Finger i (1…4 → 0…3), joint 1 and 2 (first and second phalanx).
    pub finger_q_rad: [[f64; 2]; 4],
    pub finger_qdot_rad_per_s: [[f64; 2]; 4],
    /// Ω_b of the grasp centre: x, y, z (m), φ, θ, ψ (rad).
    pub ee_pose: [f64; 6],
    /// Ω_o of the target.
    pub target_pose: [f64; 6],
    /// g = (P, R).
    pub planned_pose: [f64; 6],
    /// Distance from the grasp centre to P.
    pub d_p_m: f64,
    /// Angle between the end-effector attitude and R.
    pub o_p_rad: f64,
    /// Distance from the grasp centre to the target's centre (Fig. 11b).
    pub ee_target_distance_m: f64,
    pub finger_contact: [bool; 4],
    pub palm_contact: bool,
    pub arm_contact: bool,
    pub contact_points: usize,
    pub max_contact_force_n: f64,
    /// Reward terms of the step (zero in row 0).
    pub r_t: f64,
    pub r_p: f64,
    pub r_g: f64,
    pub c_t: f64,
    pub reward: f64,
    pub hold_time_s: f64,
    /// The normalised torques applied in this step (zero in row 0).
    pub action: [f32; NJ],
}

/// One recorded episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Trajectory {
    pub scenario: String,
    pub target: TargetKind,
    /// Who acted: `scripted`, or the checkpoint's path.
    pub policy: String,
    pub seed: u64,
    pub end: Option<EndReason>,
    pub success: bool,
    /// Simulated seconds per control step.
    pub control_period_s: f64,
    pub steps: Vec<TrajectoryStep>,
}

impl TrajectoryStep {
    fn from_info(info: &StepInfo, reward: f64, action: &[f32]) -> Self {
        let q = &info.joint_positions;
        let qdot = &info.joint_velocities;
        let finger = |v: &[f64; NJ], i: usize| [v[N_ARM + 2 * i], v[N_ARM + 2 * i + 1]];
        let ee = &info.ee_pose;
        let target = &info.target_pose;
        let distance = ((ee[0] - target[0]).powi(2)
            + (ee[1] - target[1]).powi(2)
            + (ee[2] - target[2]).powi(2))
        .sqrt();
        Self {
            step: info.step,
            time_s: info.time,
            stage: info.stage,
            arm_q_rad: std::array::from_fn(|k| q[k]),
            arm_qdot_rad_per_s: std::array::from_fn(|k| qdot[k]),
            finger_q_rad: std::array::from_fn(|i| finger(q, i)),
            finger_qdot_rad_per_s: std::array::from_fn(|i| finger(qdot, i)),
            ee_pose: info.ee_pose,
            target_pose: info.target_pose,
            planned_pose: info.planned_pose,
            d_p_m: info.d_p,
            o_p_rad: info.o_p,
            ee_target_distance_m: distance,
            finger_contact: info.contacts.finger,
            palm_contact: info.contacts.palm,
            arm_contact: info.contacts.arm,
            contact_points: info.contacts.points,
            max_contact_force_n: info.contacts.max_normal_force,
            r_t: info.terms.r_t,
            r_p: info.terms.r_p,
            r_g: info.terms.r_g,
            c_t: info.terms.c_t,
            reward,
            hold_time_s: info.hold_time,
            action: std::array::from_fn(|k| action.get(k).copied().unwrap_or(0.0)),
        }
    }

    /// The state right after `reset` (no step taken, no reward).
    fn initial(env: &CaptureEnv) -> Result<Self> {
        let (Some(physics), Some(planned)) = (env.physics(), env.planned_pose()) else {
            return Err(SimError::EpisodeOver);
        };
        let ee = physics.grasp_center_pose();
        let info = StepInfo {
            step: 0,
            time: physics.time(),
            stage: Stage::Approach,
            terms: RewardTerms {
                r_t: 0.0,
                r_p: 0.0,
                r_g: 0.0,
                c_t: 0.0,
                r_c: 0.0,
                total: 0.0,
            },
            d_p: (ee.position - planned.position).norm(),
            d_c: crate::task::reward::corridor_distance(
                &ee.position,
                &planned.position,
                &(planned.rotation * nalgebra::Vector3::z()),
                &env.config().reward,
            ),
            o_p: ee.rotation.angle_to(&planned.rotation),
            contacts: physics.target_contacts(),
            approach_finger_touch: false,
            four_finger_contact: false,
            ee_pose: ee.to_xyz_euler(),
            target_pose: physics.target_pose().to_xyz_euler(),
            planned_pose: planned.to_xyz_euler(),
            joint_positions: physics.joint_positions(),
            joint_velocities: physics.joint_velocities(),
            enclose_start_error: None,
            hold_time: 0.0,
            captured_at: None,
            end: None,
        };
        Ok(Self::from_info(&info, 0.0, &[]))
    }
}

/// Runs one episode of `spec` drawn with `seed` and records every control step.
/// `on_step` sees the environment after each recorded row (row 0 included), for example to
/// render a frame of it.
pub fn record(
    env: &mut CaptureEnv,
    controller: &mut dyn Controller,
    policy: &str,
    spec: &ScenarioSpec,
    seed: u64,
    mut on_step: impl FnMut(&CaptureEnv, &TrajectoryStep) -> Result<()>,
) -> Result<Trajectory> {
    let mut observation = env.reset(seed, spec)?;
    controller.reset();
    let target = env
        .scenario()
        .map(|s| s.target)
        .ok_or(SimError::EpisodeOver)?;
    let first = TrajectoryStep::initial(env)?;
    on_step(env, &first)?;
    let mut steps = vec![first];
    loop {
        let action = controller.act(env, &observation)?;
        let result = env.step(&action)?;
        let row = TrajectoryStep::from_info(&result.info, result.reward, &action);
        on_step(env, &row)?;
        steps.push(row);
        observation = result.observation;
        if result.terminated || result.truncated {
            return Ok(Trajectory {
                scenario: spec.name.clone(),
                target,
                policy: policy.to_string(),
                seed,
                end: result.info.end,
                success: result.info.end == Some(EndReason::Success),
                control_period_s: env.config().control_period_s,
                steps,
            });
        }
    }
}

/// The CSV column names, in order.
pub fn csv_header() -> Vec<String> {
    let mut names: Vec<String> = vec!["step".into(), "time_s".into(), "stage".into()];
    names.extend((1..=N_ARM).map(|k| format!("arm_q{k}_rad")));
    names.extend((1..=N_ARM).map(|k| format!("arm_qdot{k}_rad_per_s")));
    for (what, unit) in [("q", "rad"), ("qdot", "rad_per_s")] {
        for i in 1..=4 {
            for j in 1..=2 {
                names.push(format!("finger{i}_{what}{j}_{unit}"));
            }
        }
    }
    for pose in ["ee", "target", "planned"] {
        for axis in ["x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad"] {
            names.push(format!("{pose}_{axis}"));
        }
    }
    names.extend(
        ["d_p_m", "o_p_rad", "ee_target_distance_m"]
            .iter()
            .map(|s| s.to_string()),
    );
    names.extend((1..=4).map(|i| format!("finger{i}_contact")));
    names.extend(
        [
            "palm_contact",
            "arm_contact",
            "contact_points",
            "max_contact_force_n",
            "r_t",
            "r_p",
            "r_g",
            "c_t",
            "reward",
            "hold_time_s",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    names.extend((1..=NJ).map(|k| format!("action{k}")));
    names
}

impl TrajectoryStep {
    /// The CSV fields of this row, in the order of [`csv_header`].
    pub fn csv_fields(&self) -> Vec<String> {
        let stage = match self.stage {
            Stage::Approach => "approach",
            Stage::Enclose => "enclose",
        };
        let mut fields = vec![
            self.step.to_string(),
            format!("{:.3}", self.time_s),
            stage.into(),
        ];
        let number = |v: f64| format!("{v:.6}");
        let flag = |b: bool| u8::from(b).to_string();
        fields.extend(self.arm_q_rad.iter().map(|&v| number(v)));
        fields.extend(self.arm_qdot_rad_per_s.iter().map(|&v| number(v)));
        for finger in [&self.finger_q_rad, &self.finger_qdot_rad_per_s] {
            fields.extend(finger.iter().flatten().map(|&v| number(v)));
        }
        for pose in [&self.ee_pose, &self.target_pose, &self.planned_pose] {
            fields.extend(pose.iter().map(|&v| number(v)));
        }
        fields.extend(
            [self.d_p_m, self.o_p_rad, self.ee_target_distance_m]
                .into_iter()
                .map(number),
        );
        fields.extend(self.finger_contact.iter().map(|&b| flag(b)));
        fields.push(flag(self.palm_contact));
        fields.push(flag(self.arm_contact));
        fields.push(self.contact_points.to_string());
        fields.extend(
            [
                self.max_contact_force_n,
                self.r_t,
                self.r_p,
                self.r_g,
                self.c_t,
                self.reward,
                self.hold_time_s,
            ]
            .into_iter()
            .map(number),
        );
        fields.extend(self.action.iter().map(|&a| format!("{a:.4}")));
        fields
    }
}

impl Trajectory {
    /// The whole trajectory as CSV text (a header line, then one line per row).
    pub fn to_csv(&self) -> String {
        let mut text = csv_header().join(",");
        text.push('\n');
        for row in &self.steps {
            let _ = writeln!(text, "{}", row.csv_fields().join(","));
        }
        text
    }

    /// Writes the CSV text to `path`.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_csv()).map_err(|error| SimError::Io {
            path: path.display().to_string(),
            error,
        })
    }
}
