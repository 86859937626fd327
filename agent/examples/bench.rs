//! Prints the learner and actor benchmarks as JSON lines, without the CLI:
//! `RAYON_NUM_THREADS=2 cargo run --release -p capture-agent --example bench [learner|fused|act|act-fused]`.

use capture_agent::bench::{self, ActBenchConfig, Implementation, LearnerBenchConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let which = std::env::args().nth(1).unwrap_or_else(|| "both".to_owned());
    if which != "act" {
        let implementations = match which.as_str() {
            "fused" => vec![Implementation::Fused],
            _ => vec![Implementation::Fused, Implementation::CandleAutograd],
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
        let implementations = match which.as_str() {
            "act-fused" => vec![Implementation::Fused],
            _ => Implementation::ALL.to_vec(),
        };
        for implementation in implementations {
            let cfg = ActBenchConfig {
                implementation,
                ..ActBenchConfig::default()
            };
            println!("{}", serde_json::to_string(&bench::act(&cfg)?)?);
        }
    }
    Ok(())
}
