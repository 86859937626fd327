//! `capture evaluate --suite noncooperative` through the binary: the scripted baseline at two
//! levels on the same held-out draws, the hold after capture measured, and a bad level refused.

use std::process::Command;

fn capture(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(args)
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture")
}

#[test]
fn the_suite_scores_each_level_on_the_same_draws_and_measures_the_hold() {
    let output = capture(&[
        "evaluate",
        "--policy",
        "scripted",
        "--scenarios",
        "irregular",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--suite",
        "noncooperative",
        "--levels",
        "static,spin-3",
        "--json",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let suite: serde_json::Value = serde_json::from_slice(&output.stdout).expect("one JSON object");
    let levels = suite["levels"].as_array().expect("levels");
    assert_eq!(levels.len(), 2);
    assert_eq!(levels[0]["level"], "static");
    assert_eq!(levels[1]["level"], "spin-3");
    assert_eq!(levels[1]["perturbations"]["spin_max_deg_per_s"], 3.0);
    let seeds = |level: &serde_json::Value| -> Vec<u64> {
        level["report"]["episodes"]
            .as_array()
            .expect("episodes")
            .iter()
            .map(|e| e["seed"].as_u64().expect("seed"))
            .collect()
    };
    assert_eq!(
        seeds(&levels[0]),
        seeds(&levels[1]),
        "different draws per level"
    );
    // The static level is the paper's setting: the scripted controller captures these two
    // irregular poses, and a capture that ran on 5 s is measured as held.
    let episodes = levels[0]["report"]["episodes"]
        .as_array()
        .expect("episodes");
    let mut measured = 0;
    for e in episodes {
        if e["success"] == true && e["held_after_capture"].is_boolean() {
            measured += 1;
            let spin = e["relative_spin_after_capture_deg_per_s"]
                .as_f64()
                .expect("spin measured with the hold");
            assert!(spin.is_finite() && spin >= 0.0);
        }
    }
    assert!(
        measured >= 1,
        "no capture was measured 5 s on: {episodes:?}"
    );
}

#[test]
fn an_unknown_level_is_refused_before_anything_runs() {
    let output = capture(&[
        "evaluate",
        "--policy",
        "scripted",
        "--suite",
        "noncooperative",
        "--levels",
        "static,tumbling",
        "--episodes",
        "1",
    ]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("unknown perturbation level `tumbling`"),
        "{stderr}"
    );
}
