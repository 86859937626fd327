//! `capture bench cluster`: the distributed shape in one process. For each actor count it
//! starts a replay server and a parameters server on 127.0.0.1:0, a learner and that many
//! actors (each with its own gRPC connections), all through the service code the separate
//! processes run, waits for warm-up, and measures for `--seconds`: env steps/s, inserts/s,
//! updates/s, the learner's wait share, the rate limiter's hold on actors, and how long a
//! weights fetch of the latest version takes.

use capture_agent::OacConfig;
use capture_cluster::bench::{self, BenchSettings, Report};
use clap::Args;

#[derive(Debug, Args)]
pub struct ClusterArgs {
    /// Actor counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    pub actors: Vec<usize>,
    /// Environments each actor steps (on one thread).
    #[arg(long, default_value_t = 4)]
    pub envs_per_actor: usize,
    /// Seconds measured per actor count, after warm-up.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Transitions collected with random actions before the learner samples (warm-up).
    #[arg(long, default_value_t = 2048)]
    pub warmup: usize,
    /// Gradient steps per environment step: the rate limiter's samples per insert ÷ batch.
    #[arg(long, default_value_t = 0.25)]
    pub updates_per_step: f64,
    /// Weight fetches timed per actor count, spread over the measured seconds.
    #[arg(long, default_value_t = 30)]
    pub fetches: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn cluster(args: ClusterArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.actors.is_empty() && args.actors.iter().all(|&n| n > 0),
        "--actors must list positive counts"
    );
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0,
        "--seconds must be a positive number"
    );
    anyhow::ensure!(args.envs_per_actor > 0, "--envs-per-actor must be positive");
    let mut oac = OacConfig::oac_reference();
    oac.warmup_steps = args.warmup;
    oac.buffer_capacity = 200_000;
    oac.validate()?;
    let replay = capture_cluster::spec::training_replay(&oac, args.updates_per_step, 0);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let settings = BenchSettings {
        envs_per_actor: args.envs_per_actor,
        seconds: args.seconds,
        fetches: args.fetches,
    };
    let mut rows = Vec::new();
    for &actors in &args.actors {
        let row = runtime.block_on(bench::measure(actors, &settings, &oac, replay.clone()))?;
        if !args.json {
            eprintln!("measured {actors} actor(s)");
        }
        rows.push(row);
    }
    let report = Report {
        build: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        envs_per_actor: args.envs_per_actor,
        seconds: args.seconds,
        oac_batch_size: oac.batch_size,
        rate_limiter: replay.rate_limiter,
        rows,
    };
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    print!("{report}");
    Ok(())
}
