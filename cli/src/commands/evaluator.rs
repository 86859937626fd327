//! `capture evaluate --parameters ADDR --watch`: the evaluator as a long-running service
//! (`capture_actor::evaluator`), scoring every new weights version the learner publishes on the
//! held-out scenarios of `--scenarios` until SIGTERM or Ctrl-C.

use super::evaluate::{EvaluateArgs, evaluation_setup};
use super::roles::{install_metrics, runtime};
use anyhow::Context;
use capture_actor::evaluator::{Follow, FollowEvent, describe_metrics, follow};
use capture_cluster::shutdown::terminated;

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
    let planner = args
        .planner
        .build(capture_planner::PlannerKind::default(), None)?;
    let address = args
        .parameters
        .clone()
        .context("--watch needs --parameters host:port")?;
    let source = setup.weights_source(&address)?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    }
    let following = Follow {
        source,
        address: address.clone(),
        held_out,
        oac: setup.oac,
        task: setup.task,
        planner,
        newer_than: args.newer_than,
        command: Some(super::invocation()),
        out: args.out.clone(),
    };
    runtime()?.block_on(async move {
        install_metrics(args.metrics_listen.as_deref(), &[describe_metrics])?;
        println!("evaluator following weights at {address}");
        follow(following, terminated(), |event| match event {
            FollowEvent::Fetched {
                version,
                training_step,
                bytes,
            } => println!(
                "fetched weights v{version} (training step {training_step}, {bytes} bytes)"
            ),
            FollowEvent::Scored {
                version,
                training_step,
                successes,
                episodes,
                written,
            } => println!(
                "evaluated v{version} (training step {training_step}): success {:.1}% over \
                 {episodes} episodes{}",
                100.0 * successes as f64 / episodes.max(1) as f64,
                written.map_or(String::new(), |path| format!(" -> {}", path.display()))
            ),
        })
        .await?;
        Ok(())
    })
}
