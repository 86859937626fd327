//! `capture imitate` as a user runs it: a real process, the real MuJoCo task, real files.

use std::path::Path;
use std::process::{Command, Output};

/// The run manifest in a checkpoint's own safetensors header (`capture.run_config`).
fn header_manifest(checkpoint: &Path) -> serde_json::Value {
    capture_cluster::run_config::header_manifest(checkpoint)
        .expect("a readable header")
        .expect("a capture.run_config record")
}

fn capture(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(args)
        .output()
        .expect("run capture")
}

/// Bad noise, hand-over and network settings are refused with a message naming them, before any
/// episode runs, and leave no run behind.
#[test]
fn bad_noise_and_hand_over_settings_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let out = out.to_str().expect("utf-8 path");
    for (setting, message) in [
        ("--expert-noise=-0.1", "sigma"),
        ("--expert-noise-rho=1.0", "rho"),
        ("--expert-noise-quiet=NaN", "quiet"),
        ("--hand-over=-1", "hand-over"),
        ("--hidden-sizes=16", "two widths"),
        ("--final-lr=-1", "final_lr"),
        ("--backend=cuda", "fused or candle"),
    ] {
        let output = capture(&[
            "imitate",
            "--out",
            out,
            "--rounds",
            "1",
            "--episodes",
            "1",
            setting,
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{setting} was accepted");
        assert!(stderr.contains(message), "{setting}: {stderr}");
        assert!(
            !std::path::Path::new(out).exists(),
            "{setting} left a run directory"
        );
    }
}

/// Two short rounds with noise on the teacher and a hand-over: round 0 is the teacher's, round
/// 1 the policy's (β = 0), every policy episode counts whether it took over, the final annealed
/// fit runs after them, and the run's checkpoint and config are written. Its kept rows are then
/// fitted again by a run with no rounds, and a file that holds no rows is refused.
#[test]
fn a_short_run_with_noise_and_a_hand_over_writes_its_rounds() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let output = capture(&[
        "imitate",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--rounds",
        "2",
        "--episodes",
        "2",
        "--beta",
        "0",
        "--updates",
        "5",
        "--hidden-sizes",
        "16,16",
        "--check-episodes",
        "0",
        "--expert-noise",
        "0.1",
        "--hand-over",
        "0.4",
        "--final-updates",
        "20",
        "--save-rows",
        "--seed",
        "3",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let rounds: Vec<serde_json::Value> = std::fs::read_to_string(out.join("rounds.jsonl"))
        .expect("rounds.jsonl")
        .lines()
        .map(|line| serde_json::from_str(line).expect("a JSON line"))
        .collect();
    assert_eq!(rounds.len(), 2);
    assert_eq!(rounds[0]["expert_episodes"], 2);
    assert_eq!(rounds[1]["policy_episodes"], 2);
    let took_over = rounds[1]["policy_handed_over"].as_u64().expect("a count");
    assert!(took_over <= 2);
    // The teacher's steps before a hand-over count as its own.
    let expert = rounds[1]["expert_env_steps"].as_u64().expect("steps");
    let all = rounds[1]["env_steps"].as_u64().expect("steps");
    assert!(expert > rounds[0]["expert_env_steps"].as_u64().expect("steps") && expert <= all);
    let config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("config.json")).expect("config.json"))
            .expect("JSON");
    assert_eq!(config["dagger"]["episodes"]["hand_over_m"], 0.4);
    assert_eq!(config["dagger"]["episodes"]["expert_noise"]["sigma"], 0.1);
    let manifest = header_manifest(&out.join("learner.safetensors"));
    assert_eq!(manifest["oac"], config["oac"]);
    assert_eq!(manifest["train_task"], config["train_task"]);
    // The final annealed fit ran after the rounds' 2 × 5 steps.
    let final_fit: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("final-fit.json")).expect("final-fit.json"))
            .expect("JSON");
    assert_eq!(final_fit["updates"], 20);
    assert_eq!(final_fit["total_updates"], 30);
    for key in ["fit_error", "error_on_rows_after"] {
        let error = final_fit[key].as_f64().expect("an error");
        assert!(error.is_finite() && error >= 0.0, "{key}: {final_fit}");
    }
    let rows = final_fit["rows"].as_u64().expect("rows");
    assert_eq!(rows, rounds[1]["rows"].as_u64().expect("rows"));

    // The kept rows, fitted again with no episode: the same rows, and the same error before
    // the fit as after the first run's final fit.
    let rows_file = out.join("rows.safetensors");
    let refit = |name: &str, backend: &str, extra: &[&str]| {
        let again = dir.path().join(name);
        let mut args = vec![
            "imitate",
            "--out",
            again.to_str().expect("utf-8 path"),
            "--rounds",
            "0",
            "--rows-from",
            rows_file.to_str().expect("utf-8 path"),
            "--hidden-sizes",
            "16,16",
            "--check-episodes",
            "0",
            "--final-updates",
            "5",
            "--backend",
            backend,
        ];
        args.extend_from_slice(extra);
        let output = capture(&args);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        assert!(again.join("learner.safetensors").is_file());
        let summary: serde_json::Value = serde_json::from_slice(
            &std::fs::read(again.join("final-fit.json")).expect("final-fit.json"),
        )
        .expect("JSON");
        summary
    };
    let refitted = refit("again", "fused", &[]);
    assert_eq!(refitted["rows"].as_u64(), Some(rows));
    assert_eq!(refitted["total_updates"], 5);
    assert_eq!(refitted["backend"], "fused");
    assert!(refitted["fit_wall_s"].as_f64().is_some_and(|s| s > 0.0));

    // The same refit on candle's autograd draws the same minibatches and computes the same
    // gradients, so it ends at the fused refit's error (to float rounding).
    let on_candle = refit("on-candle", "candle", &[]);
    let error =
        |summary: &serde_json::Value| summary["error_on_rows_after"].as_f64().expect("an error");
    let (fused, candle) = (error(&refitted), error(&on_candle));
    assert!(
        (fused - candle).abs() <= 1e-3 * candle,
        "fused {fused} against candle {candle}"
    );

    // With standardised inputs the refit is recorded as such, and its error is read on the
    // raw rows as any other (the fitted layer was moved back).
    let standard = refit("standard", "fused", &["--standardize-inputs"]);
    assert_eq!(standard["standardize_inputs"], true);
    assert_eq!(refitted["standardize_inputs"], false);
    let standard_error = error(&standard);
    assert!(
        standard_error.is_finite() && standard_error < 1.0,
        "{standard}"
    );

    // A file that holds no rows is refused with its name, and so is a fit with nothing to fit.
    let config_file = out.join("config.json");
    let bad = capture(&[
        "imitate",
        "--out",
        dir.path().join("bad").to_str().expect("utf-8 path"),
        "--rounds",
        "0",
        "--rows-from",
        config_file.to_str().expect("utf-8 path"),
        "--final-updates",
        "5",
    ]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        !bad.status.success() && stderr.contains("labelled rows"),
        "{stderr}"
    );
    let nothing = capture(&[
        "imitate",
        "--out",
        dir.path().join("nothing").to_str().expect("utf-8 path"),
        "--rounds",
        "0",
    ]);
    let stderr = String::from_utf8_lossy(&nothing.stderr);
    assert!(
        !nothing.status.success() && stderr.contains("rows_from"),
        "{stderr}"
    );
}
