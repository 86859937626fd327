//! The results page (Markdown): every figure embedded, every number next to the command that
//! produced it. Links are relative to the page's own directory.

use crate::curves::AlgoCurve;
use crate::table as evaluation_table;
use capture_sim::task::evaluate::{EvaluationReport, SuiteReport};
use capture_sim::task::strategy::CaptureStrategy;
use capture_sim::task::trajectory::Trajectory;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One recorded scenario and what was made of it.
#[derive(Debug)]
pub struct Recording {
    pub trajectory: Trajectory,
    pub strategy: CaptureStrategy,
    pub csv: PathBuf,
    /// Filmstrip, GIF and the filmstrip's times, when rendered.
    pub pictures: Option<(PathBuf, PathBuf, Vec<f64>)>,
}

/// Everything the page shows.
#[derive(Debug)]
pub struct Report {
    pub command: String,
    pub run_dir: PathBuf,
    pub policy_label: String,
    pub scripted: bool,
    /// Why the scripted baseline stands in, when it does without being asked for.
    pub fallback_reason: Option<String>,
    pub curves: Vec<AlgoCurve>,
    pub evaluations: Vec<(String, PathBuf, EvaluationReport)>,
    pub suites: Vec<(String, PathBuf, SuiteReport)>,
    pub recordings: Vec<Recording>,
    /// Figure files by figure name (`fig09`, …).
    pub figures: Vec<(String, Vec<PathBuf>)>,
    /// Why there are no pictures, when there are none.
    pub render_skipped: Option<String>,
    /// Why there are no plots, when there are none.
    pub plots_skipped: Option<String>,
}

/// `path` as a link from a page in `page_dir`.
fn link(path: &Path, page_dir: &Path) -> String {
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    pathdiff::diff_paths(absolute(path), absolute(page_dir))
        .unwrap_or_else(|| path.to_path_buf())
        .to_string_lossy()
        .replace('\\', "/")
}

fn opt(value: Option<f64>, digits: usize) -> String {
    value.map_or("–".into(), |v| format!("{v:.digits$}"))
}

fn images(out: &mut String, files: &[PathBuf], page_dir: &Path, alt: &str) {
    let png = files
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "png"));
    let svg = files
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "svg"));
    if let Some(png) = png {
        let _ = write!(out, "![{alt}]({})", link(png, page_dir));
        if let Some(svg) = svg {
            let _ = write!(out, " ([SVG]({}))", link(svg, page_dir));
        }
        out.push_str("\n\n");
    }
}

fn figure(report: &Report, out: &mut String, name: &str, page_dir: &Path, alt: &str) {
    if let Some((_, files)) = report.figures.iter().find(|(n, _)| n == name) {
        images(out, files, page_dir, alt);
    }
}

fn pictures(out: &mut String, recording: &Recording, page_dir: &Path) {
    if let Some((filmstrip, gif, times)) = &recording.pictures {
        let times: Vec<String> = times.iter().map(|t| format!("{t:.1}")).collect();
        let _ = writeln!(
            out,
            "![{} filmstrip]({})\n\nFrames at t = {} s; [animation (GIF)]({}).\n",
            recording.trajectory.scenario,
            link(filmstrip, page_dir),
            times.join(", "),
            link(gif, page_dir)
        );
    }
}

fn facts(out: &mut String, r: &Recording) {
    let s = &r.strategy;
    let enclose = match (
        s.approach_time_s,
        s.switch_position_error_mm,
        s.switch_orientation_error_deg,
    ) {
        (Some(t), Some(d), Some(o)) => {
            format!("enclosing began at {t:.1} s with d_p = {d:.1} mm, o_p = {o:.2}°")
        }
        _ => "the hand never reached the enclose stage".into(),
    };
    let _ = writeln!(
        out,
        "`{}` ({}): {}; {enclose}; largest arm joint speed {:.3} rad/s; peak contact force \
         {:.1} N.\n",
        s.scenario,
        s.target,
        crate::figures::outcome(&r.trajectory),
        s.max_arm_joint_speed_rad_per_s,
        s.peak_contact_force_n
    );
}

fn table3(out: &mut String, report: &Report) {
    out.push_str(
        "| scenario | target | outcome | approach time s | d_p at switch mm | o_p at switch deg | \
         max arm joint speed rad/s | finger contact order | first-to-last finger contact s | \
         all four touching after s | contact points at end | drift in hand after grasp mm / deg | \
         target moved mm | peak contact force N |\n|",
    );
    out.push_str(&"---|".repeat(14));
    out.push('\n');
    for r in &report.recordings {
        let s = &r.strategy;
        let order: Vec<String> = s
            .finger_contact_order
            .iter()
            .map(|i| i.to_string())
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {:.3} | {} | {} | {} | {} | {} / {} | {:.0} | {:.1} |",
            s.scenario,
            s.target,
            crate::figures::outcome(&r.trajectory),
            opt(s.approach_time_s, 1),
            opt(s.switch_position_error_mm, 1),
            opt(s.switch_orientation_error_deg, 2),
            s.max_arm_joint_speed_rad_per_s,
            if order.is_empty() {
                "–".into()
            } else {
                order.join(" → ")
            },
            opt(s.finger_contact_spread_s, 2),
            opt(s.all_fingers_after_s, 2),
            s.final_contact_points,
            opt(s.drift_in_hand_mm, 1),
            opt(s.drift_in_hand_deg, 2),
            s.target_displacement_mm,
            s.peak_contact_force_n
        );
    }
    out.push('\n');
}

/// The page's text for `report`, to be written at `page`.
pub fn markdown(report: &Report, page: &Path) -> String {
    let page_dir = page.parent().unwrap_or(Path::new("."));
    let command = &report.command;
    let who = if report.scripted {
        "the **scripted baseline**".to_string()
    } else {
        format!("the policy `{}`", report.policy_label)
    };
    let mut out = format!(
        "# Results\n\nGenerated by `capture report`; do not edit by hand. Every figure, table and \
         number below comes from\n\n```bash\n{command}\n```\n\nexcept the evaluation tables, \
         which name their own `capture evaluate` commands. The recorded episodes show {who}.\n\n"
    );
    if report.scripted {
        out.push_str(
            "> **Scripted baseline, not a learned policy.** The trajectories, Table 3 and the \
             pictures on this page come from the classical controller of \
             `sim/src/task/scripted.rs` (resolved-rate motion and computed torque), not from \
             reinforcement learning.",
        );
        if let Some(reason) = &report.fallback_reason {
            let _ = write!(out, " It stands in because {reason}.");
        }
        out.push_str("\n\n");
    }

    out.push_str("## Evaluation on held-out poses\n\n");
    if report.evaluations.is_empty() {
        let _ = writeln!(
            out,
            "No evaluations were given (`--evaluation LABEL=FILE`, or \
             `{}/evaluations/<label>/evaluation.json`). Make one with `capture evaluate \
             --checkpoint FILE --scenarios all --episodes 100 --seed 1 --out DIR`.\n",
            report.run_dir.display()
        );
    }
    for (label, path, evaluation) in &report.evaluations {
        let _ = writeln!(
            out,
            "### {label}\n\n`{}`, held-out seed {}, {} episodes per scenario ([evaluation.json]({})); \
             produced by\n\n```bash\n{}\n```\n\n{}",
            evaluation.policy,
            evaluation.seed,
            evaluation.episodes_per_scenario,
            link(path, page_dir),
            evaluation
                .command
                .as_deref()
                .unwrap_or("(the file records no command)"),
            evaluation_table::markdown(evaluation)
        );
        out.push_str(
            "Position and orientation errors are those of the grasp centre against g when \
             enclosing began (episodes that got there); time to capture is over the captures.\n\n",
        );
    }
    if report.evaluations.len() > 1 {
        let pairs: Vec<(String, capture_sim::task::evaluate::EvaluationReport)> = report
            .evaluations
            .iter()
            .map(|(l, _, e)| (l.clone(), e.clone()))
            .collect();
        let _ = writeln!(
            out,
            "### Side by side\n\n{}",
            evaluation_table::comparison_markdown(&pairs)
        );
    }

    if !report.suites.is_empty() {
        out.push_str(
            "## Non-cooperative targets\n\nThe same held-out draws at each perturbation level \
             (`sim/src/task/perturbation.rs`); every episode runs on 5 s past its capture, and \
             the hold is measured then.\n\n",
        );
    }
    for (label, path, suite) in &report.suites {
        let _ = writeln!(
            out,
            "### {label}\n\n`{}`, held-out seed {}, {} episodes per scenario and level \
             ([suite.json]({})); produced by\n\n```bash\n{}\n```\n\n{}",
            suite.policy,
            suite.seed,
            suite.episodes_per_scenario,
            link(path, page_dir),
            suite
                .command
                .as_deref()
                .unwrap_or("(the file records no command)"),
            evaluation_table::suite_markdown(suite)
        );
    }

    out.push_str("## Fig. 8: training process\n\n");
    if report.curves.is_empty() {
        let _ = writeln!(
            out,
            "`{}` holds no training metrics (`metrics.jsonl`, directly or in `<algo>/<seed>/`).\n",
            report.run_dir.display()
        );
    } else {
        figure(report, &mut out, "fig08", page_dir, "Fig. 8");
        for curve in &report.curves {
            if let Some(&(steps, mean, std)) = curve.points.last() {
                let runs: Vec<String> = curve
                    .runs
                    .iter()
                    .map(|r| format!("`{}`", r.display()))
                    .collect();
                let _ = writeln!(
                    out,
                    "- {}: {} {mean:.2} ± {std:.2} (mean ± std over {} runs) at {steps:.0} \
                     environment steps; runs {}",
                    curve.algo.to_uppercase(),
                    curve.metric,
                    curve.runs.len(),
                    runs.join(", ")
                );
            }
        }
        out.push('\n');
    }
    if let Some(why) = &report.plots_skipped {
        let _ = writeln!(out, "> {why}\n");
    }

    let by_name = |name: &str| {
        report
            .recordings
            .iter()
            .find(|r| r.trajectory.scenario == name)
    };
    if let Some(r) = by_name("fig11") {
        out.push_str("## Figs. 9–13: one capture of the `fig11` scenario\n\n");
        facts(&mut out, r);
        for (name, alt) in [
            ("fig09", "Fig. 9"),
            ("fig10", "Fig. 10"),
            ("fig11", "Fig. 11"),
            ("fig12", "Fig. 12"),
            ("fig13", "Fig. 13"),
        ] {
            figure(report, &mut out, name, page_dir, alt);
        }
        out.push_str("## Fig. 14: pictures of the capture\n\n");
        match (&r.pictures, &report.render_skipped) {
            (Some(_), _) => pictures(&mut out, r, page_dir),
            (None, Some(why)) => {
                let _ = writeln!(out, "No pictures: {why}.\n");
            }
            (None, None) => out.push_str("No pictures.\n\n"),
        }
    }
    let sections = [
        (
            "fig15",
            "Fig. 15: multi-angle captures",
            &["a1", "a2", "a3"][..],
        ),
        ("fig16", "Fig. 16: the plate target", &["plate"][..]),
        ("fig17", "Fig. 17: the rod target", &["rod"][..]),
        ("fig18", "Fig. 18: the irregular target", &["irregular"][..]),
    ];
    for (name, title, scenarios) in sections {
        let present: Vec<&Recording> = scenarios.iter().filter_map(|s| by_name(s)).collect();
        if present.is_empty() {
            continue;
        }
        let _ = writeln!(out, "## {title}\n");
        figure(report, &mut out, name, page_dir, title);
        for r in present {
            facts(&mut out, r);
            pictures(&mut out, r, page_dir);
        }
    }

    if !report.recordings.is_empty() {
        out.push_str(
            "## Table 3, measured\n\nThe paper's Table 3 describes each target's approach, \
             enclosing and grasp stability in words; here they are measured on the recorded \
             episodes above. Finger contact times count from the switch to the enclose stage; \
             drift is the target's motion in the hand's frame from the first moment all four \
             fingers touched to the end of the episode.\n\n",
        );
        table3(&mut out, report);
        out.push_str("## Data\n\n");
        for r in &report.recordings {
            let _ = writeln!(
                out,
                "- `{}`: [trajectory CSV]({}) ({} control steps)",
                r.trajectory.scenario,
                link(&r.csv, page_dir),
                r.trajectory.steps.len().saturating_sub(1)
            );
        }
        out.push_str("- `table3.json` and `curves.json` beside the figures hold the numbers of the tables and of Fig. 8.\n");
    }
    out
}
