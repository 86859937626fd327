//! `capture train` through the real binary, tiny: 1700 environment steps of the default
//! (stand-alone) recipe in the joint-velocity action space with one demonstrator. The run directory records the action space and how
//! every episode ended, and a resume in another action space is refused.

use std::path::Path;
use std::process::{Command, Output};

/// The run manifest in a checkpoint's own safetensors header (`capture.run_config`).
fn header_manifest(checkpoint: &Path) -> serde_json::Value {
    capture_cluster::run_config::header_manifest(checkpoint)
        .expect("a readable header")
        .expect("a capture.run_config record")
}

fn train(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["train", "--out"])
        .arg(out)
        .args([
            "--envs",
            "2",
            "--eval-every-s",
            "3600",
            "--planner",
            "analytic",
        ])
        .args(extra)
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture train")
}

#[test]
fn a_tiny_run_records_its_action_space_and_episode_ends_and_refuses_a_mismatched_resume() {
    let out = std::env::temp_dir().join(format!("capture-train-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // No roll-ins here, so that the one policy environment's episode is the policy's own.
    let first = train(
        &out,
        &["--env-steps", "1700", "--sac", "--roll-in-steps", "0"],
    );
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");

    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).expect("config"))
            .expect("config.json is JSON");
    assert_eq!(config["train_task"]["action"]["arm"], "joint_velocity");
    assert_eq!(config["task"]["action"]["arm"], "joint_velocity");
    // The default recipe: the policy acts alone (no scripted base), taught by the scripted
    // controller's labels with a behaviour-cloning term; the flag given overrides it.
    assert_eq!(config["recipe"], "standalone");
    assert_eq!(config["train_task"]["action"]["residual_scale"], 0.0);
    assert_eq!(config["oac"]["initial_log_std"], -1.0);
    assert_eq!(config["oac"]["critic_burn_in_updates"], 0);
    assert_eq!(config["oac"]["action_penalty"], 0.0);
    assert_eq!(config["oac"]["bc_weight"], 10.0);
    assert_eq!(config["expert_labels"], true);
    assert_eq!(config["resolved_recipe"]["roll_in_steps"], 0);
    assert_eq!(config["replay"]["extras_dim"], 28);
    // The checkpoint carries the same manifest in its header, so a copy describes itself.
    let manifest = header_manifest(&out.join("checkpoints/learner/learner.safetensors"));
    assert_eq!(manifest["oac"], config["oac"]);
    assert_eq!(manifest["train_task"], config["train_task"]);

    let metrics = std::fs::read_to_string(out.join("metrics.jsonl")).expect("metrics");
    let last: serde_json::Value =
        serde_json::from_str(metrics.lines().last().expect("a record")).expect("JSON record");
    assert!(
        last["env_steps"].as_u64().is_some_and(|n| n >= 1700),
        "{last}"
    );
    // 1700 steps of 2 envs (the default one demonstrator and one policy env) with 800-step
    // episodes: each ended at least one episode, and every ended episode is counted under
    // exactly one end reason, the demonstrator's apart.
    assert_eq!(config["demonstrators"], 1);
    let counted = |ends: &serde_json::Value| -> u64 {
        [
            "success",
            "arm_contact",
            "palm_contact",
            "finger_contact",
            "target_lost",
            "diverged",
            "time_limit",
        ]
        .iter()
        .map(|key| ends[*key].as_u64().expect("count"))
        .sum()
    };
    let episodes = last["episodes"].as_u64().expect("episodes");
    assert!(episodes >= 1, "{last}");
    assert_eq!(counted(&last["ends"]), episodes, "{last}");
    assert!(counted(&last["demonstration_ends"]) >= 1, "{last}");
    // One demonstrator of two environments and no roll-ins: the expert acted in exactly half
    // of the steps.
    assert_eq!(
        2 * last["expert_env_steps"].as_u64().expect("expert_env_steps"),
        last["env_steps"].as_u64().expect("env_steps"),
        "{last}"
    );
    let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("csv");
    let header = csv.lines().next().expect("header");
    assert!(header.contains("ends_finger_contact"), "{header}");
    assert!(
        csv.lines()
            .all(|line| line.split(',').count() == header.split(',').count()),
        "every CSV row has the header's columns"
    );

    let mismatched = train(
        &out,
        &["--env-steps", "2000", "--recipe", "residual", "--resume"],
    );
    assert!(!mismatched.status.success());
    let stderr = String::from_utf8_lossy(&mismatched.stderr);
    assert!(
        stderr.contains("was trained with the action space"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
