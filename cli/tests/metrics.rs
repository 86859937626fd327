//! `capture train --metrics-listen` serves every role's metrics, each present from the start:
//! scraped through the binary while the run warms up.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const METRICS: [&str; 20] = [
    "capture_replay_inserted_transitions_total",
    "capture_replay_sampled_transitions_total",
    "capture_replay_size",
    "capture_replay_fill",
    "capture_replay_rate_limiter_insert_waits",
    "capture_replay_rate_limiter_sample_waits",
    "capture_learner_updates_total",
    "capture_learner_weights_version",
    "capture_learner_updates_per_second",
    "capture_learner_wait_fraction",
    "capture_learner_critic_loss",
    "capture_learner_alpha",
    "capture_actor_env_steps_total",
    "capture_actor_env_steps_per_second",
    "capture_actor_episode_return",
    "capture_actor_success_rate",
    "capture_actor_enclose_rate",
    "capture_evaluator_weights_version",
    "capture_evaluator_training_step",
    "capture_evaluator_success_rate",
];

fn scrape(address: &str) -> Option<String> {
    let mut stream = TcpStream::connect(address).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        stream,
        "GET /metrics HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut body = String::new();
    stream.read_to_string(&mut body).ok()?;
    body.starts_with("HTTP/1.1 200").then_some(body)
}

#[test]
fn train_serves_every_metric_from_the_start() {
    // A free port: bound, read and released for the child.
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let address = format!("127.0.0.1:{port}");
    let out = std::env::temp_dir().join(format!("capture-metrics-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut child = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["train", "--out"])
        .arg(&out)
        .args([
            "--env-steps",
            "200000",
            "--envs",
            "2",
            "--eval-every-s",
            "3600",
            "--planner",
            "analytic",
            "--metrics-listen",
            &address,
        ])
        .env("RUST_LOG", "error")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start capture train");
    let start = Instant::now();
    let mut body = None;
    while start.elapsed() < Duration::from_secs(60) && body.is_none() {
        std::thread::sleep(Duration::from_millis(200));
        body = scrape(&address);
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&out);
    let body = body.expect("no /metrics answer within 60 s");
    let missing: Vec<&str> = METRICS
        .iter()
        .copied()
        .filter(|name| !body.lines().any(|l| l.starts_with(name)))
        .collect();
    assert!(missing.is_empty(), "missing {missing:?} in\n{body}");
    for name in METRICS {
        assert!(
            body.contains(&format!("# HELP {name} ")),
            "{name} has no description"
        );
    }
}
