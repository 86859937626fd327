//! `capture experiment report DIR`: reads DIR/<task>/<algo>/seed<k>/metrics.jsonl
//! ([`capture_report::learning`]), prints the
//! final evaluation return (mean ± std over seeds) per task and algorithm and, per seed, the
//! mean of the last five evaluations and how often evaluations and training episodes reached
//! the task's goal, and draws DIR/<task>.png. Runs still in progress count up to the last
//! evaluation every seed reached.

use std::collections::BTreeMap;
use std::path::PathBuf;

use capture_report::{learning, learning_plot, plot};
use clap::Args;

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The directory `capture experiment learn --out` wrote.
    pub dir: PathBuf,
    /// A TrueType font for the plot's text; without it the plots are skipped.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let font = plot::load_font(&args.font);
    if let Err(error) = &font {
        tracing::warn!("no plots: {error}");
    }
    let mut summary = BTreeMap::new();
    println!("task      algo  seeds  env_steps  final eval return (mean ± std)  success");
    for (task, curves) in learning::tasks(&args.dir)? {
        for c in &curves {
            let Some(&(steps, mean, std, _, _)) = c.points.last() else {
                continue;
            };
            let success = c
                .final_success_rate
                .map_or("-".to_owned(), |s| format!("{:.0}%", 100.0 * s));
            println!(
                "{task:<9} {:<5} {:>5}  {steps:>9}  {mean:>12.2} ± {std:<8.2}           {success}",
                c.algo,
                c.seeds.len()
            );
            for (seed, s) in c.seeds.iter().zip(&c.per_seed) {
                let count = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.0}"));
                println!(
                    "  {seed}: last 5 evaluations {:.1}, all {:.1}; evaluations at the goal {} (last 10: {}); training episodes {} (at the goal {}, failure terminations {})",
                    s.last5_return,
                    s.mean_return,
                    count(s.goal_evaluations),
                    count(s.goal_evaluations_last10),
                    s.episodes,
                    s.goal_episodes,
                    s.failure_terminations
                );
            }
        }
        if font.is_ok() && !curves.is_empty() {
            let png = args.dir.join(format!("{task}.png"));
            learning_plot::draw(&png, &task, &curves)?;
            println!("plot: {}", png.display());
        }
        summary.insert(task, curves);
    }
    let path = args.dir.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)?;
    println!("summary: {}", path.display());
    Ok(())
}
