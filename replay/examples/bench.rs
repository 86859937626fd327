//! Loopback gRPC throughput of the replay service; prints a JSON report.
//!
//! `cargo run --release -p capture-replay --example bench [config.json]`

use capture_replay::bench::{BenchConfig, run};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = match std::env::args().nth(1) {
        Some(path) => serde_json::from_str(&std::fs::read_to_string(path)?)?,
        None => BenchConfig::default(),
    };
    let report = run(&config).await?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
