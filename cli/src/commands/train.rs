//! `capture train`: the README's main job.

use clap::Args;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Run directory for config, metrics, checkpoints and plots.
    #[arg(long, default_value = "runs/default")]
    pub out: std::path::PathBuf,
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    // The embedded actor–learner loop arrives with the distributed issue; until then say so
    // plainly instead of pretending to train.
    println!(
        "capture train: not yet available (the embedded replay/learner/actor loop is not built yet); \
         run directory would be {}",
        args.out.display()
    );
    Ok(())
}
