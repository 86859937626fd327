//! The training loop of one run in this process, on the real services over 127.0.0.1 and the
//! real MuJoCo task: a run interrupted by its caller after its first periodic evaluation
//! writes that evaluation, its final record and its learner checkpoint, and a resume of it
//! goes on from its counters to its step budget; a second new run in the same directory is
//! refused before anything starts.

use capture_actor::{ActorConfig, ActorStatus};
use capture_agent::OacConfig;
use capture_cluster::{
    ClusterError, Observer, PeriodicEvaluation, Record, Training, spec::training_replay,
};
use capture_learner::{LearnerConfig, LearnerStatus};
use capture_sim::planner::AnalyticPlanner;
use capture_sim::task::{ACT_DIM, OBS_DIM, TaskConfig};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;

fn small_oac() -> OacConfig {
    let mut oac = OacConfig::oac_reference();
    oac.warmup_steps = 256;
    oac.batch_size = 32;
    oac.hidden_sizes = [32, 32];
    oac
}

fn training(out: &Path, resume: bool, env_steps: u64) -> Training {
    let oac = small_oac();
    let mut replay = training_replay(&oac, 0.25, 0);
    replay.checkpoint.dir = Some(out.join("checkpoints/replay"));
    let task = TaskConfig::default();
    Training {
        out: out.to_owned(),
        resume,
        env_steps,
        replay,
        learner: LearnerConfig {
            oac: oac.clone(),
            obs_dim: OBS_DIM,
            act_dim: ACT_DIM,
            publish_every: 20,
            checkpoint_dir: Some(out.join("checkpoints/learner")),
            ..LearnerConfig::default()
        },
        actor: ActorConfig {
            envs: 1,
            threads: 1,
            scenario: "fig11".into(),
            task: TaskConfig {
                end_on_success: false,
                ..task.clone()
            },
            oac: oac.clone(),
            insert_batch: 64,
            ..ActorConfig::default()
        },
        evaluation: Some(PeriodicEvaluation {
            every: Duration::from_secs(1),
            scenarios: "all".into(),
            episodes: 1,
            seed: 1,
            label: "oac".into(),
            task,
            oac,
            base: None,
            planner: Arc::new(AnalyticPlanner),
        }),
    }
}

/// Sends every note and the env steps of every record down a channel.
struct Channel(mpsc::UnboundedSender<String>);

impl Observer for Channel {
    fn record(&mut self, record: &Record, _actor: &ActorStatus, _learner: &LearnerStatus) {
        let _ = self.0.send(format!("record {}", record.env_steps));
    }

    fn note(&mut self, message: &str) {
        let _ = self.0.send(message.to_string());
    }
}

fn records(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .expect("metrics.jsonl")
        .lines()
        .map(|line| serde_json::from_str(line).expect("a JSON record"))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_interrupted_run_keeps_its_evaluation_and_resumes_to_its_budget() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let first = training(&out, false, 1_000_000);
    first
        .prepare(&serde_json::json!({ "test": "first" }))
        .expect("a new run directory");
    let (notes, mut seen) = mpsc::unbounded_channel::<String>();
    // The caller interrupts once the first evaluation has been written.
    let (interrupt, interrupted) = tokio::sync::oneshot::channel::<()>();
    let watcher = tokio::spawn(async move {
        let mut lines = Vec::new();
        let mut interrupt = Some(interrupt);
        while let Some(line) = seen.recv().await {
            if line.starts_with("evaluation at")
                && let Some(interrupt) = interrupt.take()
            {
                let _ = interrupt.send(());
            }
            lines.push(line);
        }
        lines
    });
    let outcome = tokio::time::timeout(
        Duration::from_secs(600),
        first.run(&mut Channel(notes), async {
            let _ = interrupted.await;
        }),
    )
    .await
    .expect("the evaluation finished within 10 minutes")
    .expect("the run");
    let lines = watcher.await.expect("watcher");
    assert!(outcome.interrupted, "{lines:?}");
    assert!(
        lines
            .iter()
            .any(|l| l == "interrupted: writing final checkpoints"),
        "{lines:?}"
    );
    assert_eq!(outcome.evaluations.len(), 1, "{lines:?}");
    let evaluation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&outcome.evaluations[0]).expect("eval file"))
            .expect("JSON");
    assert_eq!(
        evaluation["episodes"].as_array().map(Vec::len),
        Some(4),
        "one held-out episode per target type: {evaluation}"
    );
    let stopped_at = outcome.last.env_steps;
    assert!(
        stopped_at > 0 && stopped_at < 1_000_000,
        "{:?}",
        outcome.last
    );
    let written = records(&out);
    assert_eq!(
        written.last().map(|r| r["env_steps"].as_u64()),
        Some(Some(stopped_at)),
        "the final record is the last line"
    );
    assert!(
        written.iter().any(|r| r["eval_success_rate"].is_number()),
        "the evaluation's success rate is in a record"
    );
    assert!(
        out.join("checkpoints/learner")
            .read_dir()
            .expect("checkpoints")
            .count()
            > 0,
        "the learner wrote its final checkpoint"
    );

    // A new run may not overwrite it.
    let again = training(&out, false, 2_000);
    let refused = again
        .prepare(&serde_json::json!({}))
        .expect_err("the directory holds a run");
    assert!(
        matches!(&refused, ClusterError::Run(m) if m.contains("--resume")),
        "{refused}"
    );

    // The resume goes on from the last record to its budget.
    let budget = stopped_at + 300;
    let resumed = training(&out, true, budget);
    resumed
        .prepare(&serde_json::json!({ "test": "resumed" }))
        .expect("a run to resume");
    let outcome = tokio::time::timeout(
        Duration::from_secs(600),
        resumed.run(&mut (), std::future::pending::<()>()),
    )
    .await
    .expect("300 more env steps within 10 minutes")
    .expect("the resumed run");
    assert!(!outcome.interrupted);
    assert!(
        outcome.last.env_steps >= budget && outcome.last.env_steps < budget + 64,
        "stopped at {} for a budget of {budget}",
        outcome.last.env_steps
    );
    assert!(
        outcome.last.wall_s
            > written.last().expect("a record")["wall_s"]
                .as_f64()
                .expect("wall_s"),
        "wall time goes on"
    );
}
