//! Figures of line plots in panels, drawn once for PNG and once for SVG by the same code.
//! Text uses DejaVu Sans (registered once); without that font no figure is drawn and the
//! caller says why.

use crate::ReportError;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The font the figures' text uses.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers `path` as the plots' sans-serif font (read once; kept for the process's life).
pub fn load_font(path: &Path) -> crate::Result<()> {
    let bytes = std::fs::read(path).map_err(|e| ReportError::Font {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| ReportError::Font {
        path: path.display().to_string(),
        message: "not a usable TrueType font".into(),
    })
}

/// Registers [`FONT`] once; whether figures can carry text.
pub fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| match load_font(Path::new(FONT)) {
        Ok(()) => true,
        Err(error) => {
            tracing::warn!("figures need a font: {error}");
            false
        }
    })
}

/// One line, optionally inside a band (x, low, high).
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub band: Vec<(f64, f64, f64)>,
    /// Index into the palette.
    pub colour: usize,
    /// A reference line (thin, grey-ish) rather than data.
    pub reference: bool,
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Where the legend goes (default: upper right).
    pub legend: Option<SeriesLabelPosition>,
}

/// Panels in a grid under one title.
#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub panels: Vec<Panel>,
    pub columns: usize,
    /// Size of one panel, px.
    pub panel_size: (u32, u32),
}

/// Tableau's ten colours.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return None;
    }
    let pad = ((hi - lo) * 0.05).max(1e-3 * hi.abs().max(1.0));
    Some((lo - pad, hi + pad))
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), String> {
    let error = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let xs = panel.series.iter().flat_map(|s| {
        s.points
            .iter()
            .map(|p| p.0)
            .chain(s.band.iter().map(|b| b.0))
    });
    let ys = panel.series.iter().flat_map(|s| {
        s.points
            .iter()
            .map(|p| p.1)
            .chain(s.band.iter().flat_map(|b| [b.1, b.2]))
    });
    let (Some((x0, x1)), Some((y0, y1))) = (range(xs), range(ys)) else {
        return Ok(());
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(error)?;
    let wide = x1 - x0 > 100.0;
    let x_label = |x: &f64| {
        if wide {
            format!("{x:.0}")
        } else {
            format!("{x:.1}")
        }
    };
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .x_label_formatter(&x_label)
        .x_desc(panel.x_desc.as_str())
        .y_desc(panel.y_desc.as_str())
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(error)?;
    let mut labelled = false;
    for series in &panel.series {
        let colour = PALETTE[series.colour % PALETTE.len()];
        if !series.band.is_empty() {
            let mut outline: Vec<(f64, f64)> = series.band.iter().map(|b| (b.0, b.2)).collect();
            outline.extend(series.band.iter().rev().map(|b| (b.0, b.1)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.2).filled(),
                )))
                .map_err(error)?;
        }
        let style = if series.reference {
            colour.mix(0.6).stroke_width(1)
        } else {
            colour.stroke_width(2)
        };
        let drawn = chart
            .draw_series(LineSeries::new(series.points.iter().copied(), style))
            .map_err(error)?;
        if !series.label.is_empty() {
            labelled = true;
            drawn
                .label(series.label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], style));
        }
    }
    if labelled {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .position(
                panel
                    .legend
                    .clone()
                    .unwrap_or(SeriesLabelPosition::UpperRight),
            )
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(error)?;
    }
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    figure: &Figure,
) -> Result<(), String> {
    let error = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(error)?;
    let root = root
        .titled(&figure.title, ("sans-serif", 22))
        .map_err(error)?;
    let columns = figure.columns.max(1);
    let rows = figure.panels.len().div_ceil(columns).max(1);
    let areas = root.split_evenly((rows, columns));
    for (panel, area) in figure.panels.iter().zip(&areas) {
        draw_panel(area, panel)?;
    }
    root.present().map_err(error)?;
    Ok(())
}

/// Writes `dir/stem.png` and `dir/stem.svg`; returns their paths (none without the font).
pub fn save(figure: &Figure, dir: &Path, stem: &str) -> crate::Result<Vec<PathBuf>> {
    if !font_ready() {
        return Ok(Vec::new());
    }
    let columns = figure.columns.max(1) as u32;
    let rows = figure.panels.len().div_ceil(columns as usize).max(1) as u32;
    let size = (
        columns * figure.panel_size.0,
        rows * figure.panel_size.1 + 40,
    );
    let png = dir.join(format!("{stem}.png"));
    draw_figure(BitMapBackend::new(&png, size).into_drawing_area(), figure)
        .map_err(|e| ReportError::draw(&png, e))?;
    let svg = dir.join(format!("{stem}.svg"));
    draw_figure(SVGBackend::new(&svg, size).into_drawing_area(), figure)
        .map_err(|e| ReportError::draw(&svg, e))?;
    Ok(vec![png, svg])
}
