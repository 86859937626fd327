//! `capture bench replay`: loopback gRPC insert and sample throughput of the replay server.

use capture_sim::task::{ACT_DIM, OBS_DIM};
use clap::Args;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn replay(args: ReplayArgs) -> anyhow::Result<()> {
    // Transitions of the capture task's sizes (the library's default is obs 60).
    let config = capture_replay::bench::BenchConfig {
        obs_dim: OBS_DIM as u32,
        act_dim: ACT_DIM as u32,
        ..capture_replay::bench::BenchConfig::default()
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let report = runtime.block_on(capture_replay::bench::run(&config))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "insert over loopback gRPC (obs {}, act {}, batches of {})",
        config.obs_dim, config.act_dim, config.insert_batch
    );
    println!(
        "  acknowledged in memory (the default) against durable (`[durability] mode = \"log\"`, \
         acknowledged once fdatasync'ed)"
    );
    for (memory, durable) in report.inserts.iter().zip(&report.durable_inserts) {
        println!(
            "  {} writers: {:>10.0} transitions/s ({:.0} MB/s) in memory, {:>10.0} durable ({:.0} MB/s): {:.2}x",
            memory.writers,
            memory.transitions_per_second,
            memory.megabytes_per_second,
            durable.transitions_per_second,
            durable.megabytes_per_second,
            durable.transitions_per_second / memory.transitions_per_second
        );
    }
    println!("sample batches of {}", config.sample_batch);
    for row in &report.samples {
        println!(
            "  {} readers: {:>8.0} batches/s",
            row.readers, row.batches_per_second
        );
    }
    Ok(())
}
