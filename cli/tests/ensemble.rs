//! `capture evaluate --checkpoint A --checkpoint B`: the checkpoints act as an ensemble (the
//! mean of their actions). A checkpoint ensembled with itself acts as it does alone, episode
//! for episode; members trained in different action spaces are refused before anything runs.

use std::path::PathBuf;
use std::process::Command;

fn policy(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../policies")
        .join(name)
        .join("learner.safetensors")
        .display()
        .to_string()
}

fn evaluate(checkpoints: &[&str]) -> std::process::Output {
    let mut args = vec!["evaluate"];
    for checkpoint in checkpoints {
        args.extend(["--checkpoint", checkpoint]);
    }
    args.extend([
        "--scenarios",
        "plate",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--json",
    ]);
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(&args)
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture")
}

fn episodes(output: &std::process::Output) -> (String, Vec<serde_json::Value>) {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("one JSON object");
    let label = report["policy"].as_str().unwrap_or_default().to_string();
    let episodes = report["episodes"].as_array().expect("episodes").clone();
    (label, episodes)
}

#[test]
fn a_checkpoint_ensembled_with_itself_acts_as_it_does_alone() {
    let clone = policy("bc-twist-dart");
    let (alone_label, alone) = episodes(&evaluate(&[&clone]));
    let (pair_label, pair) = episodes(&evaluate(&[&clone, &clone]));
    assert_eq!(alone.len(), 2);
    assert!(
        pair_label.starts_with("ensemble of 2"),
        "the label names the ensemble: {pair_label} (alone: {alone_label})"
    );
    // (a + a) / 2 = a exactly in floating point, so every measure of every episode is equal.
    assert_eq!(alone, pair);
}

#[test]
fn members_of_different_action_spaces_are_refused() {
    let output = evaluate(&[&policy("bc-twist-dart"), &policy("oac")]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("must act alike"), "{stderr}");
    assert!(output.stdout.is_empty(), "nothing was scored");
}
