//! Prints the learner and actor benchmarks as JSON lines, without the CLI:
//! `RAYON_NUM_THREADS=2 cargo run --release -p capture-agent --example bench [learner|act]`.

use capture_agent::bench::{self, ActBenchConfig, LearnerBenchConfig, LearnerImplementation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let which = std::env::args().nth(1).unwrap_or_else(|| "both".to_owned());
    if which != "act" {
        for implementation in [LearnerImplementation::Fused, LearnerImplementation::CandleAutograd] {
            let cfg = LearnerBenchConfig {
                implementation,
                ..LearnerBenchConfig::default()
            };
            println!("{}", serde_json::to_string(&bench::learner(&cfg)?)?);
        }
    }
    if which != "learner" {
        let report = bench::act(&ActBenchConfig::default())?;
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}
