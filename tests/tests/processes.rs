//! Real `capture` processes on 127.0.0.1:0: replay, learner and actors. An actor is killed
//! with SIGKILL and training goes on, a new actor joins, and a learner killed with SIGKILL
//! resumes at its checkpointed step. Synchronisation waits on the weights stream, not on
//! sleeps.

use capture_replay::parameters::WeightsVersion;
use capture_tests::{Process, capture_binary, start_server};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use tokio::sync::watch;

fn start_actor(replay: &str, parameters: &str, seed: u64, dir: &Path) -> Process {
    let child = Command::new(capture_binary())
        .args([
            "actor",
            "--config",
            "actor.toml",
            "--replay",
            replay,
            "--parameters",
            parameters,
            "--seed",
            &seed.to_string(),
        ])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn actor");
    Process(child)
}

const OAC: &str = r#"[oac]
hidden_sizes = [64, 64]
policy_lr = 0.0003
critic_lr = 0.0003
alpha_lr = 0.0003
gamma = 0.99
tau = 0.005
batch_size = 64
buffer_capacity = 100000
initial_alpha = 1.0
beta_ub = 4.66
delta = 23.53
warmup_steps = 500
episodes = 3500
log_std_min = -20.0
log_std_max = 2.0
seed = 0
"#;

/// Writes `replay.toml`, `learner.toml` and `actor.toml` into a fresh test directory; the
/// extra lines go to the top of the replay and learner files.
fn stack_dir(name: &str, replay_extra: &str, learner_extra: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (obs, act) = (capture_sim::task::OBS_DIM, capture_sim::task::ACT_DIM);
    let replay = format!(
        "obs_dim = {obs}\nact_dim = {act}\ncapacity = 100000\n[rate_limiter]\nmin_size_to_sample = 500\nsamples_per_insert = 16.0\ntolerance = 64000.0\n{replay_extra}"
    );
    std::fs::write(dir.join("replay.toml"), replay).expect("write");
    std::fs::write(
        dir.join("learner.toml"),
        format!("obs_dim = {obs}\nact_dim = {act}\npublish_every = 20\n{learner_extra}{OAC}"),
    )
    .expect("write");
    std::fs::write(
        dir.join("actor.toml"),
        format!("envs = 2\nthreads = 1\nscenario = \"fig11\"\ninsert_batch = 64\n{OAC}"),
    )
    .expect("write");
    dir
}

/// Starts `capture replay` on 127.0.0.1:0 (or `listen`) with `replay.toml`.
fn start_replay(dir: &Path, listen: &str) -> (Process, String) {
    start_server(
        &["replay", "--config", "replay.toml", "--listen", listen],
        dir,
    )
}

/// Starts `capture learner` against `replay` with `learner.toml`.
fn start_learner(dir: &Path, replay: &str) -> (Process, String) {
    start_server(
        &[
            "learner",
            "--config",
            "learner.toml",
            "--replay",
            replay,
            "--listen",
            "127.0.0.1:0",
        ],
        dir,
    )
}

/// Follows the learner's weights stream at `parameters` (host:port).
fn watch_weights(
    parameters: &str,
) -> (
    tokio::task::JoinHandle<()>,
    watch::Receiver<Option<WeightsVersion>>,
) {
    let (sender, receiver) = watch::channel(None);
    let source =
        capture_actor::weights::WeightsSource::new(&format!("http://{parameters}"), None, None)
            .expect("weights source");
    let watcher = tokio::spawn(capture_actor::weights::watch_versions(source, sender));
    (watcher, receiver)
}

/// Waits, on the learner's weights stream, until a version at `min_step` or later arrives.
async fn wait_for_step(
    receiver: &mut watch::Receiver<Option<WeightsVersion>>,
    min_step: u64,
) -> WeightsVersion {
    let wanted = tokio::time::timeout(
        Duration::from_secs(300),
        receiver.wait_for(|w| w.as_ref().is_some_and(|w| w.training_step >= min_step)),
    )
    .await
    .unwrap_or_else(|_| panic!("no weights at step {min_step} within 300 s"))
    .expect("weights stream");
    wanted.clone().expect("weights")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn training_survives_killed_actors_and_a_killed_learner() {
    let dir = stack_dir(
        "capture-processes",
        "",
        "checkpoint_every = 40\ncheckpoint_dir = \"learner-ckpt\"\n",
    );
    let (_replay, replay) = start_replay(&dir, "127.0.0.1:0");
    let (learner, parameters) = start_learner(&dir, &replay);
    let mut actor_a = start_actor(&replay, &parameters, 1, &dir);
    let _actor_b = start_actor(&replay, &parameters, 2, &dir);

    let (watcher, mut weights) = watch_weights(&parameters);
    let first = wait_for_step(&mut weights, 100).await;

    // SIGKILL one actor: training goes on with the other.
    actor_a.0.kill().expect("kill actor");
    let _ = actor_a.0.wait();
    let later = wait_for_step(&mut weights, first.training_step + 100).await;
    assert!(later.version > first.version);
    // A new actor joins without restarting anything.
    let _actor_c = start_actor(&replay, &parameters, 3, &dir);
    let joined = wait_for_step(&mut weights, later.training_step + 60).await;
    watcher.abort();

    // SIGKILL the learner, restart it: it resumes at its checkpointed step.
    drop(learner);
    let saved: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("learner-ckpt/learner.json")).expect("checkpoint"),
    )
    .expect("json");
    let checkpointed = saved["updates"].as_u64().expect("updates");
    assert!(
        checkpointed >= 40 && checkpointed <= joined.training_step + 40,
        "checkpointed {checkpointed}"
    );
    let (_learner, parameters) = start_learner(&dir, &replay);
    // The restarted server may answer before its first publish: wait on the stream.
    let (watcher, mut weights) = watch_weights(&parameters);
    let resumed = wait_for_step(&mut weights, 0).await;
    watcher.abort();
    // It starts from the checkpoint, not from zero: its first version carries the checkpointed
    // step, and a version published a moment later may already carry a few more updates.
    assert!(
        resumed.training_step >= checkpointed && resumed.training_step < checkpointed + 200,
        "resumed at step {} from a checkpoint at {checkpointed}",
        resumed.training_step
    );
    let saved_version = saved["version"].as_u64().expect("version");
    assert!(
        resumed.version > saved_version,
        "versions continue after the checkpoint"
    );
    // Versions published after the checkpoint and before the kill are never reissued for
    // other weights: the restarted learner starts above every version it served.
    assert!(
        resumed.version > joined.version,
        "version {} after the restart, {} served before the kill, {saved_version} checkpointed",
        resumed.version,
        joined.version
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replay_server_restarts_from_its_checkpoint_and_everyone_reconnects() {
    use capture_replay::client::{ClientConfig, ReplayClient};
    let dir = stack_dir(
        "capture-replay-restart",
        "[checkpoint]\ndir = \"replay-ckpt\"\ninterval_secs = 0\n",
        "",
    );
    let (replay_process, replay) = start_replay(&dir, "127.0.0.1:0");
    let (_learner, parameters) = start_learner(&dir, &replay);
    let _actor = start_actor(&replay, &parameters, 1, &dir);
    let (watcher, mut weights) = watch_weights(&parameters);
    let before = wait_for_step(&mut weights, 60).await;

    // Checkpoint on request, then SIGKILL the server: nothing after the checkpoint survives.
    let mut client = ReplayClient::connect(ClientConfig::new(format!("http://{replay}")))
        .await
        .expect("connect");
    let checkpoint = client.checkpoint().await.expect("checkpoint");
    assert!(
        checkpoint.size >= 500,
        "checkpointed {} transitions",
        checkpoint.size
    );
    drop(replay_process);

    // Restart on the same address; it restores, and the actor and learner reconnect.
    let (_replay, again) = start_replay(&dir, &replay);
    assert_eq!(again, replay);
    let mut client = ReplayClient::connect(ClientConfig::new(format!("http://{replay}")))
        .await
        .expect("reconnect");
    let restored = client.info().await.expect("info");
    assert!(
        restored.size >= checkpoint.size,
        "restored {} < checkpointed {}",
        restored.size,
        checkpoint.size
    );
    let after = wait_for_step(&mut weights, before.training_step + 100).await;
    assert!(after.version > before.version);
    let grown = client.info().await.expect("info");
    assert!(
        grown.total_inserted > restored.total_inserted,
        "the actor inserts again after the restart"
    );
    watcher.abort();
    std::fs::remove_dir_all(&dir).ok();
}

/// Runs `capture <args>` in `dir` to completion.
fn capture(args: &[&str], dir: &Path) -> std::process::Output {
    Command::new(capture_binary())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run capture")
}

/// The commands containers and operators use against a running stack: `capture health`
/// (healthchecks), `capture status` (counters as JSON) and `capture evaluate --watch`
/// (the evaluator service).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_status_and_the_watching_evaluator_work_against_real_servers() {
    let dir = stack_dir("capture-operator-commands", "", "");
    let (_replay, replay) = start_replay(&dir, "127.0.0.1:0");
    let (_learner, parameters) = start_learner(&dir, &replay);

    let serving = capture(
        &["health", &replay, "--service", "capture.replay.v1.Replay"],
        &dir,
    );
    assert!(
        serving.status.success(),
        "{}",
        String::from_utf8_lossy(&serving.stderr)
    );
    let serving = capture(
        &[
            "health",
            &parameters,
            "--service",
            "capture.learner.v1.Parameters",
        ],
        &dir,
    );
    assert!(serving.status.success());
    // The learner serves no replay service: the check fails, and says which.
    let wrong = capture(
        &[
            "health",
            &parameters,
            "--service",
            "capture.replay.v1.Replay",
        ],
        &dir,
    );
    assert!(!wrong.status.success());
    let message = String::from_utf8_lossy(&wrong.stderr);
    assert!(message.contains("capture.replay.v1.Replay"), "{message}");

    let _actor = start_actor(&replay, &parameters, 1, &dir);
    let (watcher, mut weights) = watch_weights(&parameters);
    let trained = wait_for_step(&mut weights, 20).await;
    watcher.abort();

    let status = capture(
        &[
            "status",
            "--replay",
            &replay,
            "--parameters",
            &parameters,
            "--window-s",
            "1",
        ],
        &dir,
    );
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&status.stdout).expect("status JSON");
    assert!(
        report["replay"]["total_inserted"]
            .as_u64()
            .expect("inserted")
            >= 500
    );
    assert!(report["learner"]["training_step"].as_u64().expect("step") >= trained.training_step);
    assert!(
        report["learner"]["weights_version"]
            .as_u64()
            .expect("version")
            >= trained.version
    );
    assert!(report["rates"]["inserted_per_s"].as_f64().expect("rate") > 0.0);

    // The evaluator follows the weights stream and scores what it receives.
    let mut evaluator = Command::new(capture_binary())
        .args([
            "evaluate",
            "--parameters",
            &parameters,
            "--watch",
            "--config",
            "actor.toml",
            "--scenarios",
            "fig11,rod",
            "--episodes",
            "1",
            "--out",
            "evaluations",
        ])
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn evaluator");
    let stdout = evaluator.stdout.take().expect("stdout");
    let evaluator = Process(evaluator);
    let line = tokio::time::timeout(
        Duration::from_secs(300),
        tokio::task::spawn_blocking(move || {
            BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
                .find(|line| line.starts_with("evaluated v"))
        }),
    )
    .await
    .expect("an evaluation within 300 s")
    .expect("reader")
    .expect("an `evaluated v…` line");
    drop(evaluator);
    let version: u64 = line["evaluated v".len()..]
        .split(' ')
        .next()
        .and_then(|number| number.parse().ok())
        .unwrap_or_else(|| panic!("no version in `{line}`"));
    let report = dir.join(format!("evaluations/evaluation-v{version:09}.json"));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).expect("evaluation file")).expect("json");
    // The scenarios asked for, and the command that asked.
    assert_eq!(
        report["scenarios"],
        serde_json::json!(["fig11", "random-rod"]),
        "{report}"
    );
    assert_eq!(report["targets"].as_array().map(Vec::len), Some(2));
    assert!(
        report["command"]
            .as_str()
            .is_some_and(|command| command.contains("--scenarios fig11,rod")),
        "{}",
        report["command"]
    );
    std::fs::remove_dir_all(&dir).ok();
}
