//! The learning-curve PNG (register the font first, [`crate::plot::load_font`]): evaluation return against environment steps, one line per algorithm
//! (mean over seeds) inside a band of ± one standard deviation.

use std::path::Path;

use plotters::prelude::*;

use crate::ReportError;
use crate::learning::Curve;

/// Colours of the lines, by label: the algorithm's family (a label starts with the algorithm,
/// such as `oac-delta1-held`) picks blues for OAC, reds for SAC and greys for anything else,
/// and the k-th label of a family in the plot takes the family's k-th shade, so two variants of
/// one algorithm in one plot never share a colour.
fn colours(labels: &[&str]) -> Vec<RGBColor> {
    const OAC: [RGBColor; 3] = [
        RGBColor(31, 119, 180),
        RGBColor(23, 190, 207),
        RGBColor(148, 103, 189),
    ];
    const SAC: [RGBColor; 3] = [
        RGBColor(214, 39, 40),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
    ];
    const OTHER: [RGBColor; 3] = [
        RGBColor(90, 90, 90),
        RGBColor(150, 150, 150),
        RGBColor(40, 40, 40),
    ];
    let mut used = [0usize; 3];
    labels
        .iter()
        .map(|label| {
            let (family, shades) = if label.starts_with("oac") {
                (0, &OAC)
            } else if label.starts_with("sac") {
                (1, &SAC)
            } else {
                (2, &OTHER)
            };
            let shade = shades[used[family] % shades.len()];
            used[family] += 1;
            shade
        })
        .collect()
}

/// Draws the learning curves of `task` into `path` (800 × 500 px).
pub fn draw(path: &Path, task: &str, curves: &[Curve]) -> crate::Result<()> {
    draw_titled(
        path,
        &format!("{task}: evaluation return (mean ± std over seeds)"),
        "deterministic evaluation return",
        curves,
    )
}

/// Draws `curves` under `title` with `y_desc` on the y axis into `path` (800 × 500 px).
pub fn draw_titled(path: &Path, title: &str, y_desc: &str, curves: &[Curve]) -> crate::Result<()> {
    let points = curves.iter().flat_map(|c| c.points.iter());
    let (mut x_max, mut y_min, mut y_max) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, mean, std, _, _) in points {
        x_max = x_max.max(x);
        y_min = y_min.min(mean - std);
        y_max = y_max.max(mean + std);
    }
    if !(y_min.is_finite() && y_max.is_finite()) {
        return Ok(());
    }
    let pad = ((y_max - y_min) * 0.05).max(1e-3);
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    let plot_error = |e: String| ReportError::draw(path, e);
    root.fill(&WHITE).map_err(|e| plot_error(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (y_min - pad)..(y_max + pad))
        .map_err(|e| plot_error(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_error(e.to_string()))?;
    let labels: Vec<&str> = curves.iter().map(|c| c.algo.as_str()).collect();
    for (c, col) in curves.iter().zip(colours(&labels)) {
        let mut band: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0, p.1 + p.2)).collect();
        band.extend(c.points.iter().rev().map(|p| (p.0, p.1 - p.2)));
        chart
            .draw_series(std::iter::once(Polygon::new(band, col.mix(0.2).filled())))
            .map_err(|e| plot_error(e.to_string()))?;
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.1)),
                col.stroke_width(2),
            ))
            .map_err(|e| plot_error(e.to_string()))?
            .label(format!(
                "{} ({} seeds)",
                c.algo.to_uppercase(),
                c.seeds.len()
            ))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| plot_error(e.to_string()))?;
    root.present().map_err(|e| plot_error(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::colours;

    #[test]
    fn each_line_has_its_own_colour_within_its_algorithms_family() {
        let c = colours(&["oac", "oac-delta1", "sac", "sac-held", "random"]);
        assert_eq!(c[0], colours(&["oac-delta1-held"])[0], "OAC's first shade");
        assert_eq!(c[2], colours(&["sac-held"])[0], "SAC's first shade");
        for i in 0..c.len() {
            for j in i + 1..c.len() {
                assert_ne!(c[i], c[j], "lines {i} and {j}");
            }
        }
    }
}
