//! Prints the learner and actor benchmarks as JSON lines, without the CLI:
//! `RAYON_NUM_THREADS=2 cargo run --release -p capture-agent --example bench [learner|fused|act]`.

use capture_agent::bench::{self, ActBenchConfig, LearnerBenchConfig, LearnerImplementation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let which = std::env::args().nth(1).unwrap_or_else(|| "both".to_owned());
    if which != "act" {
        let implementations = match which.as_str() {
            "fused" => vec![LearnerImplementation::Fused],
            _ => vec![
                LearnerImplementation::Fused,
                LearnerImplementation::CandleAutograd,
            ],
        };
        for implementation in implementations {
            let cfg = LearnerBenchConfig {
                implementation,
                ..LearnerBenchConfig::default()
            };
            println!("{}", serde_json::to_string(&bench::learner(&cfg)?)?);
        }
    }
    if which != "learner" && which != "fused" {
        let report = bench::act(&ActBenchConfig::default())?;
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}
