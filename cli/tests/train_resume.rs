//! `capture train --resume` through the real binary, tiny: one policy environment runs past
//! its first 800-step episode, then a resume goes on to 900 steps. The resumed records carry
//! on every counter (episodes, episode ends, wall time, env steps, updates, weights version)
//! instead of restarting them, `metrics.csv` has every count of `metrics.jsonl`, and a
//! `--resume` of a directory without a run, or on a base policy the run was not trained on, is
//! refused.

use std::path::Path;
use std::process::{Command, Output};

fn train(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["train", "--out"])
        .arg(out)
        .args([
            "--recipe",
            "residual",
            "--envs",
            "1",
            "--demonstrators",
            "0",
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

fn records(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .expect("metrics.jsonl")
        .lines()
        .map(|line| serde_json::from_str(line).expect("a JSON record"))
        .collect()
}

fn count(record: &serde_json::Value, key: &str) -> u64 {
    record[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key}: {record}"))
}

#[test]
fn a_resumed_run_carries_on_its_counters() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");

    let missing = train(&out, &["--env-steps", "900", "--resume"]);
    assert!(!missing.status.success());
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(stderr.contains("holds no run to continue"), "{stderr}");
    assert!(!out.exists(), "a refused resume creates nothing");

    let first = train(&out, &["--env-steps", "850"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let before = records(&out).pop().expect("a record");
    assert!(count(&before, "episodes") >= 1, "{before}");

    // A resume on a base policy the run was not trained on is refused, and changes nothing.
    let clone =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies/bc-twist-dart/learner.safetensors");
    let other_base = Command::new(env!("CARGO_BIN_EXE_capture"))
        .args(["train", "--out"])
        .arg(&out)
        .args(["--env-steps", "900", "--resume", "--base-policy"])
        .arg(&clone)
        .env("RUST_LOG", "error")
        .output()
        .expect("run capture train");
    assert!(!other_base.status.success());
    let stderr = String::from_utf8_lossy(&other_base.stderr);
    assert!(
        stderr.contains("trained on the base policy None"),
        "{stderr}"
    );
    assert_eq!(records(&out).pop().as_ref(), Some(&before));

    let resumed = train(&out, &["--env-steps", "900", "--resume"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let all = records(&out);
    let first_resumed = all
        .iter()
        .position(|record| record["wall_s"] == before["wall_s"])
        .map(|at| &all[at + 1..])
        .expect("the first invocation's last record is in the file");
    assert!(!first_resumed.is_empty());
    for record in first_resumed {
        for key in ["env_steps", "episodes", "updates", "weights_version"] {
            assert!(count(record, key) >= count(&before, key), "{key}: {record}");
        }
        assert!(
            record["wall_s"].as_f64() > before["wall_s"].as_f64(),
            "{record}"
        );
        for reason in ["time_limit", "success", "enclosed"] {
            assert!(
                record["ends"][reason].as_u64() >= before["ends"][reason].as_u64(),
                "{reason}: {record}"
            );
        }
    }

    let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
    let header: Vec<&str> = csv.lines().next().expect("a header").split(',').collect();
    for column in [
        "episodes",
        "ends_time_limit",
        "demonstration_ends_captured",
        "guided_ends_success",
    ] {
        assert!(header.contains(&column), "{column}: {header:?}");
    }
    assert_eq!(csv.lines().count(), all.len() + 1, "a row per record");
    assert!(
        csv.lines()
            .all(|line| line.split(',').count() == header.len()),
        "every CSV row has the header's columns"
    );
    let closing = String::from_utf8_lossy(&resumed.stdout);
    assert!(!closing.contains("eval-"), "no evaluation ran: {closing}");
}
