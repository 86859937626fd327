//! The paper's figures from one report's material: Fig. 8 from the training curves, Figs.
//! 9–13 from the `fig11` recording, Fig. 15 from `a1`–`a3` and Figs. 16–18 from `plate`, `rod`
//! and `irregular`, each written as PNG and SVG where its material is present.

use std::path::{Path, PathBuf};

use capture_sim::task::trajectory::Trajectory;

use crate::curves::{self, AlgoCurve};
use crate::{Result, figures, plot};

/// Writes every figure whose material is among `curves` and `recordings` into `out`, and
/// returns each figure's stem (`fig08`, …) with the files written. `who` names the policy
/// recorded in the titles.
pub fn write_paper_figures(
    curves: &[AlgoCurve],
    recordings: &[&Trajectory],
    who: &str,
    out: &Path,
) -> Result<Vec<(String, Vec<PathBuf>)>> {
    let mut written = Vec::new();
    if !curves.is_empty() {
        let figure = plot::Figure {
            title: "Fig. 8: training process".into(),
            panels: vec![curves::panel(curves)],
            columns: 1,
            panel_size: (800, 480),
        };
        written.push(("fig08".into(), plot::save(&figure, out, "fig08")?));
    }
    let by_name = |name: &str| recordings.iter().copied().find(|t| t.scenario == name);
    if let Some(t) = by_name("fig11") {
        for (name, figure) in [
            ("fig09", figures::arm_angles(t, who)),
            ("fig10", figures::arm_speeds(t, who)),
            ("fig11", figures::positions(t, who)),
            ("fig12", figures::finger_angles(t, who)),
            ("fig13", figures::finger_speeds(t, who)),
        ] {
            written.push((name.into(), plot::save(&figure, out, name)?));
        }
    }
    let angles: Vec<&Trajectory> = ["a1", "a2", "a3"].into_iter().filter_map(by_name).collect();
    if !angles.is_empty() {
        let figure = figures::multi_angle(&angles, who);
        written.push(("fig15".into(), plot::save(&figure, out, "fig15")?));
    }
    for (number, name) in [(16, "plate"), (17, "rod"), (18, "irregular")] {
        if let Some(t) = by_name(name) {
            let stem = format!("fig{number}");
            let figure = figures::target_capture(t, number, who);
            written.push((stem.clone(), plot::save(&figure, out, &stem)?));
        }
    }
    Ok(written)
}
