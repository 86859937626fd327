//! The curves of `capture experiment learn` runs, read from DIR/<task>/<algo>/seed<k>/metrics.jsonl:
//! the evaluation return over seeds per task and algorithm and, per seed, the mean of the last
//! five evaluations and how often evaluations and training episodes reached the task's goal.
//! Runs still in progress count up to the last evaluation every seed reached.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::ReportError;

/// One evaluation of one seed.
#[derive(Debug, Clone, Copy)]
pub struct EvalPoint {
    pub env_steps: f64,
    pub eval_return: f64,
    pub success_rate: Option<f64>,
}

/// An algorithm's curve on a task: per evaluation step, the statistics over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Curve {
    pub algo: String,
    pub seeds: Vec<String>,
    /// (env steps, mean, std, min, max) of the evaluation return over seeds.
    pub points: Vec<(f64, f64, f64, f64, f64)>,
    /// Mean success rate over seeds at the last point, for tasks with a goal.
    pub final_success_rate: Option<f64>,
    /// Per seed, in the order of `seeds`.
    pub per_seed: Vec<SeedSummary>,
}

/// One seed's run, over the evaluations every seed reached.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SeedSummary {
    /// Mean evaluation return of the last five evaluations.
    pub last5_return: f64,
    /// Mean evaluation return over all of them.
    pub mean_return: f64,
    /// Σ success rate over the evaluations: with one episode per evaluation, the number of
    /// evaluations that reached the goal. `None` for tasks without one.
    pub goal_evaluations: Option<f64>,
    /// The same over the last ten evaluations.
    pub goal_evaluations_last10: Option<f64>,
    /// Training episodes (`"kind":"episode"`, not demonstrations) that reached the goal.
    pub goal_episodes: usize,
    /// Training episodes in all, and those that ended in a termination other than success.
    pub episodes: usize,
    pub failure_terminations: usize,
}

/// What one seed's metrics hold.
struct Run {
    evals: Vec<EvalPoint>,
    goal_episodes: usize,
    episodes: usize,
    failure_terminations: usize,
}

/// Mean and sample standard deviation.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

fn read_run(path: &Path) -> crate::Result<Run> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::read(path, e))?;
    let mut out = Vec::new();
    let (mut goal_episodes, mut episodes, mut failure_terminations) = (0, 0, 0);
    // The last line may be half-written while a run is in progress: skip what does not parse.
    for value in text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
    {
        if value["kind"] == "episode" {
            episodes += 1;
            if value["success"] == true {
                goal_episodes += 1;
            } else if value["terminated"] == true {
                failure_terminations += 1;
            }
        }
        if value["kind"] != "eval" {
            continue;
        }
        let (Some(env_steps), Some(eval_return)) =
            (value["env_steps"].as_f64(), value["eval_return"].as_f64())
        else {
            continue;
        };
        out.push(EvalPoint {
            env_steps,
            eval_return,
            success_rate: value["eval_success_rate"].as_f64(),
        });
    }
    Ok(Run {
        evals: out,
        goal_episodes,
        episodes,
        failure_terminations,
    })
}

/// `run`'s summary over its first `common` evaluations.
fn seed_summary(run: &Run, common: usize) -> SeedSummary {
    let evals = &run.evals[..common];
    let last5 = &evals[common.saturating_sub(5)..];
    let goal = |points: &[EvalPoint]| -> Option<f64> {
        points.iter().map(|p| p.success_rate).sum::<Option<f64>>()
    };
    let mean = |points: &[EvalPoint]| {
        points.iter().map(|p| p.eval_return).sum::<f64>() / points.len() as f64
    };
    SeedSummary {
        last5_return: mean(last5),
        mean_return: mean(evals),
        goal_evaluations: goal(evals),
        goal_evaluations_last10: goal(&evals[common.saturating_sub(10)..]),
        goal_episodes: run.goal_episodes,
        episodes: run.episodes,
        failure_terminations: run.failure_terminations,
    }
}

fn subdirs(dir: &Path) -> crate::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| ReportError::read(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    out.sort();
    Ok(out)
}

fn name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The curve of one algorithm over the evaluation steps every seed reached.
pub fn curve(algo_dir: &Path) -> crate::Result<Option<Curve>> {
    let mut seeds = Vec::new();
    let mut runs = Vec::new();
    for seed_dir in subdirs(algo_dir)? {
        let path = seed_dir.join("metrics.jsonl");
        if !path.exists() {
            continue;
        }
        let run = read_run(&path)?;
        if !run.evals.is_empty() {
            seeds.push(name(&seed_dir));
            runs.push(run);
        }
    }
    let Some(common) = runs.iter().map(|r| r.evals.len()).min() else {
        return Ok(None);
    };
    let per_seed = runs.iter().map(|r| seed_summary(r, common)).collect();
    let runs: Vec<Vec<EvalPoint>> = runs.into_iter().map(|r| r.evals).collect();
    let mut points = Vec::with_capacity(common);
    for i in 0..common {
        let values: Vec<f64> = runs.iter().map(|r| r[i].eval_return).collect();
        let (mean, std) = mean_std(&values);
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        points.push((runs[0][i].env_steps, mean, std, min, max));
    }
    let successes: Vec<f64> = runs
        .iter()
        .filter_map(|r| r[common - 1].success_rate)
        .collect();
    Ok(Some(Curve {
        algo: name(algo_dir),
        seeds,
        points,
        final_success_rate: (!successes.is_empty()).then(|| mean_std(&successes).0),
        per_seed,
    }))
}

/// Every task under `dir` (`DIR/<task>/<algo>/seed<k>/metrics.jsonl`) with its algorithms'
/// curves, in name order.
pub fn tasks(dir: &Path) -> crate::Result<Vec<(String, Vec<Curve>)>> {
    let mut tasks = Vec::new();
    for task_dir in subdirs(dir)? {
        let mut curves = Vec::new();
        for algo_dir in subdirs(&task_dir)? {
            if let Some(curve) = curve(&algo_dir)? {
                curves.push(curve);
            }
        }
        tasks.push((name(&task_dir), curves));
    }
    Ok(tasks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_over_seeds() {
        let (mean, std) = mean_std(&[1.0, 2.0, 3.0]);
        assert!((mean - 2.0).abs() < 1e-12 && (std - 1.0).abs() < 1e-12);
        assert_eq!(mean_std(&[5.0]), (5.0, 0.0));
    }

    #[test]
    fn curves_stop_at_the_last_evaluation_every_seed_reached() {
        let dir = std::env::temp_dir().join(format!("capture-report-{}", std::process::id()));
        let algo = dir.join("reacher").join("oac");
        for (seed, evals) in [(0, 3), (1, 2)] {
            let seed_dir = algo.join(format!("seed{seed}"));
            std::fs::create_dir_all(&seed_dir).expect("dir");
            let mut text = String::new();
            for k in 0..evals {
                text += &format!(
                    "{{\"kind\":\"eval\",\"env_steps\":{},\"eval_return\":{}}}\n",
                    k * 100,
                    k + seed
                );
            }
            text += "{\"kind\":\"episode\",\"env_steps\":5";
            std::fs::write(seed_dir.join("metrics.jsonl"), text).expect("write");
        }
        let curve = curve(&algo).expect("read").expect("a curve");
        std::fs::remove_dir_all(&dir).expect("clean up");
        assert_eq!(curve.seeds, ["seed0", "seed1"]);
        assert_eq!(curve.points.len(), 2);
        let (steps, mean, _, min, max) = curve.points[1];
        assert_eq!((steps, mean, min, max), (100.0, 1.5, 1.0, 2.0));
        assert_eq!(curve.final_success_rate, None);
        assert_eq!(curve.per_seed[0].last5_return, 0.5);
        assert_eq!(curve.per_seed[1].last5_return, 1.5);
        assert_eq!(curve.per_seed[0].goal_evaluations, None);
    }

    #[test]
    fn goals_are_counted_per_seed_over_the_common_evaluations() {
        let dir = std::env::temp_dir().join(format!("capture-report-goal-{}", std::process::id()));
        let seed_dir = dir.join("approach").join("sac").join("seed0");
        std::fs::create_dir_all(&seed_dir).expect("dir");
        let mut text = String::new();
        for k in 0..12 {
            let success = u8::from(k % 3 == 0);
            text += &format!(
                "{{\"kind\":\"eval\",\"env_steps\":{k},\"eval_return\":{k},\"eval_success_rate\":{success}}}\n"
            );
        }
        text += "{\"kind\":\"episode\",\"success\":true,\"terminated\":true}\n";
        text += "{\"kind\":\"episode\",\"success\":false,\"terminated\":true}\n";
        text += "{\"kind\":\"episode\",\"success\":false,\"terminated\":false}\n";
        text += "{\"kind\":\"demonstration\",\"success\":true}\n";
        std::fs::write(seed_dir.join("metrics.jsonl"), text).expect("write");
        let curve = curve(&dir.join("approach").join("sac"))
            .expect("read")
            .expect("a curve");
        std::fs::remove_dir_all(&dir).expect("clean up");
        // Successes at 0, 3, 6, 9; the last ten evaluations are 2..=11.
        assert_eq!(
            curve.per_seed,
            [SeedSummary {
                last5_return: 9.0,
                mean_return: 5.5,
                goal_evaluations: Some(4.0),
                goal_evaluations_last10: Some(3.0),
                goal_episodes: 1,
                episodes: 3,
                failure_terminations: 1,
            }]
        );
    }
}
