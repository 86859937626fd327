//! The text table of `capture planner eval`: one row per planner and target type, and one
//! for all targets, with the position and orientation errors' mean, median, p95 and max and
//! the share of grasps inverse kinematics reaches.

use std::fmt::Write;

use crate::eval::PlannerReport;

/// The table of `reports`, header first, one line per row.
pub fn text_table(reports: &[PlannerReport]) -> String {
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        out,
        "{:<9} {:<10} {:>6} {:>8} {:>8} {:>8} {:>8}   {:>7} {:>7} {:>7} {:>7}  {:>6}",
        "planner",
        "target",
        "n",
        "mean mm",
        "med mm",
        "p95 mm",
        "max mm",
        "mean °",
        "med °",
        "p95 °",
        "max °",
        "reach"
    );
    for planner in reports {
        let rows = planner
            .per_target
            .iter()
            .map(|t| (t.target.name(), &t.score))
            .chain(std::iter::once(("all", &planner.overall)));
        for (target, s) in rows {
            let _ = writeln!(
                out,
                "{:<9} {:<10} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>8.2}   {:>7.3} {:>7.3} {:>7.3} {:>7.3}  {:>6}",
                planner.planner,
                target,
                s.samples,
                s.mean_position_error_mm,
                s.median_position_error_mm,
                s.p95_position_error_mm,
                s.max_position_error_mm,
                s.mean_orientation_error_deg,
                s.median_orientation_error_deg,
                s.p95_orientation_error_deg,
                s.max_orientation_error_deg,
                s.reachable_share
                    .map(|r| format!("{:.1}%", 100.0 * r))
                    .unwrap_or_else(|| "-".into())
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{Score, TargetScore};
    use capture_sim::targets::TargetKind;

    #[test]
    fn one_row_per_target_and_one_for_all_with_the_reach_share_or_a_dash() {
        let score = |samples, reach| Score {
            samples,
            mean_position_error_mm: 1.5,
            median_position_error_mm: 1.25,
            p95_position_error_mm: 3.0,
            max_position_error_mm: 4.0,
            mean_orientation_error_deg: 0.5,
            median_orientation_error_deg: 0.25,
            p95_orientation_error_deg: 1.0,
            max_orientation_error_deg: 2.0,
            reachable_share: reach,
        };
        let report = PlannerReport {
            planner: "network".into(),
            overall: score(30, Some(0.875)),
            per_target: vec![
                TargetScore {
                    target: TargetKind::Plate,
                    score: score(10, None),
                },
                TargetScore {
                    target: TargetKind::Rod,
                    score: score(20, Some(1.0)),
                },
            ],
        };
        let table = text_table(&[report]);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4, "{table}");
        assert!(lines[0].starts_with("planner   target"), "{table}");
        let fields = |line: &str| {
            line.split_whitespace()
                .map(str::to_owned)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            fields(lines[1]),
            [
                "network", "plate", "10", "1.50", "1.25", "3.00", "4.00", "0.500", "0.250",
                "1.000", "2.000", "-"
            ]
        );
        assert_eq!(fields(lines[2]).last().map(String::as_str), Some("100.0%"));
        assert_eq!(fields(lines[3])[1..3], ["all", "30"]);
        assert_eq!(fields(lines[3]).last().map(String::as_str), Some("87.5%"));
    }
}
