//! `capture model export`: a self-contained MJCF of the robot with one target.

use anyhow::Context;
use capture_sim::{Pose, SceneOptions, TargetKind};
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Write the scene (robot + target) as MJCF that stock MuJoCo opens unchanged.
    Export(ExportArgs),
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// satellite, plate, rod or irregular.
    #[arg(long)]
    pub target: String,
    /// Target pose as x,y,z,roll,pitch,yaw (m, rad; R = Rx·Ry·Rz).
    #[arg(long, allow_hyphen_values = true)]
    pub target_pose: Option<String>,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(command: ModelCommand) -> anyhow::Result<()> {
    match command {
        ModelCommand::Export(args) => export(args),
    }
}

fn export(args: ExportArgs) -> anyhow::Result<()> {
    let target: TargetKind = args.target.parse()?;
    let pose = match &args.target_pose {
        Some(text) => Pose::parse(text)?,
        None => SceneOptions::default_target_pose(target),
    };
    let options = SceneOptions::new(target, pose);
    // Compile once so that a scene MuJoCo would refuse is never written.
    capture_sim::Physics::new(&options).context("the exported scene does not compile")?;
    std::fs::write(&args.out, options.to_mjcf())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "wrote {} ({target} at {})",
        args.out.display(),
        args.target_pose.as_deref().unwrap_or("its default pose")
    );
    Ok(())
}
