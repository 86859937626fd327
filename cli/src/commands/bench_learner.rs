//! `capture bench learner` and `capture bench act`: the OAC learner's updates/s (beside the
//! PyTorch reference when torch is importable) and the actor's exploration actions/s.

use std::io::Write;
use std::process::{Command, Stdio};

use anyhow::Context;
use capture_agent::bench::{
    self, ActBenchConfig, Implementation, LearnerBenchConfig, LearnerBenchReport,
};
use clap::Args;
use serde::Serialize;

#[derive(Debug, Args)]
pub struct LearnerArgs {
    /// `fused` (the hand-written CPU update) or `candle-autograd` (straightforward candle).
    #[arg(long, default_value = "fused")]
    pub implementation: Implementation,
    /// Threads for candle (sets RAYON_NUM_THREADS and CANDLE_NUM_THREADS) and for torch.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Timed rounds; the report gives min, median and max.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Updates per round.
    #[arg(long, default_value_t = 100)]
    pub updates_per_round: usize,
    /// Transitions per update.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Python interpreter for the PyTorch reference.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Skip the PyTorch reference.
    #[arg(long)]
    pub no_torch: bool,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ActArgs {
    /// `fused` (hand-written CPU code) or `candle-autograd` (straightforward candle).
    #[arg(long, default_value = "fused")]
    pub implementation: Implementation,
    /// Threads for candle (sets RAYON_NUM_THREADS and CANDLE_NUM_THREADS).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed rounds per batch size.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Calls per round.
    #[arg(long, default_value_t = 200)]
    pub calls_per_round: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct LearnerOutput {
    #[serde(flatten)]
    candle: LearnerBenchReport,
    /// PyTorch's median updates/s with the same threads, when torch is importable.
    torch_updates_per_s: Option<f64>,
    /// candle ÷ torch.
    ratio_to_torch: Option<f64>,
    /// torch's rate × the update's matmul FLOPs (the same work), in GFLOP/s.
    torch_gflops_per_s: Option<f64>,
    /// Why there is no torch figure, if there is none.
    torch_note: Option<String>,
}

fn torch_updates_per_s(python: &str, threads: usize) -> anyhow::Result<Result<f64, String>> {
    let probe = Command::new(python)
        .args(["-c", "import torch"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    if !matches!(probe, Ok(status) if status.success()) {
        return Ok(Err(format!("torch is not installed for {python}")));
    }
    let mut child = Command::new(python)
        .args(["-", "--threads", &threads.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {python}"))?;
    child
        .stdin
        .take()
        .context("no stdin for the torch script")?
        .write_all(bench::TORCH_REFERENCE_SCRIPT.as_bytes())?;
    let output = child.wait_with_output()?;
    anyhow::ensure!(
        output.status.success(),
        "the torch reference failed: {}",
        output.status
    );
    let line = String::from_utf8(output.stdout)?;
    let value: serde_json::Value = serde_json::from_str(line.trim())
        .with_context(|| format!("the torch reference printed {line:?}"))?;
    let rate = value["median_updates_per_s"]
        .as_f64()
        .context("the torch reference gave no median_updates_per_s")?;
    Ok(Ok(rate))
}

pub fn learner(args: LearnerArgs) -> anyhow::Result<()> {
    crate::commands::set_compute_threads(args.threads)?;
    let cfg = LearnerBenchConfig {
        implementation: args.implementation,
        batch: args.batch,
        rounds: args.rounds,
        updates_per_round: args.updates_per_round,
        ..LearnerBenchConfig::default()
    };
    // Torch first: once candle and rayon have started their thread pools in this process,
    // their idle threads steal the cores from the child (torch at 2 threads fell from ~94 to
    // ~10 updates/s when run after the candle side).
    let torch = if args.no_torch {
        Err("skipped (--no-torch)".to_owned())
    } else {
        torch_updates_per_s(&args.python, args.threads)?
    };
    let candle = bench::learner(&cfg)?;
    let output = LearnerOutput {
        ratio_to_torch: torch.as_ref().ok().map(|t| candle.updates_per_s / t),
        torch_updates_per_s: torch.as_ref().ok().copied(),
        torch_gflops_per_s: torch
            .as_ref()
            .ok()
            .map(|t| t * candle.matmul_flops_per_update as f64 / 1e9),
        torch_note: torch.err(),
        candle,
    };
    if args.json {
        println!("{}", serde_json::to_string(&output)?);
        return Ok(());
    }
    let c = &output.candle;
    println!(
        "OAC learner updates/s ({}): batch {}, obs {}, act {}, hidden {}x2, {} thread(s), {} rounds x {} updates",
        c.implementation,
        c.batch,
        c.obs_dim,
        c.act_dim,
        c.hidden,
        c.threads,
        c.rounds,
        c.updates_per_round
    );
    println!(
        "{:<16} {:>10} {:>10} {:>10}",
        "impl", "min", "median", "max"
    );
    println!(
        "{:<16} {:>10.1} {:>10.1} {:>10.1}",
        c.implementation, c.min_updates_per_s, c.updates_per_s, c.max_updates_per_s
    );
    match (output.torch_updates_per_s, output.ratio_to_torch) {
        (Some(torch), Some(ratio)) => {
            println!("{:<16} {:>10} {:>10.1} {:>10}", "torch", "", torch, "");
            println!("{} / torch = {ratio:.2}", c.implementation);
        }
        _ => println!(
            "torch: {}",
            output.torch_note.as_deref().unwrap_or("no figure")
        ),
    }
    println!(
        "matmul work: {:.1} MFLOP per update; {} at {:.1} GFLOP/s{}",
        c.matmul_flops_per_update as f64 / 1e6,
        c.implementation,
        c.gflops_per_s,
        output
            .torch_gflops_per_s
            .map(|t| format!(", torch at {t:.1}"))
            .unwrap_or_default()
    );
    if let (Some(peak), Some(fraction)) = (c.peak_matmul_gflops_per_s, c.fraction_of_peak) {
        println!(
            "practical peak: a {n}x{n}x{n} matmul (gemm, {} thread(s), CPU with {}) at {peak:.1} GFLOP/s; {} at {:.0} % of it{}",
            c.threads,
            c.cpu_simd,
            c.implementation,
            100.0 * fraction,
            output
                .torch_gflops_per_s
                .map(|t| format!(", torch at {:.0} %", 100.0 * t / peak))
                .unwrap_or_default(),
            n = bench::PEAK_MATMUL_SIZE,
        );
    }
    Ok(())
}

pub fn act(args: ActArgs) -> anyhow::Result<()> {
    crate::commands::set_compute_threads(args.threads)?;
    let cfg = ActBenchConfig {
        implementation: args.implementation,
        rounds: args.rounds,
        calls_per_round: args.calls_per_round,
        ..ActBenchConfig::default()
    };
    let report = bench::act(&cfg)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "OAC exploration actions/s ({}: policy + both critics + ∇Q_UB), {} thread(s), {} rounds x {} calls",
        report.implementation, report.threads, report.rounds, args.calls_per_round
    );
    println!(
        "{:>6} {:>12} {:>12} {:>12} {:>12}",
        "batch", "calls/s", "min act/s", "act/s", "max act/s"
    );
    for row in &report.rows {
        println!(
            "{:>6} {:>12.0} {:>12.0} {:>12.0} {:>12.0}",
            row.batch,
            row.calls_per_s,
            row.min_actions_per_s,
            row.actions_per_s,
            row.max_actions_per_s
        );
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct CloningArgs {
    /// Threads for candle (sets RAYON_NUM_THREADS and CANDLE_NUM_THREADS) and for the fused
    /// engine's products.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed rounds per engine, alternating; the report gives min, median and max.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Adam steps per round.
    #[arg(long, default_value_t = 200)]
    pub steps_per_round: usize,
    /// Rows per step.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn cloning(args: CloningArgs) -> anyhow::Result<()> {
    crate::commands::set_compute_threads(args.threads)?;
    let report =
        capture_agent::cloning_bench::cloning(&capture_agent::cloning_bench::CloningBenchConfig {
            threads: args.threads,
            rounds: args.rounds,
            steps_per_round: args.steps_per_round,
            batch: args.batch,
            ..Default::default()
        })?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "behaviour cloning Adam steps/s: batch {}, obs {}, act {}, hidden {}x2, {} thread(s), {} rounds x {} steps, {} rows",
        report.config.batch,
        capture_agent::CAPTURE_DIMS.obs_dim,
        capture_agent::CAPTURE_DIMS.act_dim,
        bench::BENCH_HIDDEN,
        report.config.threads,
        report.config.rounds,
        report.config.steps_per_round,
        report.config.rows,
    );
    println!("CPU: {} ({})", report.cpu_model, report.cpu_simd);
    println!(
        "{:<10} {:>10} {:>10} {:>10}",
        "engine", "min", "median", "max"
    );
    for row in &report.engines {
        println!(
            "{:<10} {:>10.1} {:>10.1} {:>10.1}",
            row.engine, row.min_steps_per_s, row.median_steps_per_s, row.max_steps_per_s
        );
    }
    println!("fused / candle = {:.2}", report.fused_to_candle);
    Ok(())
}
