//! `capture env rollout --policy <checkpoint>` replays an evaluated episode exactly: the shipped
//! OAC policy, on held-out episodes its `evaluation.json` records, ends the same way after the
//! same number of steps.

use std::path::PathBuf;
use std::process::Command;

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../policies/residual-oac")
}

#[test]
fn a_checkpoint_rollout_replays_its_evaluated_episodes() {
    let evaluation: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shipped().join("evaluation/evaluation.json"))
            .expect("the shipped evaluation"),
    )
    .expect("JSON");
    let episodes = evaluation["episodes"].as_array().expect("episodes");
    // The shortest capture and the shortest failure: both ways an episode can end.
    let shortest = |success: bool| {
        episodes
            .iter()
            .filter(|e| e["success"].as_bool() == Some(success))
            .min_by_key(|e| e["steps"].as_u64())
            .expect("such an episode")
    };
    let checkpoint = shipped().join("checkpoints/learner/learner.safetensors");
    for episode in [shortest(true), shortest(false)] {
        let seed = episode["seed"].as_u64().expect("seed").to_string();
        let scenario = episode["scenario"].as_str().expect("scenario");
        let output = Command::new(env!("CARGO_BIN_EXE_capture"))
            .args([
                "env",
                "rollout",
                "--scenario",
                scenario,
                "--seed",
                &seed,
                "--json",
            ])
            .arg("--policy")
            .arg(&checkpoint)
            .env("RUST_LOG", "error")
            .output()
            .expect("run capture");
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let stdout = String::from_utf8_lossy(&output.stdout);
        let summary: serde_json::Value =
            serde_json::from_str(stdout.lines().last().expect("a summary")).expect("JSON");
        assert_eq!(summary["record"], "summary");
        assert_eq!(summary["steps"], episode["steps"], "{scenario} {seed}");
        assert_eq!(summary["end"], episode["end"], "{scenario} {seed}");
        assert_eq!(summary["success"], episode["success"], "{scenario} {seed}");
    }
}

#[test]
fn a_rollout_refuses_a_missing_checkpoint() {
    let output = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["env", "rollout", "--policy", "no/such/learner.safetensors"])
        .output()
        .expect("run capture");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no/such/learner.safetensors"), "{stderr}");
}

/// A reader that stops early (`capture env rollout --json | head -1`) ends the rollout by
/// SIGPIPE, as it would `cat`, not by a panic on the closed pipe.
#[test]
fn a_closed_pipe_ends_the_rollout_quietly() {
    use std::io::{BufRead, BufReader};
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["env", "rollout", "--policy", "scripted", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("capture starts");
    let mut first = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut first)
        .expect("a line");
    let record: serde_json::Value = serde_json::from_str(&first).expect("a JSON record");
    assert_eq!(record["record"], "step");
    // The reader is gone (a whole rollout is far more than a pipe's 64 KiB), so a later line
    // finds the pipe closed.
    let output = child.wait_with_output().expect("capture ends");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.signal(),
        Some(13), // SIGPIPE
        "{:?}: {stderr}",
        output.status
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
