//! The evaluation table of issue 8, as terminal text and as Markdown: per scenario and target
//! type, success with its Wilson 95 % interval, pose error when enclosing starts, the largest
//! arm joint speed (over the episode and during the approach), peak contact force and time to capture.

use capture_sim::task::distribution::Distribution;
use capture_sim::task::evaluate::{AFTER_CAPTURE_S, EvaluationReport, SuiteReport, TargetSummary};
use std::fmt::Write as _;

/// `median (p95)` of a distribution, or `-` when there were no values.
fn median_p95(d: Option<&Distribution>, digits: usize) -> String {
    d.map_or("-".into(), |d| {
        format!("{:.digits$} ({:.digits$})", d.median, d.p95)
    })
}

/// The row label: the target type, and the scenario where it is not `random-<target>`.
pub fn row_label(row: &TargetSummary) -> String {
    if row.scenario == format!("random-{}", row.target) || row.scenario.is_empty() {
        row.target.name().to_string()
    } else if row.scenario == "random" {
        format!("random ({})", row.target)
    } else {
        format!("{} ({})", row.scenario, row.target)
    }
}

/// The success cell: `57.0 % (47.2–66.3)`.
pub fn success_cell(row: &TargetSummary) -> String {
    format!(
        "{:.1} % ({:.1}–{:.1})",
        100.0 * row.success_rate,
        100.0 * row.success_wilson95_low,
        100.0 * row.success_wilson95_high
    )
}

/// The cells of one row, after the label.
fn cells(row: &TargetSummary) -> [String; 8] {
    [
        format!("{}/{}", row.successes, row.episodes),
        success_cell(row),
        median_p95(row.position_error_mm.as_ref(), 1),
        median_p95(row.orientation_error_deg.as_ref(), 2),
        format!("{:.3}", row.max_arm_joint_speed_rad_per_s.max),
        row.max_arm_joint_speed_approach_rad_per_s
            .as_ref()
            .map_or("-".into(), |d| format!("{:.3}", d.max)),
        median_p95(Some(&row.peak_contact_force_n), 1),
        median_p95(row.time_to_capture_s.as_ref(), 1),
    ]
}

const HEADERS: [&str; 9] = [
    "target",
    "captured",
    "success (Wilson 95 %)",
    "position error mm, median (p95)",
    "orientation error deg, median (p95)",
    "max arm joint speed rad/s",
    "during the approach",
    "peak contact force N, median (p95)",
    "time to capture s, median (p95)",
];

/// The table for a terminal.
pub fn text(report: &EvaluationReport) -> String {
    let mut rows = vec![HEADERS.map(String::from).to_vec()];
    for row in &report.targets {
        let mut line = vec![row_label(row)];
        line.extend(cells(row));
        rows.push(line);
    }
    let widths: Vec<usize> = (0..HEADERS.len())
        .map(|k| rows.iter().map(|r| r[k].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in rows {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(cell, &width)| format!("{cell:<width$}"))
            .collect();
        let _ = writeln!(out, "{}", line.join("  ").trim_end());
    }
    out
}

/// The table as Markdown.
pub fn markdown(report: &EvaluationReport) -> String {
    let mut out = format!("| {} |\n|", HEADERS.join(" | "));
    out += &"---|".repeat(HEADERS.len());
    out.push('\n');
    for row in &report.targets {
        let _ = writeln!(out, "| {} | {} |", row_label(row), cells(row).join(" | "));
    }
    out
}

/// Success per target type side by side for several evaluations (`(label, report)`), as
/// Markdown: one column per evaluation.
pub fn comparison_markdown(evaluations: &[(String, EvaluationReport)]) -> String {
    let mut labels: Vec<String> = Vec::new();
    for (_, report) in evaluations {
        for row in &report.targets {
            let label = row_label(row);
            if !labels.contains(&label) {
                labels.push(label);
            }
        }
    }
    let mut out = String::from("| target |");
    for (name, _) in evaluations {
        let _ = write!(
            out,
            " {name}: success (Wilson 95 %) | {name}: time to capture s |"
        );
    }
    out += "\n|---|";
    out += &"---|---|".repeat(evaluations.len());
    out.push('\n');
    for label in labels {
        let _ = write!(out, "| {label} |");
        for (_, report) in evaluations {
            match report.targets.iter().find(|r| row_label(r) == label) {
                Some(row) => {
                    let _ = write!(
                        out,
                        " {} | {} |",
                        success_cell(row),
                        median_p95(row.time_to_capture_s.as_ref(), 1)
                    );
                }
                None => out += " - | - |",
            }
        }
        out.push('\n');
    }
    out
}

/// The hold after capture of one suite level: per target, the captures still held
/// `AFTER_CAPTURE_S` later and the target's spin relative to the palm then.
fn hold_cells(row: &TargetSummary) -> [String; 2] {
    [
        row.held_after_capture
            .map_or("-".into(), |[held, measured]| format!("{held}/{measured}")),
        median_p95(row.relative_spin_after_capture_deg_per_s.as_ref(), 2),
    ]
}

/// The non-cooperative suite for a terminal: one table per level, each followed by the hold
/// after capture.
pub fn suite_text(report: &SuiteReport) -> String {
    let mut out = String::new();
    for level in &report.levels {
        let (captured, episodes) = level.report.overall();
        let _ = writeln!(out, "\n== {}: {captured}/{episodes} captured", level.level);
        out += &text(&level.report);
        let _ = writeln!(
            out,
            "held {AFTER_CAPTURE_S} s after capture (of the captures that ran on that long or were lost sooner), and the target's spin in the hand then, deg/s median (p95):"
        );
        for row in &level.report.targets {
            let [held, spin] = hold_cells(row);
            let _ = writeln!(out, "  {:<10} held {held:<8} spin {spin}", row_label(row));
        }
    }
    out
}

/// The suite as Markdown: success per level and target type, then the hold after capture.
pub fn suite_markdown(report: &SuiteReport) -> String {
    let mut out = String::from(
        "| level | target | captured | success (Wilson 95 %) | peak contact force N, median (p95) | held 5 s after capture | spin in the hand then, deg/s median (p95) |\n|---|---|---|---|---|---|---|\n",
    );
    for level in &report.levels {
        for row in &level.report.targets {
            let [held, spin] = hold_cells(row);
            let _ = writeln!(
                out,
                "| {} | {} | {}/{} | {} | {} | {held} | {spin} |",
                level.level,
                row_label(row),
                row.successes,
                row.episodes,
                success_cell(row),
                median_p95(Some(&row.peak_contact_force_n), 1),
            );
        }
    }
    out
}
