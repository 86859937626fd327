//! The paper's Figs. 9–13 and 15–18 as panels of recorded trajectories.

use crate::plot::{Figure, Panel, Series};
use capture_sim::task::trajectory::{Trajectory, TrajectoryStep};
use plotters::prelude::SeriesLabelPosition;

const TIME: &str = "time (s)";

fn line(
    label: impl Into<String>,
    colour: usize,
    t: &Trajectory,
    y: impl Fn(&TrajectoryStep) -> f64,
) -> Series {
    Series {
        label: label.into(),
        points: t.steps.iter().map(|s| (s.time_s, y(s))).collect(),
        colour,
        ..Series::default()
    }
}

fn reference(label: &str, t: &Trajectory, value: f64) -> Series {
    let end = t.steps.last().map_or(0.0, |s| s.time_s);
    Series {
        label: label.into(),
        points: vec![(0.0, value), (end, value)],
        colour: 7,
        reference: true,
        ..Series::default()
    }
}

fn figure(title: String, panels: Vec<Panel>, columns: usize) -> Figure {
    Figure {
        title,
        panels,
        columns,
        panel_size: (640, 400),
    }
}

/// Fig. 9: arm joint angles.
pub fn arm_angles(t: &Trajectory, who: &str) -> Figure {
    let series = (0..6)
        .map(|k| line(format!("joint {}", k + 1), k, t, |s| s.arm_q_rad[k]))
        .collect();
    figure(
        format!("Fig. 9: arm joint angles, {} ({who})", t.scenario),
        vec![Panel {
            title: String::new(),
            x_desc: TIME.into(),
            y_desc: "joint angle (rad)".into(),
            series,
            legend: Some(SeriesLabelPosition::UpperLeft),
        }],
        1,
    )
}

/// Fig. 10: arm joint angular velocities, with the paper's 0.15 rad/s bound.
pub fn arm_speeds(t: &Trajectory, who: &str) -> Figure {
    let mut series: Vec<Series> = (0..6)
        .map(|k| {
            line(format!("joint {}", k + 1), k, t, |s| {
                s.arm_qdot_rad_per_s[k]
            })
        })
        .collect();
    series.push(reference("±0.15 rad/s (paper)", t, 0.15));
    series.push(reference("", t, -0.15));
    figure(
        format!(
            "Fig. 10: arm joint angular velocities, {} ({who})",
            t.scenario
        ),
        vec![Panel {
            title: String::new(),
            x_desc: TIME.into(),
            y_desc: "angular velocity (rad/s)".into(),
            series,
            legend: None,
        }],
        1,
    )
}

/// Fig. 11: (a) end-effector and target positions, (b) their distance.
pub fn positions(t: &Trajectory, who: &str) -> Figure {
    let axes = ["x", "y", "z"];
    let mut a = Vec::new();
    for (k, axis) in axes.iter().enumerate() {
        a.push(line(format!("grasp centre {axis}"), k, t, |s| s.ee_pose[k]));
        let mut target = line(format!("target {axis}"), k, t, |s| s.target_pose[k]);
        target.reference = true;
        a.push(target);
    }
    let b = vec![
        line("grasp centre – target centre", 0, t, |s| {
            s.ee_target_distance_m
        }),
        line("d_p: grasp centre – planned point P", 1, t, |s| s.d_p_m),
    ];
    figure(
        format!("Fig. 11: end-effector and target, {} ({who})", t.scenario),
        vec![
            Panel {
                title: "(a) positions".into(),
                x_desc: TIME.into(),
                y_desc: "position (m)".into(),
                series: a,
                legend: Some(SeriesLabelPosition::MiddleRight),
            },
            Panel {
                title: "(b) distance".into(),
                x_desc: TIME.into(),
                y_desc: "distance (m)".into(),
                series: b,
                legend: None,
            },
        ],
        2,
    )
}

fn fingers(
    t: &Trajectory,
    title: String,
    y_desc: &str,
    value: impl Fn(&TrajectoryStep, usize, usize) -> f64,
) -> Figure {
    let panels = (0..4)
        .map(|i| Panel {
            title: format!("({}) finger {}", ['a', 'b', 'c', 'd'][i], i + 1),
            x_desc: TIME.into(),
            y_desc: y_desc.into(),
            series: (0..2)
                .map(|j| line(format!("joint {}", j + 1), j, t, |s| value(s, i, j)))
                .collect(),
            legend: Some(SeriesLabelPosition::UpperLeft),
        })
        .collect();
    figure(title, panels, 2)
}

/// Fig. 12: finger joint angles.
pub fn finger_angles(t: &Trajectory, who: &str) -> Figure {
    fingers(
        t,
        format!("Fig. 12: finger joint angles, {} ({who})", t.scenario),
        "joint angle (rad)",
        |s, i, j| s.finger_q_rad[i][j],
    )
}

/// Fig. 13: finger joint angular velocities.
pub fn finger_speeds(t: &Trajectory, who: &str) -> Figure {
    fingers(
        t,
        format!(
            "Fig. 13: finger joint angular velocities, {} ({who})",
            t.scenario
        ),
        "angular velocity (rad/s)",
        |s, i, j| s.finger_qdot_rad_per_s[i][j],
    )
}

/// The approach of one capture: d_p, o_p and the share of fingers touching.
fn approach_panel(t: &Trajectory, title: String) -> Panel {
    Panel {
        title,
        x_desc: TIME.into(),
        y_desc: "m, rad, share".into(),
        series: vec![
            line("d_p (m)", 0, t, |s| s.d_p_m),
            line("o_p (rad)", 1, t, |s| s.o_p_rad),
            line("fingers touching / 4", 2, t, |s| {
                s.finger_contact.iter().filter(|&&c| c).count() as f64 / 4.0
            }),
        ],
        legend: None,
    }
}

/// Fig. 15: the multi-angle captures, one panel per trajectory.
pub fn multi_angle(trajectories: &[&Trajectory], who: &str) -> Figure {
    let panels = trajectories
        .iter()
        .map(|t| approach_panel(t, format!("{}: {}", t.scenario, outcome(t))))
        .collect();
    figure(
        format!("Fig. 15: multi-angle captures ({who})"),
        panels,
        trajectories.len().clamp(1, 3),
    )
}

/// Figs. 16–18: one target's capture: the approach and the closing of the second phalanges.
pub fn target_capture(t: &Trajectory, number: usize, who: &str) -> Figure {
    let closing = Panel {
        title: "finger joint 2 angles (closing)".into(),
        x_desc: TIME.into(),
        y_desc: "joint angle (rad)".into(),
        series: (0..4)
            .map(|i| line(format!("finger {}", i + 1), i, t, |s| s.finger_q_rad[i][1]))
            .collect(),
        legend: Some(SeriesLabelPosition::UpperLeft),
    };
    figure(
        format!("Fig. {number}: capture of the {} target ({who})", t.target),
        vec![
            approach_panel(t, format!("approach: {}", outcome(t))),
            closing,
        ],
        2,
    )
}

/// `captured at 23.4 s` or the reason the episode ended.
pub fn outcome(t: &Trajectory) -> String {
    let end = t.steps.last().map_or(0.0, |s| s.time_s);
    match t.end {
        Some(capture_sim::task::EndReason::Success) => format!("captured at {end:.1} s"),
        Some(reason) => format!("{reason:?} at {end:.1} s"),
        None => format!("unfinished at {end:.1} s"),
    }
}
