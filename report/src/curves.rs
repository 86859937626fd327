//! Fig. 8 from a run directory: return against environment steps, mean ± standard deviation
//! over seeds, one line per algorithm (OAC next to SAC).
//!
//! Layouts read (every `metrics.jsonl` at most two levels below RUN_DIR):
//! - `RUN_DIR/metrics.jsonl`: one `capture train` run;
//! - `RUN_DIR/<algo>/metrics.jsonl`: one run per algorithm;
//! - `RUN_DIR/<algo>/<seed>/metrics.jsonl`: several seeds per algorithm (what
//!   `capture experiment learn` writes, and how to lay out `capture train --out` runs).
//!
//! The algorithm is `sac` when the run's `config.json` says `"sac": true` (or its β_UB and δ
//! are 0), `oac` when it says otherwise, else the directory name. The y value is
//! `train_return` (`capture train`: mean return of the episodes finished in each 5 s record)
//! or, for files without it, `eval_return` of the `"kind": "eval"` records. `train_return` is
//! a mean over the few episodes that ended in 5 s, so each run's series is first smoothed by a
//! trailing moving average over [`SMOOTHING_SHARE`] of its steps; evaluations are not.

use crate::ReportError;
use crate::learning::mean_std;
use crate::plot::{self, Panel};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One run's curve.
#[derive(Debug, Clone)]
pub struct RunCurve {
    pub algo: String,
    pub run: PathBuf,
    /// `train_return` or `eval_return`.
    pub metric: &'static str,
    pub points: Vec<(f64, f64)>,
}

/// An algorithm's curve over seeds.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AlgoCurve {
    pub algo: String,
    pub metric: &'static str,
    pub runs: Vec<PathBuf>,
    /// (env steps, mean, std) on a grid every run covers.
    pub points: Vec<(f64, f64, f64)>,
}

/// Share of a run's environment steps that the trailing moving average of `train_return`
/// spans.
pub const SMOOTHING_SHARE: f64 = 1.0 / 30.0;

/// The trailing moving average of sorted `points` over `window` steps: each point becomes the
/// mean of the values in (x − window, x].
pub fn moving_average(points: &[(f64, f64)], window: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len());
    let (mut first, mut sum) = (0, 0.0);
    for (k, &(x, y)) in points.iter().enumerate() {
        sum += y;
        while points[first].0 <= x - window && first < k {
            sum -= points[first].1;
            first += 1;
        }
        out.push((x, sum / (k + 1 - first) as f64));
    }
    out
}

/// A run's metric name and its (env steps, value) points.
type Series = (&'static str, Vec<(f64, f64)>);

fn read_run(path: &Path) -> crate::Result<Option<Series>> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::read(path, e))?;
    // A run in progress may end with half a line: what does not parse is skipped.
    let records: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let train = records.iter().any(|r| r.get("train_return").is_some());
    let (metric, points) = if train {
        let mut points: Vec<(f64, f64)> = records
            .iter()
            .filter_map(|r| Some((r["env_steps"].as_f64()?, r["train_return"].as_f64()?)))
            .collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        let span = points.last().map_or(0.0, |l| l.0) - points.first().map_or(0.0, |f| f.0);
        (
            "train_return",
            moving_average(&points, span * SMOOTHING_SHARE),
        )
    } else {
        let points = records
            .iter()
            .filter(|r| r["kind"] == "eval")
            .filter_map(|r| Some((r["env_steps"].as_f64()?, r["eval_return"].as_f64()?)))
            .collect();
        ("eval_return", points)
    };
    Ok((!Vec::is_empty(&points)).then_some((metric, points)))
}

fn algo_of(run_dir: &Path, fallback: &str) -> String {
    let config = std::fs::read_to_string(run_dir.join("config.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    if let Some(config) = config {
        if let Some(sac) = config["sac"].as_bool() {
            return if sac { "sac" } else { "oac" }.into();
        }
        let (beta, delta) = (
            config["oac"]["beta_ub"].as_f64(),
            config["oac"]["delta"].as_f64(),
        );
        if let (Some(beta), Some(delta)) = (beta, delta) {
            return if beta == 0.0 && delta == 0.0 {
                "sac"
            } else {
                "oac"
            }
            .into();
        }
    }
    fallback.to_string()
}

fn subdirs(dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Every run under `run_dir`, in the layouts of the module documentation.
pub fn discover(run_dir: &Path) -> crate::Result<Vec<RunCurve>> {
    let mut candidates = vec![(run_dir.to_path_buf(), name(run_dir))];
    for first in subdirs(run_dir) {
        candidates.push((first.clone(), name(&first)));
        for second in subdirs(&first) {
            candidates.push((second, name(&first)));
        }
    }
    let mut runs = Vec::new();
    for (dir, fallback) in candidates {
        let path = dir.join("metrics.jsonl");
        if !path.is_file() {
            continue;
        }
        if let Some((metric, points)) = read_run(&path)? {
            runs.push(RunCurve {
                algo: algo_of(&dir, &fallback),
                run: dir,
                metric,
                points,
            });
        }
    }
    Ok(runs)
}

/// Linear interpolation of sorted `points` at `x`.
fn interpolate(points: &[(f64, f64)], x: f64) -> f64 {
    match points.iter().position(|p| p.0 >= x) {
        Some(0) => points[0].1,
        Some(k) => {
            let (a, b) = (points[k - 1], points[k]);
            let span = b.0 - a.0;
            if span <= 0.0 {
                b.1
            } else {
                a.1 + (b.1 - a.1) * (x - a.0) / span
            }
        }
        None => points.last().map_or(f64::NAN, |p| p.1),
    }
}

/// Mean and sample standard deviation over runs, on 60 points over the steps every run of
/// the algorithm covers.
pub fn aggregate(runs: &[RunCurve]) -> Vec<AlgoCurve> {
    let mut groups: BTreeMap<(String, &'static str), Vec<&RunCurve>> = BTreeMap::new();
    for run in runs {
        groups
            .entry((run.algo.clone(), run.metric))
            .or_default()
            .push(run);
    }
    let mut curves = Vec::new();
    for ((algo, metric), members) in groups {
        let mut sorted: Vec<Vec<(f64, f64)>> = members
            .iter()
            .map(|r| {
                let mut p = r.points.clone();
                p.sort_by(|a, b| a.0.total_cmp(&b.0));
                p
            })
            .collect();
        sorted.retain(|p| !p.is_empty());
        let start = sorted
            .iter()
            .map(|p| p[0].0)
            .fold(f64::NEG_INFINITY, f64::max);
        let end = sorted
            .iter()
            .filter_map(|p| p.last().map(|l| l.0))
            .fold(f64::INFINITY, f64::min);
        if sorted.is_empty() || end.partial_cmp(&start).is_none_or(|o| o.is_lt()) {
            continue;
        }
        let grid = 60;
        let points = (0..grid)
            .map(|k| {
                let x = start + (end - start) * k as f64 / (grid - 1) as f64;
                let values: Vec<f64> = sorted.iter().map(|p| interpolate(p, x)).collect();
                let (mean, std) = mean_std(&values);
                (x, mean, std)
            })
            .collect();
        curves.push(AlgoCurve {
            algo,
            metric,
            runs: members.iter().map(|r| r.run.clone()).collect(),
            points,
        });
    }
    curves
}

/// The panel of Fig. 8.
pub fn panel(curves: &[AlgoCurve]) -> Panel {
    let metric = curves.first().map_or("train_return", |c| c.metric);
    let y_desc = if metric == "train_return" {
        "training episode return (moving average, 1/30 of the run)"
    } else {
        "evaluation return"
    };
    Panel {
        title: "return against environment steps (mean ± std over seeds)".into(),
        x_desc: "environment steps".into(),
        y_desc: y_desc.into(),
        series: curves
            .iter()
            .map(|c| plot::Series {
                label: format!("{} ({} runs)", c.algo.to_uppercase(), c.runs.len()),
                points: c.points.iter().map(|p| (p.0, p.1)).collect(),
                band: c
                    .points
                    .iter()
                    .map(|p| (p.0, p.1 - p.2, p.1 + p.2))
                    .collect(),
                colour: match c.algo.as_str() {
                    "oac" => 0,
                    "sac" => 1,
                    _ => 7,
                },
                reference: false,
            })
            .collect(),
        legend: Some(plotters::prelude::SeriesLabelPosition::LowerRight),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_moving_average_keeps_a_constant_and_calms_noise() {
        let constant: Vec<(f64, f64)> = (0..50).map(|k| (k as f64 * 10.0, 3.0)).collect();
        assert!(
            moving_average(&constant, 100.0)
                .iter()
                .all(|p| (p.1 - 3.0).abs() < 1e-12)
        );
        let noisy: Vec<(f64, f64)> = (0..50)
            .map(|k| (k as f64 * 10.0, if k % 2 == 0 { 10.0 } else { -10.0 }))
            .collect();
        let smooth = moving_average(&noisy, 100.0);
        assert_eq!(smooth.len(), noisy.len());
        // Ten points per window from x = 90 on: five of each sign, mean 0.
        assert!(smooth[10..].iter().all(|p| p.1.abs() < 1e-12), "{smooth:?}");
        // The first point is itself, and x values are kept.
        assert_eq!(smooth[0], noisy[0]);
        assert!(smooth.iter().zip(&noisy).all(|(a, b)| a.0 == b.0));
        // A zero window is the identity.
        assert_eq!(moving_average(&noisy, 0.0), noisy);
    }

    #[test]
    fn seeds_are_averaged_on_the_steps_they_share() {
        let run = |algo: &str, points: Vec<(f64, f64)>| RunCurve {
            algo: algo.into(),
            run: PathBuf::from(algo),
            metric: "train_return",
            points,
        };
        let curves = aggregate(&[
            run("oac", vec![(0.0, 0.0), (100.0, 10.0)]),
            run("oac", vec![(0.0, 2.0), (50.0, 4.0), (200.0, 0.0)]),
        ]);
        assert_eq!(curves.len(), 1);
        let points = &curves[0].points;
        assert_eq!(points.first().map(|p| p.0), Some(0.0));
        assert_eq!(points.last().map(|p| p.0), Some(100.0));
        // At 100 steps: 10 and (4 + (0 − 4)·50/150) = 2.667; their mean is 6.333.
        let (_, mean, std) = *points.last().expect("points");
        assert!((mean - 6.3333).abs() < 1e-3, "{mean}");
        assert!(std > 0.0);
    }
}
