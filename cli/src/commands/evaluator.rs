//! `capture evaluate --parameters ADDR --watch`: the evaluator as a long-running service. It
//! follows the learner's weights stream (reconnecting when the learner restarts), scores each
//! new version on the held-out scenarios of `--scenarios` and writes
//! `evaluation-v<version>.json`, the version zero-padded to 9 digits so that the files sort
//! by version (`evaluation-v000000636.json`); versions published while an evaluation runs are
//! skipped and the newest is scored next.

use super::evaluate::{EvaluateArgs, evaluation_setup};
use super::roles::{describe_evaluator_metrics, install_metrics, runtime};
use anyhow::Context;
use capture_cluster::shutdown::terminated;
use capture_replay::parameters::WeightsVersion;
use tokio::sync::watch;

/// Runs until SIGTERM or Ctrl-C; fails when a published version cannot be scored (for
/// example weights whose sizes do not match `--config`).
pub fn watch(args: EvaluateArgs) -> anyhow::Result<()> {
    let setup = evaluation_setup(&args)?;
    // Checked before anything connects: a typo in `--scenarios` fails at once.
    let held_out = capture_actor::evaluation::HeldOut {
        specs: capture_sim::task::evaluate::scenario_set(&args.scenarios, &[])?,
        episodes: args.episodes,
        seed: args.seed,
    };
    let command = super::invocation();
    let planner = args
        .planner
        .build(capture_planner::PlannerKind::default(), None)?;
    let address = args
        .parameters
        .clone()
        .context("--watch needs --parameters host:port")?;
    let source = setup.weights_source(&address)?;
    let (oac, task) = (setup.oac, setup.task);
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    runtime()?.block_on(async move {
        install_metrics(args.metrics_listen.as_deref(), &[describe_evaluator_metrics])?;
        let (sender, mut receiver) = watch::channel::<Option<WeightsVersion>>(None);
        let watcher = tokio::spawn(capture_actor::weights::watch_versions(source, sender));
        println!("evaluator following weights at {address}");
        let stop = terminated();
        tokio::pin!(stop);
        let mut last_scored = args.newer_than;
        loop {
            tokio::select! {
                _ = &mut stop => break,
                changed = receiver.changed() => {
                    changed.context("the weights watcher stopped")?;
                }
            }
            let Some(weights) = receiver.borrow_and_update().clone() else {
                continue;
            };
            if last_scored.is_some_and(|version| weights.version <= version) {
                continue;
            }
            last_scored = Some(weights.version);
            println!(
                "fetched weights v{} (training step {}, {} bytes)",
                weights.version,
                weights.training_step,
                weights.blob.len()
            );
            let name = format!("{address}@v{}", weights.version);
            let (oac, task, held_out) = (oac.clone(), task.clone(), held_out.clone());
            let blob = weights.blob.to_vec();
            let planner = planner.clone();
            let scoring = tokio::task::spawn_blocking(move || {
                capture_actor::evaluation::score_weights(blob, &oac, None, &name, &task, planner, &held_out)
            });
            let mut report = tokio::select! {
                _ = &mut stop => break,
                report = scoring => report??,
            };
            report.command = Some(command.clone());
            let (successes, episodes) = report.overall();
            let success_rate = successes as f64 / episodes.max(1) as f64;
            metrics::gauge!("capture_evaluator_weights_version").set(weights.version as f64);
            metrics::gauge!("capture_evaluator_training_step").set(weights.training_step as f64);
            metrics::gauge!("capture_evaluator_success_rate").set(success_rate);
            let written = match &args.out {
                Some(out) => {
                    let path = out.join(format!("evaluation-v{:09}.json", weights.version));
                    std::fs::write(&path, serde_json::to_vec_pretty(&report)?)
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    format!(" -> {}", path.display())
                }
                None => String::new(),
            };
            println!(
                "evaluated v{} (training step {}): success {:.1}% over {episodes} episodes{written}",
                weights.version,
                weights.training_step,
                100.0 * success_rate
            );
        }
        watcher.abort();
        Ok(())
    })
}
