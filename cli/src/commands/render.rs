//! `capture render`: pictures of one capture (the paper's Fig. 14) drawn by MuJoCo's own
//! renderer, headless on the CPU (EGL with Mesa's llvmpipe): a PNG filmstrip of evenly spaced
//! moments with their times and an animated GIF (both written by `capture_report::pictures`),
//! and the trajectory as CSV.
//! Without libEGL the command says so and names `scripts/install-render-deps.sh`.

use super::planner::PlannerArgs;
use super::policy::{self, Chosen};
use anyhow::Context;
use capture_report::pictures::{self, Still};
use capture_sim::CapturePlanner;
use capture_sim::render::{Frame, FrameRenderer, View};
use capture_sim::task::trajectory::{self, Trajectory};
use capture_sim::task::{CaptureEnv, ScenarioSpec, TaskConfig, scenario};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What to do when rendering is impossible here.
pub const INSTALL_HINT: &str = "install Mesa's EGL with `scripts/install-render-deps.sh` (Debian/Ubuntu: libegl1, libegl-mesa0, libgl1-mesa-dri)";

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A policy checkpoint (safetensors); or use --policy scripted.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// `scripted`: the classical baseline.
    #[arg(long)]
    pub policy: Option<String>,
    /// Scenario name (`capture env scenarios` lists them).
    #[arg(long, default_value = "fig11")]
    pub scenario: String,
    /// Seed of the scenario draw (matters for random scenarios).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub pictures: PictureOptions,
    #[command(flatten)]
    pub planner: PlannerArgs,
    /// Config file (TOML): the task, the planner and extra scenarios.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// How the pictures are made.
#[derive(Debug, Clone, Args)]
pub struct PictureOptions {
    /// Frame width, px (at most 1280).
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Frame height, px (at most 960).
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Moments in the filmstrip (evenly spaced, the last one included).
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
    /// Control steps (0.05 s each) between two GIF frames.
    #[arg(long, default_value_t = 10)]
    pub gif_every: usize,
}

/// What `render` wrote.
#[derive(Debug)]
pub struct Pictures {
    pub filmstrip: PathBuf,
    pub gif: PathBuf,
    /// Simulated times of the filmstrip's frames, s.
    pub filmstrip_times_s: Vec<f64>,
    pub trajectory: Trajectory,
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let config = crate::config::CaptureConfig::load(args.config.as_deref())?;
    let spec = scenario::find(&args.scenario, &config.scenarios)?;
    let mut chosen = policy::choose(args.policy.as_deref(), args.checkpoint.as_slice())?;
    let task = chosen.task_for(&config.task);
    // g from the same planner `capture evaluate` scores with (the network by default).
    let planner = args
        .planner
        .build(config.planner, config.planner_weights.clone())?;
    let pictures = capture_pictures(
        &mut chosen,
        &spec,
        args.seed,
        &task,
        planner,
        &args.pictures,
        &args.out,
    )?;
    let t = &pictures.trajectory;
    println!(
        "{} on {} (seed {}): {} after {:.2} s",
        chosen.label,
        spec.name,
        args.seed,
        t.end.map_or("unfinished".into(), |e| format!("{e:?}")),
        t.steps.last().map_or(0.0, |s| s.time_s)
    );
    let csv = args.out.join(format!("{}.csv", spec.name));
    t.write_csv(&csv)?;
    for path in [&pictures.filmstrip, &pictures.gif, &csv] {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Records one episode of `spec`, with g from `planner`, and renders it into `out`:
/// `<scenario>-filmstrip.png` and `<scenario>.gif`.
pub fn capture_pictures(
    chosen: &mut Chosen,
    spec: &ScenarioSpec,
    seed: u64,
    task: &TaskConfig,
    planner: Arc<dyn CapturePlanner>,
    options: &PictureOptions,
    out: &Path,
) -> anyhow::Result<Pictures> {
    anyhow::ensure!(options.frames > 0, "--frames must be positive");
    anyhow::ensure!(options.gif_every > 0, "--gif-every must be positive");
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut env = CaptureEnv::with_planner(task.clone(), planner)?;
    let mut renderer: Option<FrameRenderer> = None;
    let mut frames: Vec<(f64, Frame)> = Vec::new();
    let render_error = |e: capture_sim::SimError| match e {
        capture_sim::SimError::Render(why) => {
            anyhow::anyhow!("cannot render here: {why}; {INSTALL_HINT}")
        }
        other => anyhow::Error::new(other),
    };
    let trajectory = trajectory::record(
        &mut env,
        chosen.controller.as_mut(),
        &chosen.label,
        spec,
        seed,
        |env, row| {
            let Some(physics) = env.physics() else {
                return Ok(());
            };
            if row.step % options.gif_every != 0 {
                return Ok(());
            }
            let renderer = match &mut renderer {
                Some(renderer) => renderer,
                slot => slot.insert(FrameRenderer::new(
                    physics,
                    options.width,
                    options.height,
                    View::default(),
                )?),
            };
            frames.push((row.time_s, renderer.frame(physics)?));
            Ok(())
        },
    )
    .map_err(render_error)?;
    // The final state (still in the environment) belongs in the GIF and the filmstrip.
    let final_time = trajectory.steps.last().map_or(0.0, |s| s.time_s);
    if let (Some(renderer), Some(physics)) = (&mut renderer, env.physics())
        && frames.last().is_none_or(|(t, _)| *t < final_time)
    {
        frames.push((final_time, renderer.frame(physics).map_err(render_error)?));
    }
    let name = &spec.name;
    let filmstrip = out.join(format!("{name}-filmstrip.png"));
    let stills: Vec<Still<'_>> = frames
        .iter()
        .map(|(time_s, frame)| Still {
            time_s: *time_s,
            width: frame.width,
            height: frame.height,
            rgb: &frame.rgb,
        })
        .collect();
    let strip: Vec<Still<'_>> = pictures::evenly_spaced(stills.len(), options.frames)
        .into_iter()
        .map(|k| stills[k])
        .collect();
    pictures::write_filmstrip(&filmstrip, &strip)?;
    let gif = out.join(format!("{name}.gif"));
    pictures::write_gif(
        &gif,
        &stills,
        options.gif_every as f64 * task.control_period_s,
    )?;
    Ok(Pictures {
        filmstrip,
        gif,
        filmstrip_times_s: strip.iter().map(|s| s.time_s).collect(),
        trajectory,
    })
}
